"""``tabular-sb3 bench``: how close ``TabularQ.learn`` runs to the bare environment loop.

Every figure is measured in one run, on one machine, and compared as a ratio within that run:

- the bare loop: the same ``make_vec_env`` VecEnv (Monitor and the preset's discretizer
  included), stepped with pre-drawn random actions and nothing else;
- ``TabularQ.learn`` on an identical VecEnv, with SB3's full per-step obligations (callbacks,
  the info buffer, the truncation bootstrap, logging);
- the discretizer's cost per observation against the course lab's inline ``np.round`` rounding;
- peak resident memory, each env measured in its own process;
- a per-step cost breakdown of the learn loop's parts, each timed on its own;
- the vector path (:func:`bench_vector`): Gymnasium's native vector env (``N = 256`` envs) stepped
  bare, against ``TabularQ.learn`` on it, with the default callback and with a callback list, and
  the cost of each part of a vector step.

The bare loop and ``learn`` alternate in chunks of :data:`CHUNK_STEPS` steps, so that a slow
moment of the machine hits both sides alike: the ratio of a run is the median of its chunk pairs'
ratios, and the report gives the median over ``repeats`` runs (fresh envs and model each). The
vector sides take turns in the same way, in chunks of :data:`VECTOR_CHUNK_STEPS` vector steps.
"""

from __future__ import annotations

import datetime
import json
import multiprocessing
import os
import platform
import resource
import statistics
import tempfile
import time
import timeit
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3 import kernels
from tabular_sb3.presets import Preset, get_preset
from tabular_sb3.schedules import step_size_parts
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.updates import TDStats, make_rule
from tabular_sb3.vector import VectorEnvAdapter, make_vector_env
from tabular_sb3.vector import learn as vector_learn
from tabular_sb3.vector.make import VECTOR_IDS
from tabular_sb3.version import __version__
from tabular_sb3.wrappers import find_discretizer

__all__ = [
    "BENCH_ENVS",
    "CHUNK_STEPS",
    "VECTOR_BENCH_ENVS",
    "VECTOR_CHUNK_STEPS",
    "VECTOR_HYPERPARAMETERS",
    "bench_env",
    "bench_vector",
    "format_report",
    "paired_seconds",
    "rollout_observations",
    "run_bench",
    "vector_breakdown",
]

#: ``ENV_ID`` or ``ENV_ID:PRESET``. MountainCar's ``grid`` row is the SB3-path target's loop (a
#: ``DiscretizeObservation`` grid); its default preset tile-codes and keeps eligibility traces.
BENCH_ENVS = ("MountainCar-v0:grid", "MountainCar-v0", "CartPole-v1", "Taxi-v4")
VECTOR_BENCH_ENVS = ("CartPole-v1", "MountainCar-v0")
#: The vector bench's hyperparameters (the learning speed does not depend on them much: the work per
#: step is the same whatever the values).
VECTOR_HYPERPARAMETERS: dict[str, Any] = {
    "learning_rate": 0.1,
    "gamma": 0.99,
    "exploration_fraction": 0.3,
    "exploration_final_eps": 0.01,
}
#: The bare loop and ``learn`` alternate in chunks of this many steps (a few tens of milliseconds):
#: this machine's speed drifts from one second to the next, and two neighbouring chunks see the same.
CHUNK_STEPS = 2_000
#: The vector bench's chunk, in vector steps (256,000 env steps at N=256: about a tenth of a second,
#: long enough that ``learn``'s per-call setup and last log dump cost it about 1%).
VECTOR_CHUNK_STEPS = 1_000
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


def make_bench_env(name: str, seed: int = 0) -> VecEnv:
    """The VecEnv both loops step: ``make_vec_env`` of the preset's env, ``n_envs=1``.

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"`` (see :func:`bench_preset`)
    :param seed: the env seed
    :return: the VecEnv
    """
    return make_vec_env(bench_preset(name).env_spec().make_env, n_envs=1, seed=seed)


