"""What a class is graded against: the env, its preset, the table shape and the exact optimum.

A :class:`GradingTarget` is built once per env and shared by every submission: the optimum is
computed once (value iteration on the env's ``P``), and one model holds each submission's table in
turn while it is evaluated and drawn.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from tabular_sb3.common.checks import check_str
from tabular_sb3.common.env_ids import check_env_id
from tabular_sb3.common.env_spec import SuccessCriterion
from tabular_sb3.common.optimum import Optimum, value_iteration
from tabular_sb3.common.presets import get_preset
from tabular_sb3.grade.walker import TransitionWalker

__all__ = ["GradingTarget"]


@dataclasses.dataclass
class GradingTarget:
    """The env a class is graded on.

    :param env_id: the Gymnasium id
    :param preset: the preset's name (None: the env has no preset)
    :param model: a TabularQ of the env and preset, whose table each submission's replaces in turn
    :param optimum: the exact optimum for the model's ``gamma``, or None when the env exposes no
        ``P`` or its table rows are not its states (a discretized or tile-coded env)
    :param walker: the env's episodes stepped from ``P`` (FrozenLake, CliffWalking, Taxi), or None
    """

    env_id: str
    preset: str | None
    model: Any
    optimum: Optimum | None
    walker: TransitionWalker | None = None
    _envs: list[Any] = dataclasses.field(default_factory=list, repr=False)

    @classmethod
    def create(cls, env_id: str, preset: str | None = None) -> GradingTarget:
        """Build the target of ``env_id`` under ``preset`` (default: the id's ``default`` preset).

        :param env_id: a registered Gymnasium id
        :param preset: a preset name of the id, or None
        :raises ValueError: for an id that is not registered, or a preset it does not have
        :raises TypeError: for an env a table cannot learn (a ``Box`` observation without a preset)
        """
        from tabular_sb3 import TabularQ

        check_env_id(env_id)
        if preset is not None:
            check_str("preset", preset, allow_empty=False)
        found = get_preset(env_id, preset or "default")
        if found is None and preset is not None:
            raise ValueError(f"preset: {env_id} has no presets, so {preset!r} cannot apply")
        # The table's initial values never matter: every submission replaces all of them.
        model = TabularQ(env_id, preset=preset, q_init=0.0, seed=0)
        target = cls(env_id, None if found is None else found.name, model, _optimum(model))
        if target.optimum is not None:
            target.walker = TransitionWalker.of(target.episode_envs(1)[0])
        return target

    @property
    def table_shape(self) -> tuple[int, ...]:
        """The shape of the model's table, ``(n_rows, n_actions)``."""
        return tuple(int(n) for n in self.model.q_table.shape)

    @property
    def accepted_shapes(self) -> tuple[tuple[int, ...], ...]:
        """The shapes a ``.npy`` table may have: the rows and actions, or the grid's bins and actions."""
        shapes = [self.table_shape]
        grid = getattr(self.model, "discretizer", None)
        if grid is not None:
            shapes.append((*(int(n) for n in grid.bins), self.table_shape[-1]))
        return tuple(dict.fromkeys(shapes))

    @property
    def max_table_bytes(self) -> int:
        """The most bytes of a table's values (float64): a larger file cannot be one."""
        return math.prod(self.table_shape) * 8

    @property
    def gamma(self) -> float:
        """The discount of the exact values (the preset's)."""
        return float(self.model.gamma)

    @property
    def success(self) -> SuccessCriterion | None:
        """The preset's success criterion, or None."""
        spec = self.model.env_spec
        return None if spec is None else spec.success

    def encoding(self) -> tuple[Any, Any]:
        """How observations become rows: the discretizer's and the tile coder's configs (or None)."""
        return encoding_of(self.model)

    def make_env(self) -> Any:
        """A fresh env to evaluate on, built as the preset builds it, without its reward shaping:
        a return is the env's own."""
        import gymnasium as gym

        spec = self.model.env_spec
        if spec is None:
            return gym.make(self.env_id)
        return dataclasses.replace(spec, early_termination_penalty=None).make_env()

    def episode_envs(self, n: int) -> list[Any]:
        """``n`` envs to play episodes on, made once for every submission (each episode resets its
        env with its seed, so sharing them changes no return; making Taxi's ``P`` took 50 ms).

        :param n: how many
        """
        while len(self._envs) < n:
            self._envs.append(self.make_env())
        return self._envs[:n]

    def close(self) -> None:
        """Close the episodes' envs."""
        for env in self._envs:
            env.close()
        self._envs = []

    def load_table(self, table: np.ndarray) -> Any:
        """Put a checked table into the model and return the model.

        :param table: values of shape :attr:`table_shape`
        """
        self.model.policy.set_q_table(table)
        return self.model


def encoding_of(model: Any) -> tuple[Any, Any]:
    """A model's discretizer and tile coder configs (None for those it has not)."""
    grid, coder = getattr(model, "discretizer", None), getattr(model, "tile_coder", None)
    return (None if grid is None else grid.config(), None if coder is None else coder.config())


def _optimum(model: Any) -> Optimum | None:
    """The optimum of the model's env when its table rows are the env's states, else None."""
    if encoding_of(model) != (None, None):
        return None
    env = model.get_env().get_attr("unwrapped", [0])[0]
    if getattr(env, "P", None) is None:
        return None
    optimum = value_iteration(env, gamma=float(model.gamma))
    return optimum if optimum.q.shape == tuple(model.q_table.shape) else None
