"""The bench's timing harness: its rows' envs and models, and the bare loop against ``learn``.

``learn`` and the bare loop alternate in chunks of :data:`CHUNK_STEPS` steps, so that a slow
moment of the machine hits both sides alike: the ratio of a run is the median of its chunk pairs'
ratios. The bare loop replays the actions ``learn`` took in the chunk before it, on an identical env.
"""

from __future__ import annotations

import time
import timeit
from collections.abc import Callable
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from tabular_sb3 import TabularQ
from tabular_sb3.common.presets import Preset, get_preset
from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = [
    "BENCH_ENVS",
    "CHUNK_STEPS",
    "ActionRecorder",
    "bench_model",
    "bench_preset",
    "discretizer_costs",
    "interleaved_seconds",
    "make_bench_env",
    "paired_seconds",
    "rollout_observations",
]

#: ``ENV_ID`` or ``ENV_ID:PRESET``. MountainCar's ``grid`` row is the SB3-path target's loop (a
#: ``DiscretizeObservation`` grid); its default preset tile-codes and keeps eligibility traces.
BENCH_ENVS = ("MountainCar-v0:grid", "MountainCar-v0", "CartPole-v1", "Taxi-v4")
#: The bare loop and ``learn`` alternate in chunks of this many steps (a few tens of milliseconds):
#: this machine's speed drifts from one second to the next, and two neighbouring chunks see the same.
CHUNK_STEPS = 2_000
# The course lab's MountainCar rounding, and its 4-dimensional analogue for CartPole: the baseline
# the discretizer must not exceed.
_LAB_SCALES = {"MountainCar-v0": [10, 100], "CartPole-v1": [2, 2, 20, 2]}


def bench_preset(name: str) -> Preset:
    """The preset a bench row runs: ``"ENV_ID"`` (its default preset) or ``"ENV_ID:PRESET"``.

    :param name: the row's name
    :return: the preset
    :raises ValueError: if the env id has no presets, or none of that name
    """
    env_id, _, preset_name = name.partition(":")
    preset = get_preset(env_id, preset_name or "default")
    if preset is None:
        raise ValueError(f"bench needs an env id with a preset, got {env_id}")
    return preset