def _bench_model(name: str, seed: int) -> TabularQ:
    preset = bench_preset(name)
    return TabularQ(make_bench_env(name, seed), seed=seed, **dict(preset.hyperparameters))


def paired_seconds(
    name: str, steps: int, seed: int = 0, chunk: int = CHUNK_STEPS
) -> list[tuple[float, float]]:
    """Seconds of the bare loop and of ``TabularQ.learn``, chunk by chunk, interleaved.

    The bare loop steps a VecEnv with pre-drawn random actions and does nothing else; ``learn``
    runs on an identical VecEnv (a new one, same seed) with the preset's hyperparameters, resumed
    chunk after chunk (``reset_num_timesteps=False``: its per-call setup is timed too). Building
    the model is not timed.

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"`` (see :func:`bench_preset`)
    :param steps: env steps on each side
    :param seed: the seed of the envs, the actions and the model
    :param chunk: steps per chunk
    :return: ``(bare seconds, learn seconds)`` per chunk
    """
    env = make_bench_env(name, seed)
    env.reset()
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    actions = np.random.default_rng(seed).integers(n_actions, size=(steps, 1))
    model = _bench_model(name, seed)
    pairs = []
    for start in range(0, steps, chunk):
        block = actions[start : start + chunk]
        started = time.perf_counter()
        for action in block:
            env.step(action)
        bare = time.perf_counter() - started
        started = time.perf_counter()
        model.learn(len(block), reset_num_timesteps=start == 0)
        pairs.append((bare, time.perf_counter() - started))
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


def _ns_per_call(function: Callable[[Any], Any], inputs: list[Any], repeat: int = 5) -> float:
    def loop() -> None:
        for value in inputs:
            function(value)

    return min(timeit.repeat(loop, number=1, repeat=repeat)) / len(inputs) * 1e9


