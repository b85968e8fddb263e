"""``tabular-sb3 bench``: how close ``TabularQ.learn`` runs to the bare environment loop.

Every figure is measured in one run, on one machine, and compared as a ratio within that run:

- the bare loop: the same ``make_vec_env`` VecEnv (Monitor and the preset's discretizer
  included), stepped with pre-drawn random actions and nothing else;
- ``TabularQ.learn`` on an identical VecEnv, with SB3's full per-step obligations (callbacks,
  the info buffer, the truncation bootstrap, logging);
- the discretizer's cost per observation against the seed lab's inline ``np.round`` rounding;
- peak resident memory, each env measured in its own process;
- a per-step cost breakdown of the learn loop's parts, each timed on its own.

Bare and learn runs alternate, ``repeats`` times, and the medians are reported, so that a slow
moment of the machine hits both sides alike.
"""

from __future__ import annotations

import datetime
import json
import multiprocessing
import os
import platform
import resource
import statistics
import time
import timeit
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.presets import get_preset
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.updates import TDStats, make_learner
from tabular_sb3.version import __version__
from tabular_sb3.wrappers import find_discretizer

__all__ = ["BENCH_ENVS", "bench_env", "format_report", "rollout_observations", "run_bench"]

BENCH_ENVS = ("MountainCar-v0", "CartPole-v1", "Taxi-v4")
# The seed lab's MountainCar rounding, and its 4-dimensional analogue for CartPole: the baseline
# the discretizer must not exceed.
_LAB_SCALES = {"MountainCar-v0": [10, 100], "CartPole-v1": [2, 2, 20, 2]}


def make_bench_env(env_id: str, seed: int = 0) -> VecEnv:
    """The VecEnv both loops step: ``make_vec_env`` of the env id's preset env, ``n_envs=1``.

    :param env_id: a Gymnasium id with a preset
    :param seed: the env seed
    :return: the VecEnv
    """
    preset = get_preset(env_id)
    if preset is None:
        raise ValueError(f"bench needs an env id with a preset, got {env_id}")
    return make_vec_env(preset.env_spec().make_env, n_envs=1, seed=seed)


def bare_loop_seconds(env_id: str, steps: int, seed: int = 0) -> float:
    """Seconds to step the VecEnv ``steps`` times with pre-drawn random actions, nothing else."""
    env = make_bench_env(env_id, seed)
    env.reset()
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    actions = np.random.default_rng(seed).integers(n_actions, size=(steps, 1))
    started = time.perf_counter()
    for action in actions:
        env.step(action)
    return time.perf_counter() - started


def learn_seconds(env_id: str, steps: int, seed: int = 0) -> float:
    """Seconds for ``TabularQ.learn(steps)`` on the same kind of VecEnv, preset hyperparameters."""
    preset = get_preset(env_id)
    model = TabularQ(make_bench_env(env_id, seed), seed=seed, **dict(preset.hyperparameters))  # type: ignore[union-attr]
    started = time.perf_counter()
    model.learn(steps)
    return time.perf_counter() - started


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


def _ns_per_call(function: Callable[[Any], Any], inputs: list[Any], repeat: int = 5) -> float:
    def loop() -> None:
        for value in inputs:
            function(value)

    return min(timeit.repeat(loop, number=1, repeat=repeat)) / len(inputs) * 1e9


