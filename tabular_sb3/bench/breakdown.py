"""The per-step cost of each part of ``TabularQ.learn``'s loop, against the whole, in one run.

The whole is ``learn``'s time per step minus the bare loop's, in chunks interleaved with the
parts' timings. The parts are the calls the SB3 path's loop makes
(:mod:`tabular_sb3.common.tabular.sb3_path`), each timed
on its own over transitions recorded from the model's own training: the same states, actions,
episode ends and time-limit bootstraps as in ``learn``, with the preset's real rule (its per-visit
step sizes and traces) learning on a copy of the table (and of Double Q's two tables).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3 import TabularQ
from tabular_sb3.bench.timing import CHUNK_STEPS, bench_model, make_bench_env
from tabular_sb3.common.schedules import step_size_parts
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.common.tabular.explorer import EpsilonGreedy
from tabular_sb3.common.tabular.learn_run import LearnRun, step_callbacks
from tabular_sb3.common.tabular.sb3_path import bootstrap_rows, make_write

__all__ = ["ENV_EXTRA", "WHOLE", "step_breakdown"]

#: The breakdown's key for the measured whole: learn's time per step minus the bare loop's.
WHOLE = "(learn - bare loop, measured)"
#: The env step costs more inside ``learn`` than in the bare loop: a learning agent's episodes are
#: shorter (more resets), and the loop's own work leaves the env's code and data out of the caches.
ENV_EXTRA = "env step inside learn, beyond the bare loop's"
SETUP = "learn() call setup, per step of a chunk"


_RECORDED = ("actions", "new_obs", "rewards", "dones", "infos")


class _Recorder(BaseCallback):
    """Keeps the locals of each step's ``on_step`` call: what the loop hands its parts."""

    def __init__(self) -> None:
        super().__init__()
        self.steps: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        self.steps.append({key: self.locals[key] for key in _RECORDED})
        return True


def _median_us(function: Callable[[], Any], n_steps: int, repeat: int = 5) -> float:
    """Median over ``repeat`` runs of ``function()`` (one pass over ``n_steps`` steps), per step.

    :param function: one pass
    :param n_steps: the steps a pass covers
    :param repeat: how many passes
    """
    runs = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        runs.append(time.perf_counter() - started)
    return statistics.median(runs) / n_steps * 1e6


def _record(model: TabularAlgorithm, n_steps: int) -> tuple[list[list[list[int]]], list[dict[str, Any]]]:
    """``n_steps`` more steps of the model's training: each step's rows and ``on_step`` locals."""
    to_rows = model.policy.rows.rows
    first = to_rows(model._last_obs)
    recorder = _Recorder()
    model.learn(n_steps, callback=recorder, reset_num_timesteps=False)
    rows = [first] + [to_rows(step["new_obs"]) for step in recorder.steps[:-1]]
    return rows, recorder.steps


def _rule_parts(
    model: TabularAlgorithm, rows: list[Any], steps: list[dict[str, Any]]
) -> dict[str, Callable[[], Any]]:
    """Acting and learning over the recorded steps, with the preset's real rule on a table copy."""
    policy, n = model.policy, len(steps)
    constant_lr = step_size_parts(model.lr_schedule)[1]
    lr = constant_lr if constant_lr is not None else model.lr_schedule(0.5)
    write = make_write(model, 1, policy.q_rows.copy(), policy.visits.reshape(policy.q_rows.shape).copy())
    explorer = EpsilonGreedy(policy.n_actions, np.random.default_rng(0), [])
    rule = model._make_rule(explorer, write)
    explorer.track_greedy = rule.reads_greedy  # as the loop sets it
    epsilon, start = model.exploration_rate, policy.action_start
    chosen = [[int(a) - start for a in step["actions"].tolist()] for step in steps]

    def action_selection() -> None:
        for k in range(n):  # as the loop chooses for one env
            picked = [explorer.choose(rows[k][0], epsilon, rule.values)]
            if rule.hooks_choice:
                rule.after_actions(picked, [explorer.was_greedy] if rule.reads_greedy else None)
            np.array(picked) + start if start else np.array(picked)

    def td_update() -> None:
        # The loop's calls: a transition waiting for the next action (SARSA's, n-step SARSA's
        # windows) is learned once that action is known, so it is handed over here too.
        for k in range(n):
            step, done = steps[k], bool(steps[k]["dones"][0])
            reward = float(step["rewards"][0])
            if done:
                rule.learn_final(
                    0, rows[k][0], chosen[k][0], reward, bootstrap_rows(model, step["infos"][0]), lr
                )
            else:
                rule.learn(0, rows[k][0], chosen[k][0], reward, rows[(k + 1) % n][0], lr)
            if rule.hooks_choice:
                rule.after_actions([chosen[(k + 1) % n][0]], None)

    def loop_statements() -> None:  # what _steps and _learn_step do besides calling the parts
        for k in range(n):
            step = steps[k]
            model.num_timesteps += 0
            model._last_obs = step["new_obs"]
            progress = 1.0 - k / n
            model._current_progress_remaining = progress
            for i, (state, action, reward, done) in enumerate(
                zip(rows[k], chosen[k], step["rewards"].tolist(), step["dones"].tolist(), strict=True)
            ):
                _ = (i, state, action, reward, done, lr)
            model._n_updates += 0

    return {
        "action selection": action_selection,
        "observation to row": lambda: [policy.rows.one_env(step["new_obs"]) for step in steps],
        "TD update": td_update,
        "loop statements (the rest of the SB3 path's loop)": loop_statements,
    }


