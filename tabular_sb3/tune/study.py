"""The study: its storage, sampler and pruner, the workers' loop, and the best trial's report."""

from __future__ import annotations

import dataclasses
import datetime
import functools
import json
import math
import os
import pathlib
import stat
import urllib.parse
from typing import Any, BinaryIO

import numpy as np

from tabular_sb3.algorithms import get_algorithm
from tabular_sb3.common.files import real_folder, write_atomically
from tabular_sb3.tune.config import DEFAULT_ALGO, REPORT_FORMAT, TuneConfig, optuna_module
from tabular_sb3.tune.objective import objective
from tabular_sb3.tune.space import SearchSpace

__all__ = [
    "TuneResult",
    "best_trial_report",
    "check_journal",
    "make_storage",
    "open_study",
    "redact_storage",
    "run_tune",
]


def make_storage(storage: str, out: pathlib.Path | None = None) -> Any:
    """The Optuna storage of ``--storage``: an RDB database at a URL, else a journal file at that path.

    :param storage: ``sqlite:///...``, ``postgresql://...`` (anything with ``://``), or a file path
    :param out: the output folder; a journal inside it has no linked folder on its way
        (:func:`~tabular_sb3.common.files.real_folder`)
    :return: what ``optuna.create_study(storage=...)`` takes
    :raises ValueError: naming ``--storage``, for a URL whose database cannot be opened, or a
        journal path that is a link, a FIFO, a device or a folder
    """
    optuna = optuna_module()
    if "://" in storage:
        try:
            return optuna.storages.RDBStorage(storage)
        except Exception as error:
            raise ValueError(
                f"--storage {redact_storage(storage)!r} cannot be opened: {type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else ''}"
            ) from None
    path = pathlib.Path(storage)
    if out is not None and path.parent.is_relative_to(out):
        real_folder(path.parent, out)
    else:  # a folder the user named: theirs to link
        path.parent.mkdir(parents=True, exist_ok=True)
    check_journal(path)
    return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))


def check_journal(path: pathlib.Path) -> None:
    """Refuse a journal path that is no regular file: Optuna appends to it, so it would write
    through a link (planted in a cloned repository, say), and block on a FIFO forever.

    :param path: the journal file, which may not exist yet
    :raises ValueError: naming ``--storage`` and what is at the path
    """
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISREG(mode):
        return
    if stat.S_ISLNK(mode):
        kind = f"a symbolic link (to {os.readlink(path)}): give the file it points to"
    else:
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO, a device or a socket"
    raise ValueError(f"--storage journal {str(path)!r} is {kind}, not a regular file: refused")


def _sampler(config: TuneConfig) -> Any:
    optuna = optuna_module()
    if config.sampler == "random":
        return optuna.samplers.RandomSampler(seed=config.seed)
    return optuna.samplers.TPESampler(n_startup_trials=config.startup_trials, seed=config.seed)


def _pruner(config: TuneConfig) -> Any:
    optuna = optuna_module()
    if config.pruner == "none":
        return optuna.pruners.NopPruner()
    # Steps are timesteps: nothing is pruned in the first third of training, as in rl-zoo3.
    return optuna.pruners.MedianPruner(
        n_startup_trials=config.startup_trials, n_warmup_steps=config.timesteps // 3
    )


def open_study(config: TuneConfig, sampler: Any = None, pruner: Any = None) -> Any:
    """Create the study, or join it if another worker already did (``load_if_exists=True``).

    :param config: the worker's configuration
    :param sampler: an Optuna sampler instead of ``config.sampler``'s
    :param pruner: an Optuna pruner instead of ``config.pruner``'s
    :return: the ``optuna.Study``
    :raises ValueError: if the study's trials were run with another protocol (env, budget, evaluation)
    """
    optuna = optuna_module()
    study = optuna.create_study(
        study_name=config.study_name,
        storage=make_storage(config.storage, config.out),
        sampler=sampler if sampler is not None else _sampler(config),
        pruner=pruner if pruner is not None else _pruner(config),
        direction="maximize",
        load_if_exists=True,
    )
    protocol = config.protocol()
    stored = study.user_attrs.get("protocol")
    if stored is not None and "algo" not in stored:
        # Studies from before the registry searched TabularQ only.
        stored = {"algo": DEFAULT_ALGO, **stored}
    if stored is None:
        study.set_user_attr("protocol", protocol)
    elif stored != protocol:
        different = ", ".join(
            f"{key} {stored.get(key)!r} (this worker: {value!r})"
            for key, value in protocol.items()
            if stored.get(key) != value
        )
        raise ValueError(
            f"study {config.study_name!r} was run with other settings, so its trials cannot be compared "
            f"with this worker's: {different}; use the same options or another --study-name"
        )
    return study


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """What a worker leaves: the study, and its best trial as written to ``path``.

    :param study: the ``optuna.Study``
    :param report: :func:`best_trial_report`'s dict, None when no trial has finished
    :param path: where the report was written, None when it was not
    """

    study: Any
    report: dict[str, Any] | None
    path: pathlib.Path | None


