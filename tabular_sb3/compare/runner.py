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
import shutil
import signal
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Protocol

import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.callbacks import RECORD_SCALARS, PeriodicEvalCallback
from tabular_sb3.compare.config import EVAL_SEED_OFFSET, FINAL_EVAL_SEED_OFFSET, CompareConfig, RunSpec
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
class _Clock(BaseCallback):
    """Seeds the eval env once the evaluation callback has built it, and times training.

    Listed after the :class:`PeriodicEvalCallback`, so its start is the evaluation's start too.
    """

    def __init__(self, evaluation: PeriodicEvalCallback, eval_seed: int) -> None:
        super().__init__()
        self.evaluation = evaluation
        self.eval_seed = eval_seed
        self.started = 0.0
        self.seconds = 0.0

    def _on_training_start(self) -> None:
        self.evaluation.eval_env.seed(self.eval_seed)
        self.started = time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.seconds = time.perf_counter() - self.started


def build_model(spec: RunSpec) -> BaseAlgorithm:
    """The model of a run, from its spec's hyperparameters only (the spec is the whole truth).

    TabularQ: ``TabularQ(env_id, preset=..., **preset hyperparameters)``, which equals
    ``TabularQ(env_id)``; DQN: ``DQN(policy, env_id, **rl-zoo hyperparameters)``.

    :param spec: the run
    :return: the model, logging to ``spec.tensorboard_dir``
    """
    common: dict[str, Any] = {
        "seed": spec.seed,
        "verbose": 0,
        "tensorboard_log": str(spec.tensorboard_dir),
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


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _train_and_evaluate(spec: RunSpec) -> dict[str, Any]:
    # One thread per worker: runs are parallel over processes, and torch's own threads would fight
    # over the same cores (and distort every steps/s figure). Set before the model is built.
    torch.set_num_threads(1)
    started_at = _now()
    # A run that is executed replaces the logs of any earlier attempt of its (algo, seed).
    shutil.rmtree(spec.tensorboard_dir, ignore_errors=True)
    model = build_model(spec)
    evaluation = PeriodicEvalCallback(
        spec.env_id,
        eval_freq=spec.eval_freq,
        n_eval_episodes=spec.n_eval_episodes,
        deterministic=True,
        log_path=str(spec.run_dir),
        verbose=0,
    )
    clock = _Clock(evaluation, spec.seed + EVAL_SEED_OFFSET)
    model.learn(spec.timesteps, callback=[evaluation, clock], tb_log_name=spec.algo)
    history = [_record(record) for record in evaluation.history]
    eval_seconds = history[-1]["wall_time"] - history[-1]["train_time"] if history else 0.0
    train_seconds = clock.seconds - eval_seconds
    # The final evaluation: same callback, same rule, from the same start states for every algorithm.
    evaluation.eval_env.seed(spec.seed + FINAL_EVAL_SEED_OFFSET)
    final = evaluation.evaluate_once(spec.final_eval_episodes)
    tensorboard_runs = sorted(path.name for path in spec.tensorboard_dir.iterdir() if path.is_dir())
    return {
        "format": RESULT_FORMAT,
        "key": spec.key,
        "run_id": spec.run_id,
        "spec": spec.to_json(),
        "started": started_at,
        "finished": _now(),
        "timesteps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "wall_seconds": clock.seconds,
        "eval_seconds": eval_seconds,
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
        "tensorboard": [str(spec.tensorboard_dir / name) for name in tensorboard_runs],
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


def execute_run(spec: RunSpec) -> RunOutcome:
    """Train and evaluate one run, and store its result; a failure is returned, not raised.

    The run's prints and warnings go to ``run.log`` in its folder, a failure's traceback to
    ``traceback.txt``. This is the function every backend executes.

    :param spec: the run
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
            result = _train_and_evaluate(spec)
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
        "tensorboard": [str(spec.tensorboard_dir / run) for run in runs],
    }


def load_result(spec: RunSpec) -> dict[str, Any] | None:
    """The stored result of a run with exactly this configuration, or None.

    :param spec: the run
    """
    path = spec.run_dir / RESULT_FILE
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(result, dict) or result.get("key") != spec.key or result.get("format") != RESULT_FORMAT:
        return None
    return result


# ------------------------------------------------------------------------------------ backends
OnOutcome = Callable[[RunOutcome], None]


class Backend(Protocol):
    """Executes run specs: each with :func:`execute_run`, wherever the backend runs it.

    ``run`` returns one outcome per spec, in the specs' order, and calls ``on_outcome`` as each
    run ends (for the progress display). A failed run is an outcome, never an exception. A backend
    whose workers cannot write to ``spec.out`` brings their files back and stores them
    (:mod:`tabular_sb3.compare.gather`), or returns the results and the caller stores them.
    """

    def run(self, specs: Sequence[RunSpec], on_outcome: OnOutcome) -> list[RunOutcome]: ...


def _init_worker() -> None:
    torch.set_num_threads(1)
    # Ctrl-C reaches the whole process group. The driver stops the workers itself: a worker that
    # caught it would only abandon its run and start the next one it already holds.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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

    def run(self, specs: Sequence[RunSpec], on_outcome: OnOutcome) -> list[RunOutcome]:
        """:param specs: the runs
        :param on_outcome: called with each outcome as its run ends
        :return: the outcomes, in the specs' order
        """
        if not specs:
            return []
        outcomes: dict[int, RunOutcome] = {}
        workers = max(1, min(self.jobs, len(specs)))
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=_context(), initializer=_init_worker)
        try:
            futures = {pool.submit(execute_run, spec): index for index, spec in enumerate(specs)}
            for future in as_completed(futures):
                index = futures[future]
                try:
                    outcome = future.result()
                except Exception as error:  # the worker process itself died (BrokenProcessPool)
                    outcome = failure_outcome(specs[index], error)
                outcomes[index] = outcome
                on_outcome(outcome)
        except BaseException:
            # Ctrl-C: stop the runs under way (they never wrote a result); finished ones are stored.
            _terminate_workers(pool)
            raise
        pool.shutdown(wait=True)
        return [outcomes[index] for index in range(len(specs))]


BACKENDS: dict[str, Callable[[CompareConfig], Backend]] = {"local": LocalBackend.from_config}
"""Backend factories by ``--backend`` name; each takes the comparison's
:class:`~tabular_sb3.compare.config.CompareConfig` (``jobs``, ``address``)."""
