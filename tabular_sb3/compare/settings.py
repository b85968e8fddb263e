"""The algorithms a comparison knows, and their hyperparameters with where they come from.

Every algorithm of the registry (:data:`tabular_sb3.algorithms.TABULAR_ALGORITHMS`) is a tabular
algorithm here, built from the env id's preset as TabularQ is; ``dqn`` is SB3's DQN with
rl-baselines3-zoo's tuned hyperparameters.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from functools import cache
from importlib import resources
from typing import Any

import gymnasium as gym
import stable_baselines3
import torch

from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.schedules import SerializableSchedule, schedule_to_json
from tabular_sb3.version import __version__

__all__ = [
    "ALGORITHMS",
    "DEFAULT_TIMESTEPS",
    "DQN",
    "algorithm_label",
    "default_timesteps",
    "dqn_settings",
    "is_tabular",
    "known_algorithms",
    "package_versions",
    "tabular_q_settings",
    "tabular_settings",
    "zoo_entry",
    "zoo_source",
]

DQN = "dqn"
ALGORITHMS = ("tabular_q", DQN)
"""What ``--algos`` runs by default: TabularQ against DQN."""
# Env ids without rl-zoo values train every algorithm this long.
DEFAULT_TIMESTEPS = 100_000


def known_algorithms() -> tuple[str, ...]:
    """Every name ``--algos`` accepts: the registry's, read now (it may grow), then ``dqn``."""
    return (*TABULAR_ALGORITHMS, DQN)


def is_tabular(algo: str) -> bool:
    """Whether ``algo`` names an algorithm of the registry (built from presets, its table drawn).

    :param algo: an ``--algos`` name
    """
    return algo in TABULAR_ALGORITHMS


def algorithm_label(algo: str) -> str:
    """The name a report gives an algorithm: its class's (``TabularQ``, ``TabularSARSA``), or ``DQN``.

    :param algo: an ``--algos`` name
    :raises ValueError: for a name that is neither
    """
    if algo == DQN:
        return "DQN"
    if algo in TABULAR_ALGORITHMS:
        return TABULAR_ALGORITHMS[algo].__name__
    raise ValueError(f"unknown algorithm {algo!r}; choose from {', '.join(known_algorithms())}")


# ------------------------------------------------------------------------ rl-zoo hyperparameters
@cache
def _zoo() -> dict[str, Any]:
    text = resources.files("tabular_sb3.compare").joinpath("zoo_dqn.json").read_text(encoding="utf-8")
    return json.loads(text)


def zoo_source() -> dict[str, str]:
    """Where the DQN hyperparameters come from (repository, file, commit)."""
    return dict(_zoo()["source"])


def zoo_entry(env_id: str) -> dict[str, Any] | None:
    """rl-baselines3-zoo's tuned DQN entry of an env id (``n_timesteps``, ``policy``,
    ``hyperparameters``), or None if the zoo has none.

    :param env_id: a Gymnasium id
    """
    entry = _zoo()["envs"].get(env_id)
    return None if entry is None else json.loads(json.dumps(entry))  # a copy the caller may change


def default_timesteps(env_id: str) -> int:
    """The default budget of every algorithm: DQN's zoo ``n_timesteps``, else ``DEFAULT_TIMESTEPS``.

    :param env_id: a Gymnasium id
    """
    entry = zoo_entry(env_id)
    return DEFAULT_TIMESTEPS if entry is None else int(entry["n_timesteps"])


def dqn_settings(env_id: str) -> dict[str, Any]:
    """DQN's policy and keyword arguments for an env id, with where they come from.

    :param env_id: a Gymnasium id
    :return: ``{"source", "policy", "hyperparameters"}``; without zoo values the hyperparameters
        are empty: SB3's defaults
    """
    entry = zoo_entry(env_id)
    if entry is None:
        return {
            "source": (
                f"stable-baselines3 {stable_baselines3.__version__} defaults (no rl-zoo entry for {env_id})"
            ),
            "policy": "MlpPolicy",
            "hyperparameters": {},
        }
    source = zoo_source()
    return {
        "source": f"{source['repository']} {source['file']} at {source['commit'][:12]}",
        "policy": entry["policy"],
        "hyperparameters": entry["hyperparameters"],
    }


def tabular_q_settings(env_id: str) -> dict[str, Any]:
    """TabularQ's preset for an env id, as data: its name, description, hyperparameters and the
    full env description (discretizer grid included).

    Every tabular algorithm shares TabularQ's presets, so this is the settings of each of them.

    :param env_id: a Gymnasium id
    :return: ``{"source", "preset", "description", "hyperparameters", "env_spec"}``
    """
    preset = get_preset(env_id)
    if preset is None:
        return {
            "source": f"tabular_sb3 {__version__} defaults (no preset for {env_id})",
            "preset": None,
            "description": None,
            "hyperparameters": {},
            "env_spec": None,
        }
    return {
        "source": f"tabular_sb3 {__version__} preset {preset.name!r}",
        "preset": preset.name,
        "description": preset.description,
        # Through JSON, so tuples become lists as they will be in result files; schedules (e.g. a
        # PerVisitStepSize) are described as in model files.
        "hyperparameters": json.loads(json.dumps(_described(preset.hyperparameters))),
        "env_spec": preset.env_spec().to_json(),
    }


def tabular_settings(env_id: str, algo: str) -> dict[str, Any]:
    """The settings of a registry algorithm on an env id: TabularQ's preset (:func:`tabular_q_settings`),
    less ``trace_lambda`` for an algorithm without eligibility traces (it refuses one above 0).

    :param env_id: a Gymnasium id
    :param algo: a registry name
    :raises ValueError: for a name the registry does not hold
    """
    if not is_tabular(algo):
        raise ValueError(
            f"{algo!r} is not a tabular algorithm; the registry holds {', '.join(TABULAR_ALGORITHMS)}"
        )
    settings = tabular_q_settings(env_id)
    algorithm = TABULAR_ALGORITHMS[algo]
    if not getattr(algorithm, "supports_traces", True) and "trace_lambda" in settings["hyperparameters"]:
        del settings["hyperparameters"]["trace_lambda"]
        settings["source"] += f", less trace_lambda ({algorithm.__name__} has no eligibility traces)"
    return settings


def _described(hyperparameters: Mapping[str, Any]) -> dict[str, Any]:
    return {
        name: schedule_to_json(value) if isinstance(value, SerializableSchedule) else value
        for name, value in hyperparameters.items()
    }


def package_versions() -> dict[str, str]:
    """The versions that a run's result depends on; part of every run's key."""
    return {
        "tabular_sb3": __version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "torch": torch.__version__,
    }