class ActionRecorder(DummyVecEnv):
    """A ``DummyVecEnv`` that keeps the actions it is stepped with (in :attr:`taken`), so that the
    bare loop can step an identical env through a learner's actions: the same episodes and resets."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        #: The actions of the steps since the list was last cleared.
        self.taken: list[np.ndarray] = []

    def step_async(self, actions: np.ndarray) -> None:
        super().step_async(actions)
        self.taken.append(actions)


def make_bench_env(name: str, seed: int = 0) -> ActionRecorder:
    """The VecEnv both loops step: ``make_vec_env`` of the preset's env, ``n_envs=1``, keeping
    the actions it is stepped with (:class:`ActionRecorder`).

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"`` (see :func:`bench_preset`)
    :param seed: the env seed
    :return: the VecEnv
    """
    env = make_vec_env(
        bench_preset(name).env_spec().make_env, n_envs=1, seed=seed, vec_env_cls=ActionRecorder
    )
    return cast(ActionRecorder, env)


def bench_model(
    name: str, seed: int, algorithm: type[TabularAlgorithm] = TabularQ, env: VecEnv | None = None
) -> TabularAlgorithm:
    """The model a row trains: ``algorithm`` with the preset's hyperparameters on :func:`make_bench_env`.

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"`` (see :func:`bench_preset`)
    :param seed: the seed of the env and the model
    :param algorithm: TabularQ or another registered tabular algorithm's class
    :param env: the env to train on (None: a new :func:`make_bench_env`)
    """
    preset = bench_preset(name)
    env = make_bench_env(name, seed) if env is None else env
    return algorithm(env, seed=seed, **dict(preset.hyperparameters))


def paired_seconds(
    name: str,
    steps: int,
    seed: int = 0,
    chunk: int = CHUNK_STEPS,
    algorithm: type[TabularAlgorithm] = TabularQ,
) -> list[tuple[float, float]]:
    """Seconds of the bare loop and of ``TabularQ.learn``, chunk by chunk, interleaved.

    ``learn`` runs with the preset's hyperparameters, resumed chunk after chunk
    (``reset_num_timesteps=False``: its per-call setup is timed too). The bare loop then steps an
    identical VecEnv (a new one, same seed) through the actions ``learn`` just took, and does
    nothing else: the env does the same work on both sides, its episodes ending and resetting at
    the same steps, so the ratio is the algorithm's own cost, not how soon it learns to end
    episodes. Building the model is not timed.

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"`` (see :func:`bench_preset`)
    :param steps: env steps on each side
    :param seed: the seed of the envs and the model
    :param chunk: steps per chunk
    :param algorithm: the class that learns (TabularQ or another registered tabular algorithm)
    :return: ``(bare seconds, learn seconds)`` per chunk
    """
    return interleaved_seconds(name, steps, (algorithm,), seed, chunk)[0]


def interleaved_seconds(
    name: str,
    steps: int,
    algorithms: tuple[type[TabularAlgorithm], ...],
    seed: int = 0,
    chunk: int = CHUNK_STEPS,
) -> list[list[tuple[float, float]]]:
    """:func:`paired_seconds` for several algorithms at once: each has its own model and bare
    loop, and their chunk pairs take turns, the order rotating by one each round, so that the
    machine's slow moments hit every algorithm alike.

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"`` (see :func:`bench_preset`)
    :param steps: env steps on each side, for each algorithm
    :param algorithms: the classes that learn
    :param seed: the seed of the envs and the models
    :param chunk: steps per chunk
    :return: for each algorithm, ``(bare seconds, learn seconds)`` per chunk
    """
    sides = []
    for algorithm in algorithms:
        bare_env, learn_env = make_bench_env(name, seed), make_bench_env(name, seed)
        bare_env.reset()
        sides.append((bare_env, learn_env, bench_model(name, seed, algorithm, learn_env)))
    pairs: list[list[tuple[float, float]]] = [[] for _ in algorithms]
    for round_, start in enumerate(range(0, steps, chunk)):
        for turn in range(len(sides)):
            index = (round_ + turn) % len(sides)
            bare_env, learn_env, model = sides[index]
            started = time.perf_counter()
            model.learn(min(chunk, steps - start), reset_num_timesteps=start == 0)
            learn = time.perf_counter() - started
            started = time.perf_counter()
            for action in learn_env.taken:
                bare_env.step(action)
            pairs[index].append((time.perf_counter() - started, learn))
            learn_env.taken.clear()
            bare_env.taken.clear()
    return pairs


def rollout_observations(env_id: str, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` observations of a random rollout of ``env_id``, resetting at episode ends."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    observations: list[np.ndarray] = []
    while len(observations) < n:
        observations.append(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    return observations


def ns_per_call(function: Callable[[Any], Any], inputs: list[Any], repeat: int = 5) -> float:
    def loop() -> None:
        for value in inputs:
            function(value)

    return min(timeit.repeat(loop, number=1, repeat=repeat)) / len(inputs) * 1e9


def discretizer_costs(env_id: str, n_observations: int = 2_000) -> dict[str, float] | None:
    """ns per observation of ``DiscretizeObservation`` and of the course lab's inline rounding.

    The grid is the course lab's own on MountainCar (``spacing=(0.1, 0.01)``) and the preset's on CartPole.
    When the env's default preset tile-codes instead, the tile coder's cost is reported too.

    :param env_id: the env id (None is returned for natively discrete envs)
    :param n_observations: observations from a random rollout to time over
    :return: ``{"ours_ns", "lab_rounding_ns", "ratio"}`` (and ``"tile_coding_ns"``), or None
    """
    if env_id not in _LAB_SCALES:
        return None
    preset = get_preset(env_id, "lab" if env_id == "MountainCar-v0" else "default")
    observations = rollout_observations(env_id, n_observations)
    wrapper = _innermost(preset.env_spec().make_env(), "discretizer")  # type: ignore[union-attr]
    # The grid's finite bounds: CartPole's own space is infinite in its velocities.
    low = np.array(wrapper.discretizer.low, dtype=np.float32)
    scales = _LAB_SCALES[env_id]

    def lab_rounding(state: np.ndarray) -> np.ndarray:
        return np.round((state - low) * np.array(scales)).astype(int)

    ours = ns_per_call(wrapper.observation, observations)
    lab = ns_per_call(lab_rounding, observations)
    costs = {"ours_ns": ours, "lab_rounding_ns": lab, "ratio": ours / lab}
    default = get_preset(env_id)
    if default is not None and default.tile_code is not None:
        coder = _innermost(default.env_spec().make_env(), "tile_coder")
        costs["tile_coding_ns"] = ns_per_call(coder.observation, observations)
    return costs


def _innermost(env: Any, attribute: str) -> Any:
    """The wrapper of ``env`` that has ``attribute`` (a DiscretizeObservation or TileCoding)."""
    while not hasattr(env, attribute):
        env = env.env
    return env
