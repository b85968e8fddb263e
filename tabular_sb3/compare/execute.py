"""One run, self-contained: a :class:`~tabular_sb3.compare.config.RunSpec` in, a
:class:`~tabular_sb3.compare.results.RunOutcome` out (:func:`execute_run`), the result stored in
the run's folder. Every backend executes this.
"""

from __future__ import annotations

import contextlib
import datetime
import enum
import io
import os
import pathlib
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.algorithms import get_algorithm
from tabular_sb3.common.eval_callback import RECORD_SCALARS, PeriodicEvalCallback
from tabular_sb3.common.files import open_for_writing, real_folder, write_atomically
from tabular_sb3.common.schedules import schedule_from_json, schedule_to_json
from tabular_sb3.compare.config import EVAL_SEED_OFFSET, FINAL_EVAL_SEED_OFFSET, RunSpec
from tabular_sb3.compare.optimality import final_figures
from tabular_sb3.compare.results import (
    LOG_FILE,
    RESULT_FILE,
    RESULT_FORMAT,
    TRACEBACK_FILE,
    RunOutcome,
    write_result,
)
from tabular_sb3.compare.settings import is_tabular
from tabular_sb3.compare.tb_logging import EvalFigures, log_final_evaluation, remove_earlier_attempts

__all__ = [
    "PROGRESS_REPORTS",
    "OnSteps",
    "build_model",
    "check_builds",
    "execute_run",
    "failure_outcome",
    "run_folders",
    "write_failure",
]

# What the result records of each model, after construction: the values it really trained with.
_TABULAR = "tabular"  # every registry algorithm records TabularQ's hyperparameters
_EFFECTIVE = {
    _TABULAR: (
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
_FINAL_FIELDS = (
    "mean_reward",
    "std_reward",
    "mean_ep_length",
    "min_ep_length",
    "max_ep_length",
    "success_rate",
    "episode_rewards",
    "episode_lengths",
)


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


def build_model(spec: RunSpec, seeded: bool = True) -> BaseAlgorithm:
    """The model of a run, from its spec's hyperparameters only (the spec is the whole truth).

    A registry algorithm (TabularQ, ...): ``Class(env_id, preset=..., **preset hyperparameters)``,
    which equals ``Class(env_id)``; DQN: ``DQN(policy, env_id, **rl-zoo hyperparameters)``.

    :param spec: the run
    :param seeded: seed the model with the run's seed (False: no seed, for a model that is only
        built to see that it can be; SB3 seeds the global generators with a model's seed)
    :return: the model, logging under ``spec.tensorboard_root`` (``learn`` names its folder)
    """
    common: dict[str, Any] = {
        "seed": spec.seed if seeded else None,
        "verbose": 0,
        "tensorboard_log": str(spec.tensorboard_root),
    }
    hyperparameters = dict(spec.settings["hyperparameters"])
    if is_tabular(spec.algo):
        # Schedules travel in the spec as the model file describes them; rebuild the objects.
        hyperparameters = {
            name: schedule_from_json(value, name) if isinstance(value, dict) else value
            for name, value in hyperparameters.items()
        }
        if spec.settings.get("preset") is not None:
            common["preset"] = spec.settings["preset"]
        return get_algorithm(spec.algo)(spec.env_id, **hyperparameters, **common)
    if spec.algo == "dqn":
        return DQN(spec.settings["policy"], spec.env_id, **hyperparameters, **common)
    raise ValueError(f"unknown algorithm {spec.algo!r}")


def check_builds(specs: Sequence[RunSpec]) -> None:
    """Refuse, before any run starts, a registry algorithm that refuses its env with these
    settings (Dyna-Q and a tile-coded preset, say): every one of its runs would fail alike. Each
    one's model is built once, without a seed, and its env closed; nothing is written.

    :param specs: the comparison's runs
    :raises ValueError: naming ``--algos``, the algorithm and its own reason
    """
    checked: set[str] = set()
    for spec in specs:
        if spec.algo in checked or not is_tabular(spec.algo):
            continue
        checked.add(spec.algo)
        try:
            model = build_model(spec, seeded=False)
        except (ValueError, TypeError) as error:
            raise ValueError(f"--algos {spec.algo}: it cannot learn {spec.env_id} here: {error}") from None
        env = model.get_env()
        if env is not None:
            env.close()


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
    values = {
        name: _jsonable(getattr(model, name, None))
        for name in _EFFECTIVE[_TABULAR if is_tabular(spec.algo) else spec.algo]
    }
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
    # A tabular model's table as pictures at each evaluation (DQN has no table to draw).
    figures = EvalFigures() if is_tabular(spec.algo) else None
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
    return _result(spec, model, evaluation, clock.seconds, drawn, started_at)


def _result(
    spec: RunSpec,
    model: BaseAlgorithm,
    evaluation: PeriodicEvalCallback,
    seconds: float,
    drawn: Sequence[float],
    started_at: str,
) -> dict[str, Any]:
    """The run's ``result.json``, after its final evaluation (done here, after training's clock stopped)."""
    history = [
        _without_drawing(_record(record), drawn, index) for index, record in enumerate(evaluation.history)
    ]
    figure_seconds = drawn[-1] if drawn else 0.0
    wall_seconds = seconds - figure_seconds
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
        "final": {name: _jsonable(final[name]) for name in _FINAL_FIELDS},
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

    :param spec: the run
    :param text: the traceback
    :return: the file's path
    """
    path = run_folders(spec) / TRACEBACK_FILE
    write_atomically(path, lambda file: file.write(text.encode("utf-8")))
    return str(path)


def failure_outcome(spec: RunSpec, error: BaseException, text: str | None = None) -> RunOutcome:
    """A failed run's outcome, with its traceback written into the run's folder.

    :param spec: the run
    :param error: what it raised, or what its backend raised for it (a worker that died)
    :param text: the traceback to write (default: ``error``'s)
    :return: the outcome, ``"failed"`` (with no traceback path where the folder cannot take it: a
        link planted in its place, a full disk)
    """
    try:
        path: str | None = write_failure(
            spec, "".join(traceback.format_exception(error)) if text is None else text
        )
    except (OSError, ValueError):
        path = None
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
    try:
        run_dir = run_folders(spec)
    except (OSError, ValueError) as error:  # a planted link: nothing is written there, nor a traceback
        return RunOutcome(spec, "failed", error=f"{type(error).__name__}: {error}")
    (run_dir / TRACEBACK_FILE).unlink(missing_ok=True)
    try:
        if (run_dir / RESULT_FILE).is_dir() and not (run_dir / RESULT_FILE).is_symlink():
            # Found before training, rather than when the result cannot be stored after it.
            raise IsADirectoryError(f"{run_dir / RESULT_FILE} is a folder: remove it to store the result")
        with (
            io.TextIOWrapper(open_for_writing(run_dir / LOG_FILE), encoding="utf-8") as log,
            contextlib.redirect_stdout(log),
            contextlib.redirect_stderr(log),
        ):
            result = _train_and_evaluate(spec, progress)
        write_result(run_dir, result)
    except Exception as error:
        return failure_outcome(spec, error)
    return RunOutcome(spec, "finished", result=result)


def run_folders(spec: RunSpec) -> pathlib.Path:
    """Make the run's folder and the TensorBoard folder, refusing any on their way that is a link.

    :param spec: the run
    :return: its folder
    :raises ValueError: naming a folder that is a symbolic link (planted in a cloned repository, say)
    """
    root = pathlib.Path(spec.out)
    real_folder(spec.tensorboard_root, root)
    return real_folder(spec.run_dir, root)
