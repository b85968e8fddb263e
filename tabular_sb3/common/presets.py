"""Presets: how ``TabularQ("<env id>")`` builds, discretizes and trains a known env.

A preset is data: the env id, the :class:`~tabular_sb3.common.wrappers.DiscretizeObservation` arguments for
continuous observations, hyperparameter defaults, an optional time limit or reward shaping, and the
env's success criterion (used by the evaluation callback). ``TabularQ("MountainCar-v0")`` uses the
``"default"`` preset of that id; ``TabularQ("MountainCar-v0", preset="lab")`` the course lab's exact
settings. Arguments given to ``TabularQ`` explicitly win over the preset's.

The model file stores the full environment description a preset produced (not just its name), an
:class:`~tabular_sb3.common.env_spec.EnvSpec` so a loaded model rebuilds the env
it was trained on even if a later version changes the preset.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from tabular_sb3.common.env_spec import EnvSpec, SuccessCriterion
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tile_coding import TileCoding
from tabular_sb3.common.wrappers import OBSERVATION_WRAPPERS, DiscretizeObservation

__all__ = ["PRESETS", "Preset", "get_preset", "preset_names"]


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
    :param observation_wrapper: the name of an observation wrapper put before the grid or tile
        coder (:data:`~tabular_sb3.common.wrappers.OBSERVATION_WRAPPERS`), or None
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
    observation_wrapper: str | None = None

    def env_spec(self) -> EnvSpec:
        """The env description this preset produces, as stored in model files."""
        discretizer = tile_coding = None
        probe = gym.make(self.env_id)
        if self.observation_wrapper is not None:
            probe = OBSERVATION_WRAPPERS[self.observation_wrapper](probe)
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
            observation_wrapper=self.observation_wrapper,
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
            "Tile coding (8 tilings of 9x9x9x9 tiles) over the two joint angles (AcrobotAngles) and "
            "velocities, with Watkins's Q(lambda=0.9) and step size 0.5; optimistic zero values with "
            "gamma=1 explore without random actions.",
            # The angles, not their cosines and sines: tiles then cut where the dynamics change. 8
            # intervals per dimension ended 50k steps at -81 to -85 (3 seeds); 6 ended 60k at -84 to -99.
            hyperparameters={"learning_rate": 0.5, "trace_lambda": 0.9, **_OPTIMISTIC_GREEDY},
            tile_code={"tiles": 8, "n_tilings": 8},
            success=_REACHES_GOAL,
            observation_wrapper="AcrobotAngles",
        ),
        Preset(
            "Acrobot-v1",
            "grid",
            "A plain grid: 4 bins per cosine/sine and 6 per angular velocity, the default before tile "
            "coding; optimistic zero values with gamma=1.",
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