def discretizer_costs(env_id: str, n_observations: int = 2_000) -> dict[str, float] | None:
    """ns per observation of ``DiscretizeObservation`` and of the seed lab's inline rounding.

    The grid is the lab's own on MountainCar (``spacing=(0.1, 0.01)``) and the preset's on CartPole.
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

    ours = _ns_per_call(wrapper.observation, observations)
    lab = _ns_per_call(lab_rounding, observations)
    costs = {"ours_ns": ours, "lab_rounding_ns": lab, "ratio": ours / lab}
    default = get_preset(env_id)
    if default is not None and default.tile_code is not None:
        coder = _innermost(default.env_spec().make_env(), "tile_coder")
        costs["tile_coding_ns"] = _ns_per_call(coder.observation, observations)
    return costs


def _innermost(env: Any, attribute: str) -> Any:
    """The wrapper of ``env`` that has ``attribute`` (a DiscretizeObservation or TileCoding)."""
    while not hasattr(env, attribute):
        env = env.env
    return env


def step_breakdown(env_id: str, steps: int = 20_000, seed: int = 0) -> dict[str, float]:
    """Microseconds per step of each part of the learn loop, each timed on its own.

    The parts are the ones ``TabularQ._learn_online`` calls; their sum, plus the bare env step,
    should come close to the measured learn time per step.
    """
    preset = get_preset(env_id)
    model = TabularQ(make_bench_env(env_id, seed), seed=seed, **dict(preset.hyperparameters))  # type: ignore[union-attr]
    model.learn(steps)
    env = model.get_env()
    policy = model.policy
    obs = env.reset()  # type: ignore[union-attr]
    new_obs: Any
    new_obs, _, dones, _ = env.step(np.zeros(1, dtype=np.int64))  # type: ignore[union-attr]
    rows = policy.vec_obs_to_rows(obs)
    learner = make_learner(
        policy.q_rows, policy.visits, policy.tiled, model.gamma, TDStats(), model.trace_lambda
    )
    explorer = EpsilonGreedy(
        learner.values, policy.n_actions, np.random.default_rng(seed), [], learner.traces
    )
    update = learner.update
    callback = model._init_callback(None)
    step_locals: dict[str, Any] = {"self": model}
    episode_length = model.num_timesteps / max(model._episode_num, 1)
    reps = [None] * 20_000

    def select(_: Any) -> Any:
        return np.array(explorer.select(rows, 0.1))

    def callbacks(_: Any) -> Any:
        step_locals["actions"] = step_locals["new_obs"] = step_locals["rewards"] = new_obs
        step_locals["dones"] = step_locals["infos"] = dones
        callback.update_locals(step_locals)
        return callback.on_step()

    def info_handling(_: Any) -> Any:
        done_list = dones.tolist()
        return True in done_list

    ended = [
        {
            "episode": {"r": -200.0, "l": 200, "t": 1.0},
            "TimeLimit.truncated": True,
            "terminal_observation": new_obs[0],
        }
    ]
    seconds = {
        "action selection": _ns_per_call(select, reps),
        "observation to row": _ns_per_call(lambda _: policy.vec_obs_to_rows(new_obs), reps),
        "TD update": _ns_per_call(lambda _: update(0, rows[0], 0, -1.0, rows[0], 0.1), reps),
        "callbacks": _ns_per_call(callbacks, reps),
        "exploration schedule": _ns_per_call(lambda _: model.exploration_schedule(0.5), reps),
        "info handling": _ns_per_call(info_handling, reps)
        + _ns_per_call(lambda _: model._update_info_buffer(ended), reps[:2_000]) / episode_length
        + _ns_per_call(lambda _: model._bootstrap_row(ended[0]), reps[:2_000]) / episode_length,
    }
    discretizer = find_discretizer(env)
    if discretizer is not None:
        observations = rollout_observations(env_id, 2_000)
        seconds["discretizer (inside env step)"] = _ns_per_call(discretizer.index, observations)
    return {name: ns / 1_000 for name, ns in seconds.items()}


def bench_env(env_id: str, steps: int, repeats: int, seed: int = 0) -> dict[str, Any]:
    """Bench one env: alternating bare and learn runs, discretizer costs, breakdown, peak memory.

    :param env_id: a Gymnasium id with a preset
    :param steps: env steps per run
    :param repeats: bare/learn pairs
    :param seed: the seed of every run
    :return: the figures, JSON-ready
    """
    bare, learn = [], []
    for _ in range(repeats):
        bare.append(steps / bare_loop_seconds(env_id, steps, seed))
        learn.append(steps / learn_seconds(env_id, steps, seed))
    ratios = [ours / theirs for ours, theirs in zip(learn, bare, strict=True)]
    return {
        "env_id": env_id,
        "steps": steps,
        "repeats": repeats,
        "bare_steps_per_second": statistics.median(bare),
        "learn_steps_per_second": statistics.median(learn),
        "ratio": statistics.median(ratios),
        "ratios": ratios,
        "discretizer": discretizer_costs(env_id),
        "breakdown_us": step_breakdown(env_id, seed=seed),
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def run_bench(
    envs: tuple[str, ...] = BENCH_ENVS, steps: int = 50_000, repeats: int = 5, json_path: str | None = None
) -> dict[str, Any]:
    """Bench each env in a fresh process (so its peak memory is its own) and gather the figures.

    :param envs: env ids with presets
    :param steps: env steps per run
    :param repeats: bare/learn pairs per env
    :param json_path: where to write the JSON report (None: nowhere)
    :return: the report
    """
    context = multiprocessing.get_context("spawn")
    results = []
    for env_id in envs:
        with context.Pool(1) as pool:
            results.append(pool.apply(bench_env, (env_id, steps, repeats)))
    report = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
        },
        "versions": {
            "tabular_sb3": __version__,
            "stable_baselines3": sb3.__version__,
            "gymnasium": gym.__version__,
        },
        "envs": results,
    }
    if json_path is not None:
        with open(json_path, "w") as file:
            json.dump(report, file, indent=2)
    return report


def format_report(report: dict[str, Any]) -> str:
    """The report as Markdown tables, as printed by ``tabular-sb3 bench`` and shown in the docs."""
    lines = [
        f"tabular-sb3 bench, {report['date']}, {report['machine']['platform']}, "
        f"{report['machine']['cpus']} CPUs",
        "",
        "| env | bare loop steps/s | TabularQ.learn steps/s | ratio | discretizer / lab rounding "
        "| peak RSS |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for result in report["envs"]:
        discretizer = result["discretizer"]
        cost = (
            f"{discretizer['ours_ns']:.0f} / {discretizer['lab_rounding_ns']:.0f} ns "
            f"= {discretizer['ratio']:.2f}"
            if discretizer
            else "n/a (discrete)"
        )
        if discretizer and "tile_coding_ns" in discretizer:
            cost += f" (preset's tile coding: {discretizer['tile_coding_ns']:.0f} ns)"
        lines.append(
            f"| {result['env_id']} | {result['bare_steps_per_second']:,.0f} "
            f"| {result['learn_steps_per_second']:,.0f} "
            f"| {result['ratio']:.2f} | {cost} | {result['peak_rss_bytes'] / 2**20:.0f} MiB |"
        )
    lines += ["", "Per-step cost of the learn loop's parts (microseconds, each timed on its own):", ""]
    names = list(report["envs"][0]["breakdown_us"])
    for result in report["envs"][1:]:
        names += [name for name in result["breakdown_us"] if name not in names]
    lines.append("| part | " + " | ".join(result["env_id"] for result in report["envs"]) + " |")
    lines.append("|---|" + "---:|" * len(report["envs"]))
    for name in names:
        cells = [
            f"{result['breakdown_us'][name]:.2f}" if name in result["breakdown_us"] else ""
            for result in report["envs"]
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    per_step = [1e6 / result["bare_steps_per_second"] for result in report["envs"]]
    lines.append("| (bare env step, for scale) | " + " | ".join(f"{us:.2f}" for us in per_step) + " |")
    return "\n".join(lines)