def _sb3_parts(model: TabularAlgorithm, steps: list[dict[str, Any]]) -> dict[str, Callable[[], Any]]:
    """SB3's per-step obligations over the recorded steps: callbacks, schedules, episode ends."""
    n, per_visit = len(steps), step_size_parts(model.lr_schedule)[1] is None
    callback = model._init_callback(None)
    call_back = step_callbacks(callback, {"self": model})  # None: learn() calls nothing per step
    run = LearnRun(model, model.get_env(), callback, model.num_timesteps + n, None, None)  # type: ignore[arg-type]
    ends = [k for k in range(n) if steps[k]["dones"].any()]

    def callbacks() -> None:
        if call_back is not None:
            for step in steps:
                call_back(*(step[key] for key in _RECORDED))

    def info_handling() -> None:
        for step in steps:
            done_list = step["dones"].tolist()
            if done_list.count(True):
                model._update_info_buffer(step["infos"], step["dones"])
            step["rewards"].tolist()

    def schedules() -> None:
        for k in range(n):
            progress = 1.0 - k / n
            model.exploration_schedule(progress)
            if per_visit:
                model.lr_schedule(progress)

    def episode_ends() -> None:
        for _ in ends:
            run.start_rollout()
            run.learned(1)  # the count, the train/* record, the rollout's end

    return {
        "callbacks": callbacks,
        "exploration schedule": schedules,
        "info handling": info_handling,
        "episode ends (counts, logs, rollout callbacks)": episode_ends,
    }


def step_breakdown(
    name: str, steps: int = 20_000, seed: int = 0, algorithm: type[TabularAlgorithm] = TabularQ
) -> dict[str, float]:
    """Microseconds per step of each part of the learn loop, and of the whole they should add up to.

    The model trains ``steps`` steps first (a typical table and episodes), then 2,000 more are
    recorded. Five rounds follow, each timing every part once over the recorded steps, then a
    :data:`~.timing.CHUNK_STEPS` chunk of the bare loop and one of the model's training, so that
    the parts and the whole see the same moments of the machine; each figure is the median of its
    five. ``learn``'s per-call setup counts per step of a chunk, as the bench resumes it. The env
    step inside ``learn`` (:data:`ENV_EXTRA`) is timed around each of its calls in the training chunk.

    :param name: ``"ENV_ID"`` or ``"ENV_ID:PRESET"``
    :param steps: training before the parts are timed
    :param seed: the seed of the model and the envs
    :param algorithm: TabularQ or another registered tabular algorithm's class
    :return: ``{part: microseconds per step}``, the whole under :data:`WHOLE`
    """
    model = bench_model(name, seed, algorithm)
    model.learn(steps)
    rows, recorded = _record(model, 2_000)
    extra = {name: getattr(model, name).copy() for name in model.extra_tables}  # Double Q's rule writes them
    runs = {**_rule_parts(model, rows, recorded), **_sb3_parts(model, recorded)}
    rounds = _rounds(model, name, seed, runs, len(recorded), restore=extra)
    return {part: statistics.median(figures) for part, figures in rounds.items()}


def _rounds(
    model: TabularAlgorithm,
    name: str,
    seed: int,
    runs: dict[str, Callable[[], Any]],
    n_recorded: int,
    count: int = 5,
    restore: dict[str, np.ndarray] | None = None,
) -> dict[str, list[float]]:
    """Each part's microseconds per step in each round, then the env step inside ``learn`` beyond
    the bare loop's and the whole (``learn`` minus the bare loop), from interleaved chunks."""
    bare_env = make_bench_env(name, seed)
    bare_env.reset()
    n_actions = int(bare_env.action_space.n)  # type: ignore[attr-defined]
    actions = np.random.default_rng(seed).integers(n_actions, size=(CHUNK_STEPS, 1))
    env: Any = model.get_env()
    env_step, inside = env.step, [0.0]

    def timed_step(chosen: np.ndarray) -> Any:
        started = time.perf_counter()
        out = env_step(chosen)
        inside[0] += time.perf_counter() - started
        return out

    figures: dict[str, list[float]] = {part: [] for part in [*runs, SETUP, ENV_EXTRA, WHOLE]}
    env.step = timed_step  # an instance attribute over the class's method, removed below
    try:
        for _ in range(count):
            for part, run in runs.items():
                figures[part].append(_median_us(run, n_recorded, repeat=1))
            for table, values in (restore or {}).items():
                getattr(model, table)[...] = values
            figures[SETUP].append(
                _median_us(lambda: model.learn(1, reset_num_timesteps=False), CHUNK_STEPS, 1)
            )
            started = time.perf_counter()
            for action in actions:
                bare_env.step(action)
            bare = time.perf_counter() - started
            inside[0] = 0.0
            started = time.perf_counter()
            model.learn(CHUNK_STEPS, reset_num_timesteps=False)
            figures[WHOLE].append((time.perf_counter() - started - bare) / CHUNK_STEPS * 1e6)
            figures[ENV_EXTRA].append((inside[0] - bare) / CHUNK_STEPS * 1e6)
    finally:
        del env.step
    return figures