def run_tune(config: TuneConfig, sampler: Any = None, pruner: Any = None) -> TuneResult:
    """Add ``config.trials`` trials to the study, then write its best trial as JSON.

    :param config: the worker's configuration
    :param sampler: an Optuna sampler instead of ``config.sampler``'s
    :param pruner: an Optuna pruner instead of ``config.pruner``'s
    :return: the study and its best trial
    :raises MissingExtraError: without Optuna (the ``tune`` extra)
    :raises ValueError: for an env the search space cannot cover, a study run with other settings,
        a bad ``--storage``, or a link in the output folder
    """
    optuna_module()
    space = SearchSpace.for_env(config.env_id, config.algo)
    real_folder(config.out)  # no link on the way to the report (and the default journal)
    study = open_study(config, sampler=sampler, pruner=pruner)
    try:
        study.optimize(
            lambda trial: objective(trial, config, space),
            n_trials=config.trials,
            n_jobs=config.n_jobs,
            gc_after_trial=True,
        )
    finally:
        # Also when interrupted: the finished trials are in the storage, and the best so far is written.
        report = best_trial_report(study, config, space)
        path = _write_json(config.best_path, report) if report is not None else None
    return TuneResult(study, report, path)


def best_trial_report(study: Any, config: TuneConfig, space: SearchSpace) -> dict[str, Any] | None:
    """The study's best trial, with the algorithm's arguments and the rl-zoo3 yml entry it stands for.

    ``best["hyperparameters"]`` holds the algorithm's keyword arguments; a TabularQ study also has
    them under ``best["tabular_q"]``, the name reports had before the other algorithms.

    :param study: the study
    :param config: the worker's configuration
    :param space: the env's search space
    :return: a JSON-ready dict, or None when no trial has finished
    """
    optuna = optuna_module()
    states = optuna.trial.TrialState
    finished = study.get_trials(deepcopy=False, states=(states.COMPLETE,))
    if not finished:
        return None
    best = study.best_trial
    candidate = space.sample(optuna.trial.FixedTrial(best.params))
    counts = {
        state.name.lower(): len(study.get_trials(deepcopy=False, states=(state,)))
        for state in (states.COMPLETE, states.PRUNED, states.FAIL, states.RUNNING)
    }
    return {
        "format": REPORT_FORMAT,
        "written": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "study_name": config.study_name,
        "algo": config.algo,
        "algorithm": get_algorithm(config.algo).__name__,
        "storage": redact_storage(config.storage),
        "protocol": {**config.protocol(), "objective": "mean greedy return of the last evaluation"},
        "trials": {"total": len(study.get_trials(deepcopy=False)), **counts},
        "best": {
            "number": best.number,
            "value": best.value,
            "params": best.params,
            "intermediate_values": {
                str(step): value for step, value in sorted(best.intermediate_values.items())
            },
            "representation": candidate.representation,
            "wrapper": candidate.wrapper,
            "algo": config.algo,
            "hyperparameters": candidate.hyperparameters,
            **({DEFAULT_ALGO: candidate.hyperparameters} if config.algo == DEFAULT_ALGO else {}),
        },
        # JSON is YAML: this pastes into ALGO.yml for python -m tabular_sb3.zoo train --algo ALGO.
        "zoo": {config.env_id: candidate.zoo_entry(space.base, config.timesteps)},
    }


def redact_storage(storage: str) -> str:
    """The storage with any password in its URL replaced by ``***``, for logs and reports.

    :param storage: an Optuna RDB URL or a journal file path

    >>> redact_storage("postgresql://optuna:secret@db.example/optuna")
    'postgresql://optuna:***@db.example/optuna'
    """
    parts = urllib.parse.urlsplit(storage)
    if "://" not in storage or parts.password is None:
        return storage
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@", 1)
    return urllib.parse.urlunsplit(parts._replace(netloc=netloc))


def _write_json(path: pathlib.Path, data: dict[str, Any]) -> pathlib.Path:
    """Write atomically: several workers may finish at once, a reader never sees half a file, and a
    link planted at the path is replaced rather than written through."""
    text = (json.dumps(_plain(data), indent=2, allow_nan=False) + "\n").encode("utf-8")
    write_atomically(path, functools.partial(_write_bytes, content=text))
    return path


def _write_bytes(file: BinaryIO, content: bytes) -> None:
    file.write(content)


def _plain(value: Any) -> Any:
    """JSON-ready values: numpy scalars to Python ones, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
