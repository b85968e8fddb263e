"""Sutton & Barto's Dyna Maze (Example 8.1, Figure 8.2) as a Gymnasium env, where planning
(:class:`~tabular_sb3.DynaQ`) finds the goal in far fewer episodes than Q-learning
(``docs/guide/which_algorithm.md`` shows it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "COLUMNS",
    "DYNA_MAZE_ID",
    "GOAL",
    "MOVES",
    "ROWS",
    "SHORTEST_PATH",
    "START",
    "WALLS",
    "DynaMazeEnv",
    "moved",
]

#: The id the env is registered under (by ``import tabular_sb3``).
DYNA_MAZE_ID = "tabular_sb3/DynaMaze-v0"
ROWS, COLUMNS = 6, 9
#: (row, column) from the top left, as in the book's figure: S on the left, G at the top right.
START, GOAL = (2, 0), (0, 8)
WALLS = frozenset({(1, 2), (2, 2), (3, 2), (4, 5), (0, 7), (1, 7), (2, 7)})
#: The fewest steps from S to G.
SHORTEST_PATH = 14
#: The moves of the actions 0-3: up, down, left, right.
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


class DynaMazeEnv(gym.Env[Any, Any]):
    """The 6 x 9 maze of Sutton & Barto's Example 8.1: four actions (0 up, 1 down, 2 left,
    3 right) move one cell, except into a wall or off the grid, where the agent stays put. The
    reward is 0 on every step but the one reaching G, which gives 1 and ends the episode. The
    observation is the cell, ``row * 9 + column`` (S is 18, G is 8). There is no time limit, as
    in the book (its first episodes take over a thousand steps).

    >>> import gymnasium as gym, tabular_sb3
    >>> env = gym.make("tabular_sb3/DynaMaze-v0")
    >>> env.reset()[0], env.unwrapped.shortest_path()
    (18, 14)
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(ROWS * COLUMNS)
        self.action_space = spaces.Discrete(len(MOVES))
        self._cell = START
        self._ended = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict]:
        """Start an episode at S.

        :param seed: unused (the maze is deterministic); passed to Gymnasium
        :param options: unused
        :return: S's observation and an empty info
        """
        super().reset(seed=seed)
        self._cell, self._ended = START, False
        return self._observation(), {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Move one cell (or stay, facing a wall or the edge).

        :param action: 0 up, 1 down, 2 left, 3 right
        :return: observation, reward (1 reaching G, else 0), terminated (at G), truncated
            (always False) and an empty info
        :raises ValueError: for an action out of range, or a step after the episode's end
        """
        if not self.action_space.contains(action):
            raise ValueError(f"action must be one of 0..3, got {action!r}")
        if self._ended:
            raise ValueError("the episode has ended: call reset() first")
        self._cell = moved(self._cell, int(action))
        self._ended = self._cell == GOAL
        return self._observation(), float(self._ended), self._ended, False, {}

    def render(self) -> np.ndarray | None:
        """The maze as an RGB image, 16 pixels a cell: walls black, G gold, the agent blue."""
        if self.render_mode != "rgb_array":
            return None
        image = np.full((ROWS, COLUMNS, 3), 255, dtype=np.uint8)
        for wall in WALLS:
            image[wall] = 0
        image[GOAL] = (230, 180, 30)
        image[self._cell] = (40, 90, 200)
        return np.kron(image, np.ones((16, 16, 1), dtype=np.uint8))

    def _observation(self) -> int:
        return self._cell[0] * COLUMNS + self._cell[1]

    @staticmethod
    def shortest_path() -> int:
        """The fewest steps from S to G, by breadth-first search (the book's 14)."""
        frontier, seen, steps = [START], {START}, 0
        while GOAL not in seen:
            frontier = [n for cell in frontier for n in _neighbours(cell) if n not in seen]
            seen.update(frontier)
            steps += 1
        return steps


def moved(cell: tuple[int, int], action: int) -> tuple[int, int]:
    """The cell an action leads to from ``cell``: one step, unless a wall or the edge is there."""
    row, column = cell[0] + MOVES[action][0], cell[1] + MOVES[action][1]
    if not (0 <= row < ROWS and 0 <= column < COLUMNS) or (row, column) in WALLS:
        return cell
    return row, column


def _neighbours(cell: tuple[int, int]) -> list[tuple[int, int]]:
    return [moved(cell, action) for action in range(len(MOVES))]
