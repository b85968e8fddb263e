"""Presets: how ``TabularQ("<env id>")`` builds, discretizes and trains a known env.

A preset is data: the env id, the :class:`~tabular_sb3.common.wrappers.DiscretizeObservation` arguments for
continuous observations, hyperparameter defaults, an optional time limit or reward shaping, and the
env's success criterion (used by the evaluation callback). ``TabularQ("MountainCar-v0")`` uses the
``"default"`` preset of that id; ``TabularQ("MountainCar-v0", preset="lab")`` the course lab's exact
settings. Arguments given to ``TabularQ`` explicitly win over the preset's.

The model file stores the full environment description a preset produced (not just its name), so a
loaded model rebuilds the env it was trained on even if a later version changes the preset.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tile_coding import TileCoder, TileCoding
from tabular_sb3.common.wrappers import DiscretizeObservation, EarlyTerminationPenalty

__all__ = ["PRESETS", "EnvSpec", "Preset", "SuccessCriterion", "get_preset", "preset_names"]

_SUCCESS_KINDS = ("terminated", "truncated", "return_at_least")


@dataclasses.dataclass(frozen=True)
class SuccessCriterion:
    """When an episode counts as a success.

    :param kind: ``"terminated"`` (the episode reached a terminal state, e.g. MountainCar's goal),
        ``"truncated"`` (it survived to the time limit, e.g. CartPole) or ``"return_at_least"``
    :param threshold: the return needed, for ``"return_at_least"``

    >>> SuccessCriterion("return_at_least", 1.0)(episode_return=1.0, terminated=True, truncated=False)
    True
    """

    kind: str
    threshold: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in _SUCCESS_KINDS:
            raise ValueError(f"success kind must be one of {_SUCCESS_KINDS}, got {self.kind!r}")
        needs_threshold = self.kind == "return_at_least"
        if needs_threshold != (self.threshold is not None):
            raise ValueError("a success threshold is required for 'return_at_least' and only for it")
        if self.threshold is not None and not math.isfinite(self.threshold):
            raise ValueError(f"success threshold must be finite, got {self.threshold}")

    def __call__(self, episode_return: float, terminated: bool, truncated: bool) -> bool:
        if self.kind == "terminated":
            return terminated
        if self.kind == "truncated":
            return truncated and not terminated
        return episode_return >= self.threshold  # type: ignore[operator]

    def to_json(self) -> dict[str, Any]:
        """The criterion as JSON data: ``{"kind": ..., "threshold": ...}``."""
        return {"kind": self.kind, "threshold": self.threshold}

    @classmethod
    def from_json(cls, data: Any) -> SuccessCriterion:
        """Rebuild a criterion from :meth:`to_json`'s output, checking every field (``ValueError``)."""
        if not isinstance(data, Mapping) or set(data) != {"kind", "threshold"}:
            raise ValueError(f"a success criterion must have the keys 'kind' and 'threshold', got {data!r}")
        threshold = data["threshold"]
        if threshold is not None and (isinstance(threshold, bool) or not isinstance(threshold, (int, float))):
            raise ValueError(f"success threshold must be a number or null, got {threshold!r}")
        return cls(data["kind"], None if threshold is None else float(threshold))


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """Everything needed to rebuild a training env: the id and the wrappers around it.

    Stored in model files as plain JSON (``to_json``), so ``TabularQ.make_env`` can rebuild the env.

    :param env_id: the Gymnasium id
    :param discretizer: the :class:`~tabular_sb3.common.wrappers.DiscretizeObservation` config, or None
    :param tile_coding: the :class:`~tabular_sb3.common.tile_coding.TileCoding` config, or None
    :param max_episode_steps: a time limit replacing the env's own, or None
    :param early_termination_penalty: the reward of a terminating step, or None (no shaping)
    :param success: the success criterion, or None
    :param preset: the preset name the spec came from, or None
    """

    env_id: str
    discretizer: dict[str, Any] | None = None
    tile_coding: dict[str, Any] | None = None
    max_episode_steps: int | None = None
    early_termination_penalty: float | None = None
    success: SuccessCriterion | None = None
    preset: str | None = None

    def make_env(self, **make_kwargs: Any) -> gym.Env:
        """Build the env: ``gym.make`` with the time limit, then the reward shaping and discretizer.

        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the wrapped env
        """
        if self.max_episode_steps is not None:
            make_kwargs.setdefault("max_episode_steps", self.max_episode_steps)
        env = gym.make(self.env_id, **make_kwargs)
        if self.early_termination_penalty is not None:
            env = EarlyTerminationPenalty(env, penalty=self.early_termination_penalty)
        if self.discretizer is not None:
            env = DiscretizeObservation.from_config(env, self.discretizer)
        if self.tile_coding is not None:
            env = TileCoding.from_config(env, self.tile_coding)
        return env

    def to_json(self) -> dict[str, Any]:
        """The spec as plain JSON data, as stored in model files."""
        return {
            "env_id": self.env_id,
            "discretizer": self.discretizer,
            "tile_coding": self.tile_coding,
            "max_episode_steps": self.max_episode_steps,
            "early_termination_penalty": self.early_termination_penalty,
            "success": None if self.success is None else self.success.to_json(),
            "preset": self.preset,
        }

    @classmethod
    def from_json(cls, data: Any) -> EnvSpec:
        """Rebuild a spec from :meth:`to_json`'s output, checking every field (``ValueError``)."""
        expected = {
            "env_id",
            "discretizer",
            "tile_coding",
            "max_episode_steps",
            "early_termination_penalty",
            "success",
            "preset",
        }
        if not isinstance(data, Mapping) or set(data) != expected:
            raise ValueError(f"an env spec must have the keys {sorted(expected)}")
        if not isinstance(data["env_id"], str):
            raise ValueError("env_spec.env_id must be a string")
        if data["discretizer"] is not None and not isinstance(data["discretizer"], dict):
            raise ValueError("env_spec.discretizer must be an object or null")
        steps = data["max_episode_steps"]
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise ValueError("env_spec.max_episode_steps must be a positive int or null")
        penalty = data["early_termination_penalty"]
        if penalty is not None and (
            isinstance(penalty, bool) or not isinstance(penalty, (int, float)) or not math.isfinite(penalty)
        ):
            raise ValueError("env_spec.early_termination_penalty must be a finite number or null")
        if data["preset"] is not None and not isinstance(data["preset"], str):
            raise ValueError("env_spec.preset must be a string or null")
        if data["discretizer"] is not None:
            DiscretizeObservation.check_config(data["discretizer"])
        if data["tile_coding"] is not None:
            if not isinstance(data["tile_coding"], dict):
                raise ValueError("env_spec.tile_coding must be an object or null")
            TileCoder.from_config(data["tile_coding"])
        return cls(
            env_id=data["env_id"],
            discretizer=data["discretizer"],
            tile_coding=data["tile_coding"],
            max_episode_steps=steps,
            early_termination_penalty=None if penalty is None else float(penalty),
            success=None if data["success"] is None else SuccessCriterion.from_json(data["success"]),
            preset=data["preset"],
        )


@dataclasses.dataclass(frozen=True)
class Preset:
    """A named way to build and train an env id.

    :param env_id: the Gymnasium id
    :param name: the preset's name (``"default"``, ``"lab"``, ...)
    :param description: one sentence for the docs
    :param hyperparameters: ``TabularQ`` keyword defaults
    :param discretize: ``DiscretizeObservation`` keyword arguments, or None
    :param tile_code: ``TileCoding`` keyword arguments, or None
    :param success: the env's success criterion
    :param max_episode_steps: a time limit replacing the env's own (CliffWalking has none)
    :param early_termination_penalty: the course lab's CartPole reward shaping, or None
    """

    env_id: str
    name: str
    description: str
    hyperparameters: Mapping[str, Any]
    discretize: Mapping[str, Any] | None = None
    tile_code: Mapping[str, Any] | None = None
    success: SuccessCriterion | None = None
    max_episode_steps: int | None = None
    early_termination_penalty: float | None = None

    def env_spec(self) -> EnvSpec:
        """The env description this preset produces, as stored in model files."""
        discretizer = tile_coding = None
        probe = gym.make(self.env_id)
        if self.discretize is not None:
            discretizer = DiscretizeObservation(probe, **self.discretize).config()
        if self.tile_code is not None:
            tile_coding = TileCoding(probe, **self.tile_code).config()
        probe.close()
        return EnvSpec(
            env_id=self.env_id,
            discretizer=discretizer,
            tile_coding=tile_coding,
            max_episode_steps=self.max_episode_steps,
            early_termination_penalty=self.early_termination_penalty,
            success=self.success,
            preset=self.name,
        )


def _lab_cartpole_edges(bounds: tuple[float, ...], n_edges: int = 20) -> dict[str, Any]:
    """The course lab's CartPole grid, as intended: ``np.digitize(x, np.linspace(-b, b, 20)) - 1``.

    That gives 20 indices: below the first edge the course lab wraps to the last bin (index -1); as intended,
    it clips to bin 0 instead. The top bin starts at ``b`` and is given one more bin width of room.
    """
    edges, low, high = [], [], []
    for bound in bounds:
        points = np.linspace(-bound, bound, n_edges)
        edges.append(points[1:].tolist())
        low.append(float(points[0]))
        high.append(float(points[-1] + (points[1] - points[0])))
    return {"edges": edges, "low": low, "high": high}


_REACHES_GOAL = SuccessCriterion("terminated")
# Rewards of -1 per step make zero initial values optimistic: with gamma = 1, every untried action
# looks better than a tried one, so greedy actions explore systematically and no random ones are needed.
_OPTIMISTIC_GREEDY = {
    "gamma": 1.0,
    "exploration_initial_eps": 0.0,
    "exploration_final_eps": 0.0,
    "exploration_fraction": 0.0,
}
_SURVIVES = SuccessCriterion("truncated")
_WINS = SuccessCriterion("return_at_least", 1.0)
# Grid bounds for CartPole's infinite velocities: wide enough for a balancing policy, which rarely
# leaves |cart velocity| < 3 and |pole angular velocity| < 3.5.
_CARTPOLE_BOUNDS = {"low": [-2.4, -3.0, -0.21, -3.5], "high": [2.4, 3.0, 0.21, 3.5]}
_CARTPOLE = {
    "discretize": {"bins": (1, 1, 6, 12), **_CARTPOLE_BOUNDS},
    "hyperparameters": {
        # Per-visit step sizes settle the often-visited cells, so the greedy policy stops swinging
        # once epsilon is down (a constant 0.1 fell back below 475 after first reaching it).
        "learning_rate": PerVisitStepSize(0.5, power=1.0, floor=0.02, offset=20),
        "gamma": 0.99,
        "exploration_initial_eps": 1.0,
        "exploration_final_eps": 0.0,
        "exploration_fraction": 0.5,
    },
    "success": _SURVIVES,
}
_LAB_CARTPOLE = _lab_cartpole_edges((4.8, 4.0, 0.418, 4.0))

PRESETS: dict[tuple[str, str], Preset] = {
    (preset.env_id, preset.name): preset
    for preset in (
        Preset(
            "MountainCar-v0",
            "default",
            "Tile coding (8 tilings of 9x9 tiles) with Watkins's Q(lambda=0.95) and per-visit step sizes "
            "from 0.5 down to 0.05; optimistic zero values with gamma=1 explore without random actions.",
            hyperparameters={
                "learning_rate": PerVisitStepSize(0.5, power=1.0, floor=0.05, offset=500),
                "trace_lambda": 0.95,
                **_OPTIMISTIC_GREEDY,
            },
            tile_code={"tiles": 8, "n_tilings": 8},
            success=_REACHES_GOAL,
        ),
        Preset(
            "MountainCar-v0",
            "grid",
            "A plain 10x10 grid, the tabular baseline without generalization; optimistic zero values "
            "with gamma=1 explore without random actions.",
            hyperparameters={"learning_rate": 0.1, **_OPTIMISTIC_GREEDY},
            discretize={"bins": (10, 10)},
            success=_REACHES_GOAL,
        ),
        Preset(
            "MountainCar-v0",
            "lab",
            "The course lab: its 19x15 rounding grid, Q ~ U(-1, 1), lr 0.2, gamma 0.9, epsilon 0.8 -> 0 "
            "over training (the course lab decays it per episode: use EpsilonScheduleCallback for that).",
            hyperparameters={
                "learning_rate": 0.2,
                "gamma": 0.9,
                "exploration_initial_eps": 0.8,
                "exploration_final_eps": 0.0,
                "exploration_fraction": 1.0,
                "q_init": (-1.0, 1.0),
            },
            discretize={"spacing": (0.1, 0.01)},
            success=_REACHES_GOAL,
        ),
        Preset(
            "CartPole-v1",
            "default",
            "Pole angle x angular velocity (6x12 bins), the cart's position and velocity ignored; per-visit "
            "step sizes from 0.5 down to 0.02, epsilon 1 -> 0 over the first half.",
            **_CARTPOLE,  # type: ignore[arg-type]
        ),
        Preset(
            "CartPole-v0",
            "default",
            "As CartPole-v1's default, for the 200-step version.",
            **_CARTPOLE,  # type: ignore[arg-type]
        ),
        Preset(
            "CartPole-v0",
            "lab",
            "The course lab: 20 bins per dimension over +-4.8, +-4, +-0.418, +-4 (velocities truncated), "
            "lr 0.1, gamma 0.95, epsilon 1 -> 0 over the first half, -375 when the pole falls.",
            hyperparameters={
                "learning_rate": 0.1,
                "gamma": 0.95,
                "exploration_initial_eps": 1.0,
                "exploration_final_eps": 0.0,
                "exploration_fraction": 0.5,
                "q_init": (-2.0, 0.0),
            },
            discretize=_LAB_CARTPOLE,
            success=_SURVIVES,
            early_termination_penalty=-375.0,
        ),
        Preset(
            "Acrobot-v1",
            "default",
            "4 bins per cosine/sine and 6 per angular velocity; optimistic zero values with gamma=1.",
            hyperparameters={"learning_rate": 0.1, **_OPTIMISTIC_GREEDY},
            discretize={"bins": (4, 4, 4, 4, 6, 6)},
            success=_REACHES_GOAL,
        ),
        Preset(
            "FrozenLake-v1",
            "default",
            "Slippery 4x4 lake: a small step size averages the random slips.",
            hyperparameters={"learning_rate": 0.1, "gamma": 0.99, "exploration_fraction": 0.3},
            success=_WINS,
        ),
        Preset(
            "Taxi-v4",
            "default",
            "Deterministic moves, so a large step size learns fast.",
            hyperparameters={"learning_rate": 0.5, "gamma": 0.99, "exploration_fraction": 0.1},
            success=_REACHES_GOAL,
        ),
        Preset(
            "CliffWalking-v1",
            "default",
            "Adds a 200-step time limit: the env has none, so a greedy evaluation could loop forever.",
            hyperparameters={"learning_rate": 0.5, "gamma": 0.99, "exploration_fraction": 0.1},
            success=_REACHES_GOAL,
            max_episode_steps=200,
        ),
        Preset(
            "Blackjack-v1",
            "default",
            "Undiscounted, with a small step size: the rewards are very noisy.",
            hyperparameters={"learning_rate": 0.05, "gamma": 1.0, "exploration_fraction": 0.5},
            success=_WINS,
        ),
    )
}


def preset_names(env_id: str) -> list[str]:
    """The names of the presets of an env id (empty if it has none)."""
    return sorted(name for preset_env_id, name in PRESETS if preset_env_id == env_id)


def get_preset(env_id: str, name: str = "default") -> Preset | None:
    """The preset ``name`` of ``env_id``; None if the id has no presets at all.

    :param env_id: a Gymnasium id
    :param name: the preset's name
    :return: the preset, or None when the id has none
    :raises ValueError: if the id has presets but none called ``name``
    """
    if not isinstance(name, str):
        raise TypeError(f"preset must be a string, got {name!r}")
    names = preset_names(env_id)
    if not names:
        return None
    if name not in names:
        raise ValueError(f"{env_id} has no preset {name!r}; its presets are {names}")
    return PRESETS[(env_id, name)]
