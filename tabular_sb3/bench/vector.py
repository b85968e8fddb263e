"""The vector path's bench (:func:`bench_vector`): Gymnasium's native vector env stepped bare, against
``TabularQ.learn`` on it, with the default callback and with a callback list, and the cost of each
part of a vector step (:func:`vector_breakdown`).

The sides take turns in chunks of :data:`VECTOR_CHUNK_STEPS` vector steps.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
import timeit
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.logger import configure

from tabular_sb3.common import kernels
from tabular_sb3.envs.registration import VECTOR_IDS
from tabular_sb3.tabular_q.batched_rule import BatchedEpsilonGreedy, BatchedQLearning
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.vector_adapter import VectorEnvAdapter
from tabular_sb3.vector import make_vector_env

__all__ = [
    "VECTOR_BENCH_ENVS",
    "VECTOR_CHUNK_STEPS",
    "VECTOR_HYPERPARAMETERS",
    "bench_vector",
    "make_bare_vector_env",
    "vector_breakdown",
]

VECTOR_BENCH_ENVS = ("CartPole-v1", "MountainCar-v0")
#: The vector bench's hyperparameters (the learning speed does not depend on them much: the work per
#: step is the same whatever the values).
VECTOR_HYPERPARAMETERS: dict[str, Any] = {
    "learning_rate": 0.1,
    "gamma": 0.99,
    "exploration_fraction": 0.3,
    "exploration_final_eps": 0.01,
}
#: The vector bench's chunk, in vector steps (256,000 env steps at N=256: about a tenth of a second,
#: long enough that ``learn``'s per-call setup and last log dump cost it about 1%).
VECTOR_CHUNK_STEPS = 1_000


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
    observations, the actions, the masks. Each part that ``tabular_sb3.tabular_q.batched.learn_vector``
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
    policy = model.policy
    explorer = BatchedEpsilonGreedy(policy.q_rows, np.random.default_rng(seed), n_envs)
    learner = BatchedQLearning(policy, model.gamma, model._td_stats, n_envs=n_envs)
    epsilon = model.exploration_rate

    recorded = _record_vector_steps(model, explorer, epsilon, recorded_steps)
    parts = _vector_parts(model, explorer, learner, recorded, seed)
    return {name: _cpu_us_per_step(function, recorded_steps) for name, function in parts.items()}


def _vector_parts(
    model: TabularQ, explorer: Any, learner: Any, recorded: tuple[Any, ...], seed: int
) -> dict[str, Callable[[int], Any]]:
    """Each part of a vector step, as a function of the recorded step's index."""
    raw_steps, replayed, rows_seen, chosen_seen = recorded
    wrapper: Any = model.env.venv  # type: ignore[union-attr]
    n_envs, n_actions, epsilon = model.n_envs, model.policy.n_actions, model.exploration_rate
    replay, replay_adapter, steps = _replay(wrapper, replayed, chosen_seen[0])
    cells_seen = [r * n_actions + c for r, c in zip(rows_seen, chosen_seen, strict=True)]
    callback = model._init_callback(None)
    step_locals: dict[str, Any] = {"self": model}
    actions = np.random.default_rng(seed).integers(n_actions, size=(len(replayed), n_envs))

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
        "env step (native vector env)": lambda k: wrapper.env.step(actions[k]),
        "discretizer (index_batch)": lambda k: wrapper.discretizer.index_batch(raw_steps[k][0]),
        "adapter (autoreset, episode stats)": adapter_step,
        "action selection": lambda k: explorer.select(rows_seen[k], epsilon),
        "TD update": update,
        "callbacks (default)": callbacks,
        "SB3 info dicts (only for callbacks that read them)": lambda k: steps[k].infos(n_envs),
        "schedules": lambda k: model.exploration_schedule(0.5),
    }


def _replay(wrapper: Any, replayed: list[tuple[Any, ...]], chosen: np.ndarray) -> tuple[Any, Any, list[Any]]:
    """A replay env of the recorded steps, its adapter, and the adapter's step of each."""
    replay = _ReplayVectorEnv(wrapper, replayed[0])
    replay_adapter = VectorEnvAdapter(replay)
    replay_adapter.reset()
    steps = []
    for recorded in replayed:
        replay._step = recorded
        steps.append(replay_adapter.step_batch(chosen))
    return replay, replay_adapter, steps


def _record_vector_steps(
    model: TabularQ, explorer: Any, epsilon: float, recorded_steps: int
) -> tuple[list[Any], list[tuple[Any, ...]], list[np.ndarray], list[np.ndarray]]:
    """The loop's inputs over ``recorded_steps`` steps, stepping the bare env and discretizing by
    hand as the wrapper does: the raw steps, the steps as the wrapper returns them, the rows, the
    actions."""
    wrapper: Any = model.env.venv  # type: ignore[union-attr]
    raw_steps, rows_seen, chosen_seen = [], [], []
    replayed: list[tuple[Any, ...]] = []
    rows = np.asarray(model._last_obs)
    for _ in range(recorded_steps):
        chosen = explorer.select(rows, epsilon)
        raw = wrapper.env.step(chosen)
        replayed.append((wrapper.discretizer.index_batch(raw[0]), *raw[1:4], {}))
        raw_steps.append(raw)
        rows_seen.append(rows)
        chosen_seen.append(chosen)
        rows = replayed[-1][0]
    return raw_steps, replayed, rows_seen, chosen_seen


def _cpu_us_per_step(function: Callable[[int], Any], n_steps: int) -> float:
    """CPU microseconds per call of ``function(k)`` for ``k`` in ``range(n_steps)``, the best of 5.

    CPU time, as the learn loop's own figure per CPU second: what other jobs do not take away.
    """

    def run() -> None:
        for k in range(n_steps):
            function(k)

    return min(timeit.Timer(run, timer=time.process_time).repeat(number=5, repeat=5)) / (5 * n_steps) * 1e6


def _vector_figures(timings: dict[str, list[tuple[float, float, int]]], clock: int) -> dict[str, Any]:
    """Median steps/s of each side and median ratios against the bare loop, per clock (0 wall, 1 CPU)."""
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

    return {
        "env_id": env_id,
        "n_envs": n_envs,
        "steps": steps,
        "repeats": repeats,
        "chunk_vector_steps": chunk,
        "kernels": kernels.AVAILABLE,
        **_vector_figures(timings, 0),
        # Per CPU second of this process: what the machine's other jobs do not take away.
        "cpu": _vector_figures(timings, 1),
        "breakdown_us": vector_breakdown(env_id, n_envs, seed),
        "load_average": {"before": list(load_before), "after": list(load_after)},
    }
