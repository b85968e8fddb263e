"""Where each state of a toy-text env sits on its map: FrozenLake, CliffWalking and Taxi.

A :class:`ToyTextLayout` places every state of the env on a grid of cells, in one panel
(FrozenLake, CliffWalking) or in one panel per passenger location and destination (Taxi's 5 x 4
small multiples: the taxi's position is the cell), and says what each action does on the map (a
move, or Taxi's pickup and dropoff). The pictures of :mod:`tabular_sb3.plotting` draw from it, and
the grading report names states with it (:meth:`ToyTextLayout.describe`).

>>> layout = toy_text_layout("Taxi-v4")
>>> layout.panel_grid, layout.shape
((5, 4), (5, 5))
>>> layout.describe(328)
'taxi at row 3, column 1, passenger at Y, destination R'

This module depends on numpy and Gymnasium only.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.toy_text import CliffWalkingEnv, FrozenLakeEnv, TaxiEnv

__all__ = ["ToyTextLayout", "toy_text_layout"]

_FROZEN_LAKE_ACTIONS = (("left", (0, -1)), ("down", (1, 0)), ("right", (0, 1)), ("up", (-1, 0)))
_CLIFF_ACTIONS = (("up", (-1, 0)), ("right", (0, 1)), ("down", (1, 0)), ("left", (0, -1)))
_TAXI_ACTIONS = (
    ("south", (1, 0)),
    ("north", (-1, 0)),
    ("east", (0, 1)),
    ("west", (0, -1)),
    ("pickup", None),
    ("dropoff", None),
)
_TAXI_MARKS = {4: "P", 5: "D"}
_TAXI_LETTERS = ("R", "G", "Y", "B")


@dataclasses.dataclass(frozen=True)
class ToyTextLayout:
    """Every state of a toy-text env as a cell of a panel, and what each action does there.

    :param kind: ``"FrozenLake"``, ``"CliffWalking"`` or ``"Taxi"``
    :param shape: the rows and columns of one panel
    :param panel_grid: the rows and columns of panels (``(1, 1)``, or Taxi's ``(5, 4)``)
    :param row_titles: a title per row of panels (empty for a single panel): Taxi's passenger
    :param col_titles: a title per column of panels: Taxi's destination
    :param panel: per state, its panel (row-major in ``panel_grid``)
    :param row: per state, its cell's row (0 at the top, as the env renders it)
    :param col: per state, its cell's column
    :param action_names: one name per action
    :param moves: per action, its ``(d_row, d_col)`` on the map, or None for an action that does
        not move (Taxi's pickup and dropoff)
    :param marks: per action that does not move, the letter drawn for it
    :param labels: per panel, the letters of special cells (``"S"``, ``"H"``, ``"G"``, Taxi's
        ``"R"``/``"G"``/``"Y"``/``"B"``), shape ``(n_panels, rows, cols)``
    :param blocked: per panel, the cells no episode ever stands on (holes and goals, where it
        ends; the cliff, which sends the walker back to the start), same shape
    :param unused: per panel, whether no episode ever visits it (Taxi's passenger at its destination)
    :param walls: Taxi's walls, as the cells ``(row, col)`` with a wall on their east side
    :param targets: per panel, the cell to mark as the goal of the panel (Taxi's destination), or None
    :param sources: per panel, the cell to mark as the passenger's (Taxi), or None
    """

    kind: str
    shape: tuple[int, int]
    panel_grid: tuple[int, int]
    row_titles: tuple[str, ...]
    col_titles: tuple[str, ...]
    panel: np.ndarray
    row: np.ndarray
    col: np.ndarray
    action_names: tuple[str, ...]
    moves: tuple[tuple[int, int] | None, ...]
    marks: dict[int, str]
    labels: np.ndarray
    blocked: np.ndarray
    unused: np.ndarray
    walls: tuple[tuple[int, int], ...] = ()
    targets: tuple[tuple[int, int] | None, ...] = ()
    sources: tuple[tuple[int, int] | None, ...] = ()

    @property
    def n_states(self) -> int:
        """The number of states (the env's ``observation_space.n``)."""
        return int(self.panel.size)

    @property
    def n_panels(self) -> int:
        """The number of panels, unused ones included."""
        return self.panel_grid[0] * self.panel_grid[1]

    def grids(self, per_state: Any, fill: float = np.nan) -> np.ndarray:
        """A value per state laid out as the panels' cells, shape ``(n_panels, rows, cols)``.

        :param per_state: one number per state
        :param fill: the value of cells that hold no state
        :return: the grids
        """
        values = np.asarray(per_state, dtype=np.float64)
        if values.shape != (self.n_states,):
            raise ValueError(f"expected one value per state ({self.n_states}), got shape {values.shape}")
        grids = np.full((self.n_panels, *self.shape), fill, dtype=np.float64)
        grids[self.panel, self.row, self.col] = values
        return grids

    def describe(self, state: int) -> str:
        """Where a state is, in words: its cell, and for Taxi the passenger and destination.

        :param state: a state of the env
        """
        state = int(state)
        if not 0 <= state < self.n_states:
            raise ValueError(f"state must lie in 0..{self.n_states - 1}, got {state}")
        where = f"row {self.row[state]}, column {self.col[state]}"
        if self.kind != "Taxi":
            return where
        passenger, destination = divmod(int(self.panel[state]), len(_TAXI_LETTERS))
        held = "in the taxi" if passenger == len(_TAXI_LETTERS) else f"at {_TAXI_LETTERS[passenger]}"
        return f"taxi at {where}, passenger {held}, destination {_TAXI_LETTERS[destination]}"


def toy_text_layout(env: gym.Env | str) -> ToyTextLayout | None:
    """The layout of a FrozenLake (any map), CliffWalking or Taxi env; None for any other env.

    :param env: a Gymnasium env (wrappers allowed) or a registered env id
    :return: the layout, or None
    """
    if isinstance(env, str):
        made = gym.make(env)
        try:
            return toy_text_layout(made)
        finally:
            made.close()
    base = getattr(env, "unwrapped", env)
    if isinstance(base, FrozenLakeEnv):
        return _frozen_lake(base)
    if isinstance(base, CliffWalkingEnv):
        return _cliff_walking(base)
    if isinstance(base, TaxiEnv):
        return _taxi(base)
    return None


def _single_panel(
    kind: str, letters: np.ndarray, blocked: np.ndarray, actions: tuple[Any, ...]
) -> ToyTextLayout:
    rows, cols = letters.shape
    states = np.arange(rows * cols)
    return ToyTextLayout(
        kind=kind,
        shape=(rows, cols),
        panel_grid=(1, 1),
        row_titles=(),
        col_titles=(),
        panel=np.zeros(states.size, dtype=np.int64),
        row=states // cols,
        col=states % cols,
        action_names=tuple(name for name, _ in actions),
        moves=tuple(move for _, move in actions),
        marks={},
        labels=letters[None],
        blocked=blocked[None],
        unused=np.zeros(1, dtype=bool),
    )


def _frozen_lake(env: Any) -> ToyTextLayout:
    desc = np.asarray(env.desc).astype(str)
    letters = np.where(np.isin(desc, ("S", "H", "G")), desc, "")
    return _single_panel("FrozenLake", letters, np.isin(desc, ("H", "G")), _FROZEN_LAKE_ACTIONS)


def _cliff_walking(env: Any) -> ToyTextLayout:
    rows, cols = (int(n) for n in env.shape)
    letters = np.full((rows, cols), "", dtype=object)
    letters[np.unravel_index(int(env.start_state_index), (rows, cols))] = "S"
    letters[rows - 1, cols - 1] = "G"
    cliff = np.asarray(env._cliff, dtype=bool)
    letters[cliff] = "C"
    blocked = cliff.copy()
    blocked[rows - 1, cols - 1] = True  # the goal: entering it ends the episode
    return _single_panel("CliffWalking", letters.astype(str), blocked, _CLIFF_ACTIONS)


def _taxi(env: Any) -> ToyTextLayout:
    rows, cols = int(env.max_row) + 1, int(env.max_col) + 1
    n_locations = len(env.locs)
    n_states = int(env.observation_space.n)
    decoded = np.array([env.decode(state) for state in range(n_states)], dtype=np.int64)
    taxi_row, taxi_col, passenger, destination = decoded.T
    letters = np.full((rows, cols), "", dtype=object)
    for letter, (r, c) in zip(_TAXI_LETTERS, env.locs, strict=True):
        letters[r, c] = letter
    panels = (n_locations + 1, n_locations)
    targets, sources = [], []
    for held in range(n_locations + 1):
        for goal in range(n_locations):
            targets.append(tuple(env.locs[goal]))
            sources.append(None if held == n_locations else tuple(env.locs[held]))
    desc = np.asarray(env.desc).astype(str)
    # A "|" between two cells of the map's text is a wall the taxi cannot drive through.
    walls = tuple((r, c) for r in range(rows) for c in range(cols - 1) if desc[1 + r, 2 * c + 2] == "|")
    n_panels = panels[0] * panels[1]
    return ToyTextLayout(
        kind="Taxi",
        shape=(rows, cols),
        panel_grid=panels,
        row_titles=tuple(
            f"passenger {'in taxi' if held == n_locations else 'at ' + _TAXI_LETTERS[held]}"
            for held in range(n_locations + 1)
        ),
        col_titles=tuple(f"to {_TAXI_LETTERS[goal]}" for goal in range(n_locations)),
        panel=passenger * n_locations + destination,
        row=taxi_row,
        col=taxi_col,
        action_names=tuple(name for name, _ in _TAXI_ACTIONS),
        moves=tuple(move for _, move in _TAXI_ACTIONS),
        marks=dict(_TAXI_MARKS),
        labels=np.repeat(letters.astype(str)[None], n_panels, axis=0),
        blocked=np.zeros((n_panels, rows, cols), dtype=bool),
        # The passenger waiting at its own destination: the state after the last dropoff.
        unused=np.array([held == goal for held in range(n_locations + 1) for goal in range(n_locations)]),
        walls=walls,
        targets=tuple(targets),
        sources=tuple(sources),
    )