def discretizer_costs(env_id: str, n_observations: int = 2_000) -> dict[str, float] | None:
    """ns per observation of ``DiscretizeObservation`` and of the course lab's inline rounding.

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


def step_breakdown(name: str, steps: int = 20_000, seed: int = 0) -> dict[str, float]:
    """Microseconds per step of each part of the learn loop, each timed on its own.

    The parts are the ones ``TabularQ._learn_online`` calls; their sum, plus the bare env step,
    should come close to the measured learn time per step.
    """
    env_id = bench_preset(name).env_id
    model = _bench_model(name, seed)
    model.learn(steps)
    env = model.get_env()
    policy = model.policy
    obs = env.reset()  # type: ignore[union-attr]
    new_obs: Any
    new_obs, _, dones, _ = env.step(np.zeros(1, dtype=np.int64))  # type: ignore[union-attr]
    rows = policy.feature_rows(obs)
    step_size, _ = step_size_parts(model.lr_schedule)
    rule = make_rule(
        policy.q_rows, policy.visits, model.gamma, TDStats(), model.trace_lambda, step_size=step_size
    )
    explorer = EpsilonGreedy(policy.n_actions, np.random.default_rng(seed), [])
    update = rule.update
    callback = model._init_callback(None)
    step_locals: dict[str, Any] = {"self": model}
    episode_length = model.num_timesteps / max(model._episode_num, 1)
    reps = [None] * 20_000

    def select(_: Any) -> Any:
        return np.array([explorer.choose(rows[0], 0.1, rule.values)])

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
        "observation to row": _ns_per_call(lambda _: policy.feature_rows(new_obs), reps),
        "TD update": _ns_per_call(lambda _: update(0, rows[0], 0, -1.0, rows[0], 0.1), reps),
        "callbacks": _ns_per_call(callbacks, reps),
        "exploration schedule": _ns_per_call(lambda _: model.exploration_schedule(0.5), reps),
        "info handling": _ns_per_call(info_handling, reps)
        + _ns_per_call(lambda _: model._update_info_buffer(ended), reps[:2_000]) / episode_length
        + _ns_per_call(lambda _: model._bootstrap_rows(ended[0]), reps[:2_000]) / episode_length,
    }
    discretizer = find_discretizer(env)
    if discretizer is not None:
        observations = rollout_observations(env_id, 2_000)
        seconds["discretizer (inside env step)"] = _ns_per_call(discretizer.index, observations)
    return {name: ns / 1_000 for name, ns in seconds.items()}


def bench_env(name: str, steps: int, repeats: int, seed: int = 0) -> dict[str, Any]:
    """Bench one env: interleaved bare and learn chunks, discretizer costs, breakdown, peak memory.

    :param name: ``"ENV_ID"`` (its default preset) or ``"ENV_ID:PRESET"``
    :param steps: env steps per run, on each side
    :param repeats: runs (each with fresh envs and a fresh model)
    :param seed: the seed of every run
    :return: the figures, JSON-ready
    """
    preset = bench_preset(name)
    env_id = preset.env_id
    bare, learn, ratios = [], [], []
    for _ in range(repeats):
        pairs = paired_seconds(name, steps, seed)
        bare.append(steps / sum(seconds for seconds, _ in pairs))
        learn.append(steps / sum(seconds for _, seconds in pairs))
        ratios.append(statistics.median(bare_s / learn_s for bare_s, learn_s in pairs))
    return {
        "env_id": env_id,
        "preset": preset.name,
        "name": name,
        "steps": steps,
        "repeats": repeats,
        "bare_steps_per_second": statistics.median(bare),
        "learn_steps_per_second": statistics.median(learn),
        "ratio": statistics.median(ratios),
        "ratios": ratios,
        "discretizer": discretizer_costs(env_id),
        "breakdown_us": step_breakdown(name, seed=seed),
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def make_bare_vector_env(env_id: str, n_envs: int) -> VectorEnv:
    """The native Gymnasium vector env of ``env_id`` (MountainCar's is tabular_sb3's), undiscretized.

    :param env_id: ``"CartPole-v1"`` or ``"MountainCar-v0"`` (or another id with a vector entry point)
    :param n_envs: the number of envs
    """
    return gym.make_vec(
        VECTOR_IDS.get(env_id, env_id), num_envs=n_envs, vectorization_mode="vector_entry_point"
    )


class _BareVectorSide:
    """A vector env stepped chunk by chunk with random actions drawn before each chunk is timed."""

    def __init__(self, env: VectorEnv, seed: int) -> None:
        env.reset(seed=seed)
        self.env = env
        self._rng = np.random.default_rng(seed)
        self._n_actions = int(env.single_action_space.n)  # type: ignore[attr-defined]

    def run(self, vector_steps: int) -> tuple[float, float, int]:
        """Wall-clock and CPU seconds of ``vector_steps`` steps, and the env steps they made."""
        actions = self._rng.integers(self._n_actions, size=(vector_steps, self.env.num_envs))
        started, cpu_started = time.perf_counter(), time.process_time()
        for action in actions:
            self.env.step(action)
        return time.perf_counter() - started, time.process_time() - cpu_started, actions.size


def _vector_model(env_id: str, n_envs: int, seed: int, log_dir: str) -> TabularQ:
    model = TabularQ(make_vector_env(env_id, n_envs), seed=seed, **VECTOR_HYPERPARAMETERS)
    # Logging on, as in a real run: CSV and TensorBoard files, dumped on the vector path's cadence.
    model.set_logger(configure(log_dir, ["csv", "tensorboard"]))
    return model


class _InfosReader(BaseCallback):
    """A callback of one's own that reads SB3's per-env info dicts at every step (successes)."""

    def __init__(self) -> None:
        super().__init__()
        self.successes = 0

    def _on_step(self) -> bool:
        self.successes += sum(1 for info in self.locals["infos"] if info.get("is_success"))
        return True


class _LearnVectorSide:
    """``TabularQ.learn`` on the vector path, resumed chunk by chunk (each call's setup and last log
    dump are timed too), with the default callback (``callbacks=""``), SB3's ``CheckpointCallback``
    and ``StopTrainingOnMaxEpisodes`` (``"sb3"``), or those and :class:`_InfosReader` (``"infos"``)."""

    def __init__(self, env_id: str, n_envs: int, seed: int, log_dir: str, callbacks: str) -> None:
        self.model = _vector_model(env_id, n_envs, seed, log_dir)
        self._log_dir = log_dir
        self._callbacks = callbacks

    def run(self, vector_steps: int) -> tuple[float, float, int]:
        """Wall-clock and CPU seconds of learning ``vector_steps * n_envs`` training steps."""
        model = self.model
        callback = None
        if self._callbacks:
            # SB3's callbacks read the step's dones; a callback of one's own may read its infos.
            sb3: list[BaseCallback] = [
                CheckpointCallback(save_freq=10**12, save_path=self._log_dir),
                StopTrainingOnMaxEpisodes(max_episodes=10**12),
            ]
            callback = CallbackList([*sb3, _InfosReader()] if self._callbacks == "infos" else sb3)
        before = model.num_timesteps
        started, cpu_started = time.perf_counter(), time.process_time()
        model.learn(vector_steps * model.n_envs, callback=callback, reset_num_timesteps=before == 0)
        return time.perf_counter() - started, time.process_time() - cpu_started, model.num_timesteps - before


class _ReplayVectorEnv(VectorEnv):
    """A vector env that returns one recorded step forever: the adapter's cost without an env's."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, template: VectorEnv, step: tuple[Any, ...]) -> None:
        self.num_envs = template.num_envs
        self.single_observation_space = template.single_observation_space
        self.single_action_space = template.single_action_space
        self.observation_space = template.observation_space
        self.action_space = template.action_space
        self._step = step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        return self._step[0], {}

    def step(self, actions: Any) -> tuple[Any, ...]:
        return self._step


