"""``make_vector_env``: a preset's discretization around a Gymnasium vector env."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.vector import VectorEnv

from tabular_sb3.common.checks import check_positive_int
from tabular_sb3.common.presets import get_preset, preset_names
from tabular_sb3.common.vector_wrappers import DiscretizeVectorObservation
from tabular_sb3.envs.registration import VECTOR_IDS

__all__ = ["make_vector_env"]


def make_vector_env(env_id: str, num_envs: int, preset: str | None = None, **make_kwargs: Any) -> VectorEnv:
    """A vector env of ``env_id`` with its preset's discretization, ready for ``TabularQ``.

    The env is ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` when the id has a
    vector entry point (CartPole; MountainCar through :data:`MOUNTAIN_CAR_ID`), else a
    ``SyncVectorEnv``; the preset's grid goes around it as a :class:`DiscretizeVectorObservation`.
    The preset's hyperparameters are not applied: pass your own to ``TabularQ``.

    :param env_id: a Gymnasium id
    :param num_envs: the number of envs
    :param preset: the preset whose grid and time limit to use (default: ``"default"``, or
        ``"grid"`` when the default preset tile-codes, as MountainCar's does)
    :param make_kwargs: extra arguments of the env's constructor
    :return: the vector env
    :raises ValueError: if the preset shapes rewards or tile-codes, which this path does not do

    >>> envs = make_vector_env("MountainCar-v0", num_envs=8)
    >>> envs.num_envs, envs.single_observation_space, envs.unwrapped.__class__.__name__
    (8, Discrete(100), 'MountainCarVectorEnv')
    """
    check_positive_int("num_envs", num_envs)
    if preset is None:
        default = get_preset(env_id)
        tiled = default is not None and default.tile_code is not None
        preset = "grid" if tiled and "grid" in preset_names(env_id) else "default"
    found = get_preset(env_id, preset)
    vector_id = VECTOR_IDS.get(env_id, env_id)
    if found is not None:
        if found.tile_code is not None or found.early_termination_penalty is not None:
            raise ValueError(
                f"the {preset!r} preset of {env_id} uses tile coding or reward shaping, which "
                "make_vector_env does not build"
            )
        if found.max_episode_steps is not None:
            make_kwargs.setdefault("max_episode_steps", found.max_episode_steps)
    mode = "vector_entry_point" if gym.spec(vector_id).vector_entry_point is not None else "sync"
    envs = gym.make_vec(vector_id, num_envs=num_envs, vectorization_mode=mode, **make_kwargs)
    if found is None or found.discretize is None:
        return envs
    return DiscretizeVectorObservation(envs, **dict(found.discretize))
