"""Executing run specs: one run (:func:`execute_run`), its stored result, and the backends.

:func:`execute_run` is self-contained: a :class:`~tabular_sb3.compare.config.RunSpec` in, a
:class:`RunOutcome` out, with the result written atomically to the run's folder. A backend is
anything that maps it over a list of specs (:class:`Backend`); :class:`LocalBackend` uses a local
process pool. Another backend (a cluster, say) registers itself in :data:`BACKENDS`, as
:mod:`tabular_sb3.compare.ray_backend` does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import enum
import json
import multiprocessing
import os
import pathlib
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.callbacks import RECORD_SCALARS, PeriodicEvalCallback
from tabular_sb3.compare.config import EVAL_SEED_OFFSET, FINAL_EVAL_SEED_OFFSET, CompareConfig, RunSpec
from tabular_sb3.compare.optimality import final_figures
from tabular_sb3.compare.tb_logging import EvalFigures, log_final_evaluation, remove_earlier_attempts
from tabular_sb3.compare.validate import result_problem
from tabular_sb3.schedules import schedule_from_json, schedule_to_json
from tabular_sb3.tabular_q import TabularQ

__all__ = [
    "BACKENDS",
    "RESULT_FORMAT",
    "Backend",
    "LocalBackend",
    "RunOutcome",
    "execute_run",
    "failure_outcome",
    "load_result",
    "read_result",
    "relocate_result",
    "write_result",
]

RESULT_FILE = "result.json"
TRACEBACK_FILE = "traceback.txt"
LOG_FILE = "run.log"
RESULT_FORMAT = 1
# What the result records of each model, after construction: the values it really trained with.
_EFFECTIVE = {
    "tabular_q": (
        "learning_rate",
        "gamma",
        "exploration_fraction",
        "exploration_initial_eps",
        "exploration_final_eps",
        "q_init",
        "trace_lambda",
    ),
    "dqn": (
        "learning_rate",
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "gamma",
        "train_freq",
        "gradient_steps",
        "target_update_interval",
        "exploration_fraction",
        "exploration_initial_eps",
        "exploration_final_eps",
        "max_grad_norm",
        "policy_kwargs",
    ),
}
_RECORD_FIELDS = (*RECORD_SCALARS, "episode_rewards", "episode_lengths")


@dataclasses.dataclass
class RunOutcome:
    """What became of one run.

    :param spec: the run
    :param status: ``"finished"`` or ``"failed"``
    :param result: the stored result (``result.json``'s content) when finished
    :param error: ``"ErrorType: message"`` when failed
    :param traceback_path: where a failure's traceback was written
    """

    spec: RunSpec
    status: str
    result: dict[str, Any] | None = None
    error: str | None = None
    traceback_path: str | None = None


# ------------------------------------------------------------------------------- one run
OnSteps = Callable[[int], None]
# A run reports its steps this many times (and once more at its end): often enough for the
# progress bar, rarely enough to cost nothing next to the steps.
PROGRESS_REPORTS = 100


class _Clock(BaseCallback):
    """Seeds the eval env once the evaluation callback has built it, times training, and reports
    the steps taken to ``progress`` every ``spec.timesteps / PROGRESS_REPORTS`` steps.

    Listed after the :class:`PeriodicEvalCallback`, so its start is the evaluation's start too.
    """

    def __init__(
        self, evaluation: PeriodicEvalCallback, eval_seed: int, progress: OnSteps | None, every: int
    ) -> None:
        super().__init__()
        self.evaluation = evaluation
        self.eval_seed = eval_seed
        self.progress = progress
        self.every = max(1, every)
        self.next_report = self.every
        self.started = 0.0
        self.seconds = 0.0

    def _on_training_start(self) -> None:
        self.evaluation.eval_env.seed(self.eval_seed)
        self.started = time.perf_counter()

    def _on_step(self) -> bool:
        if self.progress is not None and self.num_timesteps >= self.next_report:
            self._report()
            self.next_report = (self.num_timesteps // self.every + 1) * self.every
        return True

    def _on_training_end(self) -> None:
        self.seconds = time.perf_counter() - self.started
        if self.progress is not None:
            self._report()

    def _report(self) -> None:
        try:
            self.progress(self.num_timesteps)  # type: ignore[misc]
        except Exception:  # a display that went away (a closed queue) must not fail the run
            self.progress = None


def build_model(spec: RunSpec) -> BaseAlgorithm:
    """The model of a run, from its spec's hyperparameters only (the spec is the whole truth).

    TabularQ: ``TabularQ(env_id, preset=..., **preset hyperparameters)``, which equals
    ``TabularQ(env_id)``; DQN: ``DQN(policy, env_id, **rl-zoo hyperparameters)``.

    :param spec: the run
    :return: the model, logging under ``spec.tensorboard_root`` (``learn`` names its folder)
    """
    common: dict[str, Any] = {
        "seed": spec.seed,
        "verbose": 0,
        "tensorboard_log": str(spec.tensorboard_root),
    }
    hyperparameters = dict(spec.settings["hyperparameters"])
    if spec.algo == "tabular_q":
        # Schedules travel in the spec as the model file describes them; rebuild the objects.
        hyperparameters = {
            name: schedule_from_json(value, name) if isinstance(value, dict) else value
            for name, value in hyperparameters.items()
        }
        if spec.settings.get("preset") is not None:
            common["preset"] = spec.settings["preset"]
        return TabularQ(spec.env_id, **hyperparameters, **common)
    if spec.algo == "dqn":
        return DQN(spec.settings["policy"], spec.env_id, **hyperparameters, **common)
    raise ValueError(f"unknown algorithm {spec.algo!r}")


def _jsonable(value: Any) -> Any:
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(key): _jsonable(item) for key, item in value.items()}
    if isinstance(value, enum.Enum):  # SB3's TrainFrequencyUnit
        return _jsonable(value.value)
    if isinstance(value, (list, tuple)):  # tuples include SB3's TrainFreq
        return [_jsonable(item) for item in value]
    try:
        return schedule_to_json(value)  # a schedule, described as in model files
    except TypeError:
        return repr(value)  # e.g. a callable schedule that has no JSON form


def _effective_hyperparameters(spec: RunSpec, model: BaseAlgorithm) -> dict[str, Any]:
    values = {name: _jsonable(getattr(model, name, None)) for name in _EFFECTIVE[spec.algo]}
    values["policy"] = type(model.policy).__name__
    return values


def _record(record: dict[str, Any]) -> dict[str, Any]:
    return {name: _jsonable(record[name]) for name in _RECORD_FIELDS}


def _without_drawing(record: dict[str, Any], drawn: Sequence[float], index: int) -> dict[str, Any]:
    """An evaluation's record with the TensorBoard pictures' drawing taken out of its wall_time.

    The callback counts the drawing (it runs after each evaluation, inside it) as evaluation time,
    never as training time; without this, TabularQ's wall_time would also hold it and DQN's not.
    """
    if index >= len(drawn):
        return record
    return {**record, "wall_time": record["wall_time"] - drawn[index]}


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _train_and_evaluate(spec: RunSpec, progress: OnSteps | None = None) -> dict[str, Any]:
    # One thread per worker: runs are parallel over processes, and torch's own threads would fight
    # over the same cores (and distort every steps/s figure). Set before the model is built.
    torch.set_num_threads(1)
    started_at = _now()
    # A run that is executed replaces the logs of any earlier attempt of its (algo, seed).
    remove_earlier_attempts(spec.tensorboard_root, spec.tb_log_name)
    model = build_model(spec)
    # TabularQ's table as pictures at each evaluation (DQN has no table to draw).
    figures = EvalFigures() if spec.algo == "tabular_q" else None
    evaluation = PeriodicEvalCallback(
        spec.env_id,
        callback_after_eval=figures,
        eval_freq=spec.eval_freq,
        n_eval_episodes=spec.n_eval_episodes,
        deterministic=True,
        log_path=str(spec.run_dir),
        verbose=0,
    )
    every = spec.timesteps // PROGRESS_REPORTS
    clock = _Clock(evaluation, spec.seed + EVAL_SEED_OFFSET, progress, every)
    model.learn(spec.timesteps, callback=[evaluation, clock], tb_log_name=spec.tb_log_name)
    drawn = figures.seconds_after if figures is not None else []
    history = [
        _without_drawing(_record(record), drawn, index) for index, record in enumerate(evaluation.history)
    ]
    figure_seconds = drawn[-1] if drawn else 0.0
    wall_seconds = clock.seconds - figure_seconds
    eval_seconds = history[-1]["wall_time"] - history[-1]["train_time"] if history else 0.0
    train_seconds = wall_seconds - eval_seconds
    # The final evaluation: same callback, same rule, from the same start states for every algorithm.
    evaluation.eval_env.seed(spec.seed + FINAL_EVAL_SEED_OFFSET)
    final = evaluation.evaluate_once(spec.final_eval_episodes)
    optimality = final_figures(spec.env_id, model)  # Q* for envs with P; logged with the final eval
    tensorboard_run = pathlib.Path(model.logger.get_dir() or spec.tensorboard_dir)
    log_final_evaluation(model, final)
    return {
        "format": RESULT_FORMAT,
        "key": spec.key,
        "run_id": spec.run_id,
        "spec": spec.to_json(),
        "started": started_at,
        "finished": _now(),
        "timesteps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "wall_seconds": wall_seconds,
        "eval_seconds": eval_seconds,
        "figure_seconds": figure_seconds,
        "steps_per_second": model.num_timesteps / train_seconds,
        "history": history,
        "final": {
            name: _jsonable(final[name])
            for name in (
                "mean_reward",
                "std_reward",
                "mean_ep_length",
                "min_ep_length",
                "max_ep_length",
                "success_rate",
                "episode_rewards",
                "episode_lengths",
            )
        },
        "effective_hyperparameters": _effective_hyperparameters(spec, model),
        "optimality": optimality,
        "tensorboard": [str(tensorboard_run)],
        "worker": {
            "pid": os.getpid(),
            "torch_threads": torch.get_num_threads(),
            # The machine's load over the last minute as the run ended: timings depend on it.
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        },
    }


def write_failure(spec: RunSpec, text: str) -> str:
    """Write a failure's traceback into the run's folder.

    :return: the file's path
    """
    spec.run_dir.mkdir(parents=True, exist_ok=True)
    path = spec.run_dir / TRACEBACK_FILE
    path.write_text(text, encoding="utf-8")
    return str(path)


def failure_outcome(spec: RunSpec, error: BaseException, text: str | None = None) -> RunOutcome:
    """A failed run's outcome, with its traceback written into the run's folder.

    :param spec: the run
    :param error: what it raised, or what its backend raised for it (a worker that died)
    :param text: the traceback to write (default: ``error``'s)
    :return: the outcome, ``"failed"``
    """
    path = write_failure(spec, "".join(traceback.format_exception(error)) if text is None else text)
    return RunOutcome(spec, "failed", error=f"{type(error).__name__}: {error}", traceback_path=path)


def execute_run(spec: RunSpec, progress: OnSteps | None = None) -> RunOutcome:
    """Train and evaluate one run, and store its result; a failure is returned, not raised.

    The run's prints and warnings go to ``run.log`` in its folder, a failure's traceback to
    ``traceback.txt``. This is the function every backend executes.

    :param spec: the run
    :param progress: called with the steps taken so far, about :data:`PROGRESS_REPORTS` times
        during training and once at its end (for a progress display; it changes nothing in the run)
    :return: its outcome
    """
    spec.run_dir.mkdir(parents=True, exist_ok=True)
    (spec.run_dir / TRACEBACK_FILE).unlink(missing_ok=True)
    try:
        with (
            open(spec.run_dir / LOG_FILE, "w", encoding="utf-8") as log,
            contextlib.redirect_stdout(log),
            contextlib.redirect_stderr(log),
        ):
            result = _train_and_evaluate(spec, progress)
        write_result(spec.run_dir, result)
    except Exception as error:
        return failure_outcome(spec, error)
    return RunOutcome(spec, "finished", result=result)


# ------------------------------------------------------------------------------ stored results
def write_result(run_dir: pathlib.Path, result: dict[str, Any]) -> pathlib.Path:
    """Write ``result.json`` atomically: a temporary file, then a rename, so that an interrupted
    write never leaves a half result that a later invocation would take as finished.

    :param run_dir: the run's folder
    :param result: the result
    :return: the file's path
    """
    path = run_dir / RESULT_FILE
    temporary = run_dir / f".{RESULT_FILE}.{os.getpid()}.tmp"
    with open(temporary, "w", encoding="utf-8") as file:
        json.dump(result, file, indent=1, allow_nan=False)
        file.flush()
        os.fsync(file.fileno())
    os.replace(temporary, path)
    return path


def relocate_result(result: dict[str, Any], spec: RunSpec) -> dict[str, Any]:
    """A result computed under another output folder (a remote worker's scratch folder), with its
    paths moved under ``spec.out``: the result a run in ``spec.out`` itself would have stored.

    :param result: the result, whose ``spec`` differs from ``spec`` by ``out`` only
    :param spec: the run, with the caller's output folder
    :return: a new result
    """
    runs = [pathlib.Path(path).name for path in result["tensorboard"]]
    return {
        **result,
        "spec": spec.to_json(),
        "tensorboard": [str(spec.tensorboard_root / run) for run in runs],
    }


def read_result(spec: RunSpec) -> tuple[dict[str, Any] | None, str | None]:
    """The stored result of a run with exactly this configuration, or why there is none.

    :param spec: the run
    :return: ``(result, None)``; ``(None, None)`` when the run has stored none; ``(None, reason)``
        when its ``result.json`` is damaged (:func:`~tabular_sb3.compare.validate.result_problem`)
    """
    path = spec.run_dir / RESULT_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError) as error:
        return None, f"it cannot be read: {error}"
    try:
        result = json.loads(text)
    except ValueError as error:
        return None, f"it is not JSON: {error}"
    problem = result_problem(result, spec.key, RESULT_FORMAT)
    return (None, problem) if problem is not None else (result, None)


def load_result(spec: RunSpec) -> dict[str, Any] | None:
    """The stored result of a run with exactly this configuration, or None (none, or damaged).

    :param spec: the run
    """
    return read_result(spec)[0]


# ------------------------------------------------------------------------------------ backends
OnOutcome = Callable[[RunOutcome], None]
OnProgress = Callable[[str, int], None]
"""``on_progress(run_id, steps)``: a run has taken ``steps`` env steps so far."""
# How often the driver looks at the workers' progress reports while it waits for runs to end.
PROGRESS_POLL_SECONDS = 0.5


class Backend(Protocol):
    """Executes run specs: each with :func:`execute_run`, wherever the backend runs it.

    ``run`` returns one outcome per spec, in the specs' order, and calls ``on_outcome`` as each
    run ends (for the progress display). A failed run is an outcome, never an exception. A backend
    whose workers cannot write to ``spec.out`` brings their files back and stores them
    (:mod:`tabular_sb3.compare.gather`), or returns the results and the caller stores them. A
    backend that can, passes the steps its workers report (:func:`execute_run`'s ``progress``) to
    ``on_progress``, in the caller's process; one that cannot ignores it, and the display then
    moves as runs end.
    """

    def run(
        self, specs: Sequence[RunSpec], on_outcome: OnOutcome, on_progress: OnProgress | None = None
    ) -> list[RunOutcome]: ...


# A worker's queue for its progress reports, set by its initializer (None: nobody listens).
_PROGRESS_QUEUE: Any = None


def _exit_with_driver(lifeline: Any) -> None:
    """Block on the driver's end of a pipe, which it never writes to; when the driver dies (even
    by SIGKILL), the pipe closes, and the worker exits rather than train on for nobody."""
    with contextlib.suppress(EOFError, OSError):
        lifeline.recv()
    os._exit(1)


def _close(*connections: Any) -> None:
    for connection in connections:
        connection.close()


def _init_worker(progress_queue: Any = None, lifeline: Any = None) -> None:
    global _PROGRESS_QUEUE
    torch.set_num_threads(1)
    # Ctrl-C reaches the whole process group. The driver stops the workers itself: a worker that
    # caught it would only abandon its run and start the next one it already holds.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _PROGRESS_QUEUE = progress_queue
    if lifeline is not None:
        threading.Thread(target=_exit_with_driver, args=(lifeline,), daemon=True).start()


def _execute_in_worker(spec: RunSpec) -> RunOutcome:
    """:func:`execute_run` in a pool worker, its steps sent to the driver's progress queue."""
    reports = _PROGRESS_QUEUE
    if reports is None:
        return execute_run(spec)
    return execute_run(spec, progress=lambda steps: reports.put((spec.run_id, steps)))


def _drain(reports: Any, on_progress: OnProgress | None) -> None:
    """Pass every progress report waiting in the queue on to ``on_progress``."""
    if reports is None or on_progress is None:
        return
    while True:
        try:
            run_id, steps = reports.get_nowait()
        except queue.Empty:
            return
        on_progress(run_id, steps)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    # ProcessPoolExecutor.terminate_workers() exists from Python 3.14 on.
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _context() -> Any:
    # Not fork: torch and a forked parent's threads do not mix. The forkserver imports torch and
    # SB3 once, so each worker starts in milliseconds rather than seconds.
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        return context
    return multiprocessing.get_context("spawn")


class LocalBackend:
    """Runs specs in a local process pool of ``jobs`` workers (``--backend local``).

    :param jobs: the number of parallel worker processes
    """

    name = "local"

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs

    @classmethod
    def from_config(cls, config: CompareConfig) -> LocalBackend:
        """:param config: the comparison; its ``jobs`` is the pool's size"""
        return cls(config.jobs)

    def run(
        self, specs: Sequence[RunSpec], on_outcome: OnOutcome, on_progress: OnProgress | None = None
    ) -> list[RunOutcome]:
        """:param specs: the runs
        :param on_outcome: called with each outcome as its run ends
        :param on_progress: called with ``(run_id, steps)`` as the workers report their steps
        :return: the outcomes, in the specs' order
        """
        if not specs:
            return []
        outcomes: dict[int, RunOutcome] = {}
        workers = max(1, min(self.jobs, len(specs)))
        context = _context()
        reports = context.Queue() if on_progress is not None else None
        # The workers hold the reading end; this process holds the only writing end, open until
        # the pool is shut down.
        lifeline, keep_alive = context.Pipe(duplex=False)
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(reports, lifeline),
        )
        try:
            futures = {pool.submit(_execute_in_worker, spec): index for index, spec in enumerate(specs)}
            pending: set[Future[RunOutcome]] = set(futures)
            while pending:
                done, pending = wait(pending, timeout=PROGRESS_POLL_SECONDS, return_when=FIRST_COMPLETED)
                _drain(reports, on_progress)
                for future in sorted(done, key=futures.__getitem__):
                    index = futures[future]
                    outcomes[index] = self._outcome(specs[index], future)
                    on_outcome(outcomes[index])
        except BaseException:
            # Ctrl-C: stop the runs under way (they never wrote a result); finished ones are stored.
            _terminate_workers(pool)
            _close(lifeline, keep_alive)
            raise
        pool.shutdown(wait=True)
        # After the workers exited by themselves: they flushed their last reports first.
        _close(lifeline, keep_alive)
        _drain(reports, on_progress)
        return [outcomes[index] for index in range(len(specs))]

    @staticmethod
    def _outcome(spec: RunSpec, future: Future[RunOutcome]) -> RunOutcome:
        try:
            return future.result()
        except Exception as error:  # the worker process itself died (BrokenProcessPool)
            return failure_outcome(spec, error)


BACKENDS: dict[str, Callable[[CompareConfig], Backend]] = {"local": LocalBackend.from_config}
"""Backend factories by ``--backend`` name; each takes the comparison's
:class:`~tabular_sb3.compare.config.CompareConfig` (``jobs``, ``address``)."""