def vector_breakdown(
    env_id: str, n_envs: int = 256, seed: int = 0, warmup_steps: int = 500_000, recorded_steps: int = 200
) -> dict[str, float]:
    """CPU microseconds per vector step of each part of the vector loop, each timed on its own.

    A model is trained for ``warmup_steps`` (so the table and the episodes are typical), then
    ``recorded_steps`` further steps of its loop are recorded: the raw and the discretized
    observations, the actions, the masks. Each part that ``tabular_sb3.vector.learn.learn_vector``
    runs is then timed over those recorded steps (the env step over fresh steps of the same env),
    so episode ends and reset steps come as often as in training; the sum of the parts should come
    close to the learn loop's time per vector step.

    :param env_id: ``"CartPole-v1"`` or ``"MountainCar-v0"``
    :param n_envs: the number of envs
    :param seed: the seed
    :param warmup_steps: training before the parts are timed
    :param recorded_steps: steps recorded and timed
    """
    with tempfile.TemporaryDirectory() as log_dir:
        model = _vector_model(env_id, n_envs, seed, log_dir)
        model.learn(warmup_steps)
    adapter = model.env
    if not isinstance(adapter, VectorEnvAdapter):
        raise TypeError(f"the vector bench's model must have a VectorEnvAdapter env, got {adapter!r}")
    wrapper: Any = adapter.venv
    bare = wrapper.env
    policy = model.policy
    n_actions = policy.n_actions
    explorer = vector_learn.BatchedEpsilonGreedy(policy.q_rows, np.random.default_rng(seed), n_envs)
    learner = vector_learn.BatchedQLearning(policy, model.gamma, model._td_stats, n_envs=n_envs)
    epsilon = model.exploration_rate

    # Record the loop's inputs, stepping the bare env and discretizing by hand, as the wrapper does.
    raw_steps, steps, rows_seen, chosen_seen = [], [], [], []
    replayed: list[tuple[Any, ...]] = []
    rows = np.asarray(model._last_obs)
    for _ in range(recorded_steps):
        chosen = explorer.select(rows, epsilon)
        raw = bare.step(chosen)
        replayed.append((wrapper.discretizer.index_batch(raw[0]), *raw[1:4], {}))
        raw_steps.append(raw)
        rows_seen.append(rows)
        chosen_seen.append(chosen)
        rows = replayed[-1][0]
    replay = _ReplayVectorEnv(wrapper, replayed[0])
    replay_adapter = VectorEnvAdapter(replay)
    replay_adapter.reset()
    for recorded in replayed:
        replay._step = recorded
        steps.append(replay_adapter.step_batch(chosen_seen[0]))
    cells_seen = [r * n_actions + c for r, c in zip(rows_seen, chosen_seen, strict=True)]
    callback = model._init_callback(None)
    step_locals: dict[str, Any] = {"self": model}
    actions = np.random.default_rng(seed).integers(n_actions, size=(recorded_steps, n_envs))

    def per_step(function: Callable[[int], Any]) -> float:
        def run() -> None:
            for k in range(recorded_steps):
                function(k)

        # CPU time, as the learn loop's own figure per CPU second: what other jobs do not take away.
        return (
            min(timeit.Timer(run, timer=time.process_time).repeat(number=5, repeat=5))
            / (5 * recorded_steps)
            * 1e6
        )

    def adapter_step(k: int) -> Any:
        replay._step = replayed[k]
        return replay_adapter.step_batch(chosen_seen[k])

    def update(k: int) -> Any:
        step = steps[k]
        return learner.update(
            cells_seen[k], step.rewards, step.obs, step.terminated, 0.1, step.real, step.n_real
        )

    def callbacks(k: int) -> Any:
        step_locals["dones"] = steps[k].dones
        callback.update_locals(step_locals)
        return callback.on_step()

    return {
        "env step (native vector env)": per_step(lambda k: bare.step(actions[k])),
        "discretizer (index_batch)": per_step(lambda k: wrapper.discretizer.index_batch(raw_steps[k][0])),
        "adapter (autoreset, episode stats)": per_step(adapter_step),
        "action selection": per_step(lambda k: explorer.select(rows_seen[k], epsilon)),
        "TD update": per_step(update),
        "callbacks (default)": per_step(callbacks),
        "SB3 info dicts (only for callbacks that read them)": per_step(lambda k: steps[k].infos(n_envs)),
        "schedules": per_step(lambda k: model.exploration_schedule(0.5)),
    }


def bench_vector(
    env_id: str, n_envs: int = 256, steps: int = 1_000_000, repeats: int = 5, seed: int = 0
) -> dict[str, Any]:
    """Bench the vector path: the bare native vector loop against ``TabularQ.learn`` on it.

    Five sides take turns, chunk by chunk (:data:`VECTOR_CHUNK_STEPS` vector steps each, so that a
    slow moment of the machine hits all five alike): the bare loop (the native vector env,
    undiscretized, stepped with random actions drawn before each chunk), the same loop with the
    discretizer, and ``TabularQ.learn`` with the default callback, with SB3's
    ``CheckpointCallback`` and ``StopTrainingOnMaxEpisodes`` (``*_callbacks``: they read the step's
    ``dones``), and with those and a callback of one's own that reads SB3's per-env info dicts
    (``*_infos``: only then are they built at every step); logging is on (CSV and TensorBoard).
    ``learn`` is resumed chunk after chunk, and its per-call setup and last log dump count against
    it. The bare loops count every env step; learn counts training steps (``num_timesteps``), which
    leave out ``NEXT_STEP`` reset steps, so its figure is if anything low. The ratios are per
    chunk, and medians are reported, per wall-clock second and (under ``"cpu"``) per CPU second of
    the process, which the machine's other jobs do not take away.

    :param env_id: ``"CartPole-v1"`` or ``"MountainCar-v0"``
    :param n_envs: the number of envs
    :param steps: env steps per repeat, on each side
    :param repeats: how many times ``steps``: each side takes ``steps * repeats`` steps in all
    :param seed: the seed of every side
    :return: the figures, JSON-ready, with the load average before and after
    """
    load_before = os.getloadavg()
    chunk = max(min(VECTOR_CHUNK_STEPS, steps // n_envs), 1)
    n_chunks = max(steps * repeats // (chunk * n_envs), 1)
    with tempfile.TemporaryDirectory() as log_dir:
        sides: dict[str, _BareVectorSide | _LearnVectorSide] = {
            "bare": _BareVectorSide(make_bare_vector_env(env_id, n_envs), seed),
            "discretized": _BareVectorSide(make_vector_env(env_id, n_envs), seed),
            **{
                name: _LearnVectorSide(env_id, n_envs, seed, f"{log_dir}/{name}", callbacks)
                for name, callbacks in (("learn", ""), ("callbacks", "sb3"), ("infos", "infos"))
            },
        }
        timings: dict[str, list[tuple[float, float, int]]] = {name: [] for name in sides}
        for _ in range(n_chunks):
            for name, side in sides.items():
                timings[name].append(side.run(chunk))
    load_after = os.getloadavg()

    def figures(clock: int) -> dict[str, Any]:
        rates = {name: [run[2] / run[clock] for run in runs] for name, runs in timings.items()}
        out: dict[str, Any] = {
            "bare_steps_per_second": statistics.median(rates["bare"]),
            "discretized_steps_per_second": statistics.median(rates["discretized"]),
        }
        for name, suffix in (("learn", ""), ("callbacks", "_callbacks"), ("infos", "_infos")):
            ratios = [ours / bare for ours, bare in zip(rates[name], rates["bare"], strict=True)]
            out[f"learn{suffix}_steps_per_second"] = statistics.median(rates[name])
            out[f"ratio{suffix}"] = statistics.median(ratios)
            out[f"ratios{suffix}"] = ratios
        return out

    return {
        "env_id": env_id,
        "n_envs": n_envs,
        "steps": steps,
        "repeats": repeats,
        "chunk_vector_steps": chunk,
        "kernels": kernels.AVAILABLE,
        **figures(0),
        # Per CPU second of this process: what the machine's other jobs do not take away.
        "cpu": figures(1),
        "breakdown_us": vector_breakdown(env_id, n_envs, seed),
        "load_average": {"before": list(load_before), "after": list(load_after)},
    }


def run_bench(
    envs: tuple[str, ...] = BENCH_ENVS,
    steps: int = 50_000,
    repeats: int = 5,
    json_path: str | None = None,
    vector_envs: tuple[str, ...] = VECTOR_BENCH_ENVS,
    vector_steps: int = 1_000_000,
    n_envs: int = 256,
) -> dict[str, Any]:
    """Bench each env in a fresh process (so its peak memory is its own) and gather the figures.

    :param envs: ``ENV_ID`` or ``ENV_ID:PRESET`` names (see :func:`bench_preset`)
    :param steps: env steps per run
    :param repeats: bare/learn pairs per env (and rounds of the vector runs)
    :param json_path: where to write the JSON report (None: nowhere)
    :param vector_envs: env ids for the vector path (:func:`bench_vector`; empty: none)
    :param vector_steps: env steps per vector run
    :param n_envs: envs of the vector path
    :return: the report
    """
    context = multiprocessing.get_context("spawn")
    results = []
    for env_id in envs:
        with context.Pool(1) as pool:
            results.append(pool.apply(bench_env, (env_id, steps, repeats)))
    vector_results = []
    for env_id in vector_envs:
        with context.Pool(1) as pool:
            vector_results.append(pool.apply(bench_vector, (env_id, n_envs, vector_steps, repeats)))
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
        "vector": vector_results,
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
            f"| {_row_label(result)} | {result['bare_steps_per_second']:,.0f} "
            f"| {result['learn_steps_per_second']:,.0f} "
            f"| {result['ratio']:.2f} | {cost} | {result['peak_rss_bytes'] / 2**20:.0f} MiB |"
        )
    lines += ["", "Per-step cost of the learn loop's parts (microseconds, each timed on its own):", ""]
    names = list(report["envs"][0]["breakdown_us"])
    for result in report["envs"][1:]:
        names += [name for name in result["breakdown_us"] if name not in names]
    lines.append("| part | " + " | ".join(_row_label(result) for result in report["envs"]) + " |")
    lines.append("|---|" + "---:|" * len(report["envs"]))
    for name in names:
        cells = [
            f"{result['breakdown_us'][name]:.2f}" if name in result["breakdown_us"] else ""
            for result in report["envs"]
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    per_step = [1e6 / result["bare_steps_per_second"] for result in report["envs"]]
    lines.append("| (bare env step, for scale) | " + " | ".join(f"{us:.2f}" for us in per_step) + " |")
    if report.get("vector"):
        lines += ["", *_format_vector(report["vector"])]
    return "\n".join(lines)


def _row_label(result: dict[str, Any]) -> str:
    """``MountainCar-v0 (grid)``, or the bare env id for a default preset."""
    preset = result.get("preset", "default")
    return result["env_id"] if preset == "default" else f"{result['env_id']} ({preset})"


def _format_vector(results: list[dict[str, Any]]) -> list[str]:
    sizes = sorted({result["n_envs"] for result in results})
    code = "compiled kernels (numba)"
    if not all(result.get("kernels") for result in results):
        code = 'numpy code (pip install "tabular-sb3[fast]" to compile it)'
    lines = [
        f"vector path, N={', '.join(str(n) for n in sizes)}, {code} "
        "(steps/s; ratio = TabularQ.learn / bare loop; SB3 callbacks: CheckpointCallback and "
        "StopTrainingOnMaxEpisodes; + infos: and a callback that reads SB3's per-env info dicts):",
        "",
        "| env | clock | bare vector loop | + discretizer | TabularQ.learn | ratio | with SB3 callbacks "
        "| ratio | + infos | ratio | load average (1 min) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for result in results:
        load = result["load_average"]
        for clock, figures in (("wall", result), ("CPU", result["cpu"])):
            rates = " | ".join(
                f"{figures[key]:,.0f}" for key in ("bare_steps_per_second", "discretized_steps_per_second")
            )
            learned = " | ".join(
                f"{figures[f'learn{suffix}_steps_per_second']:,.0f} | {figures[f'ratio{suffix}']:.2f}"
                for suffix in ("", "_callbacks", "_infos")
            )
            lines.append(
                f"| {result['env_id']} | {clock} | {rates} | {learned} "
                f"| {load['before'][0]:.1f} -> {load['after'][0]:.1f} |"
            )
    lines += [
        "",
        "Cost of each part of a vector step (CPU microseconds per step of all envs, each timed on its own):",
        "",
    ]
    names = list(results[0]["breakdown_us"])
    lines.append("| part | " + " | ".join(result["env_id"] for result in results) + " |")
    lines.append("|---|" + "---:|" * len(results))
    for name in names:
        cells = [f"{result['breakdown_us'].get(name, float('nan')):.1f}" for result in results]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    # The default callback reads no locals, so the default loop builds no SB3 info dicts.
    sums = [
        sum(us for name, us in result["breakdown_us"].items() if "info dicts" not in name)
        for result in results
    ]
    measured = [1e6 * result["n_envs"] / result["cpu"]["learn_steps_per_second"] for result in results]
    lines.append("| (sum, default callback) | " + " | ".join(f"{us:.1f}" for us in sums) + " |")
    lines.append("| (TabularQ.learn, per CPU second) | " + " | ".join(f"{us:.1f}" for us in measured) + " |")
    return lines
