"""What one ``tabular-sb3 tune`` worker runs (:class:`TuneConfig`), and the search's fixed ranges."""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
from typing import Any

from tabular_sb3.algorithms import get_algorithm
from tabular_sb3.common.checks import check_int, shown
from tabular_sb3.extras import require

__all__ = ["GAMMAS", "N_TILINGS", "TABLE_ENTRIES_LIMIT", "TRACE_LAMBDAS", "TuneConfig", "optuna_module"]

DEFAULT_ALGO = "tabular_q"
DEFAULT_TIMESTEPS = 50_000
DEFAULT_EVALUATIONS = 10  # --eval-freq defaults to --timesteps / 10
DEFAULT_EVAL_EPISODES = 10
DEFAULT_STARTUP_TRIALS = 5
EVAL_SEED_OFFSET = 1_000_000
REPORT_FORMAT = "tabular_sb3.tune/1"
TABLE_ENTRIES_LIMIT = 2**22
"""The largest table a trial may build (4M entries: 32 MiB of float64 values, as much again of counts)."""
GAMMAS = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999, 1.0)
TRACE_LAMBDAS = (0.0, 0.5, 0.7, 0.8, 0.9, 0.95)
N_TILINGS = (2, 4, 8, 16)
MAX_BINS = 20
MAX_TILES = 16
LEARNING_RATES = (0.01, 1.0)  # log-uniform
FINAL_EPS_HIGH = 0.1
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "none")


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """What one ``tabular-sb3 tune`` worker runs. Build it with :meth:`create`, which checks it.

    :param env_id: the Gymnasium env id
    :param trials: trials this worker adds to the study
    :param storage: an Optuna RDB URL (``sqlite:///study.db``, ``postgresql://...``), or the path of
        a journal file
    :param study_name: the study's name in the storage
    :param out: the folder of the best-trial JSON (and of the default journal file)
    :param timesteps: training steps per trial
    :param eval_freq: evaluate every this many steps
    :param n_eval_episodes: greedy episodes per evaluation
    :param seed: seeds the sampler, and trial ``n``'s model with ``seed + n`` (None: an unseeded
        sampler, and models seeded with ``n``)
    :param sampler: ``"tpe"`` or ``"random"``
    :param pruner: ``"median"`` (Optuna's MedianPruner) or ``"none"``
    :param startup_trials: trials sampled at random, and never pruned, before TPE and the pruner
        start using the study's results
    :param algo: the registry name of the algorithm searched
        (:data:`~tabular_sb3.algorithms.TABULAR_ALGORITHMS`; default ``"tabular_q"``)
    :param n_jobs: trials run at once in this worker, in threads, as rl-zoo3's ``--n-jobs``
        (``optuna``'s ``study.optimize(n_jobs=...)``; default 1). Trials in threads share the
        interpreter: for speed, start more workers on the same ``storage`` instead
    """

    env_id: str
    trials: int
    storage: str
    study_name: str
    out: pathlib.Path
    timesteps: int
    eval_freq: int
    n_eval_episodes: int
    seed: int | None
    sampler: str
    pruner: str
    startup_trials: int
    algo: str = DEFAULT_ALGO
    n_jobs: int = 1

    @classmethod
    def create(
        cls,
        env_id: str,
        trials: int = 20,
        storage: str | None = None,
        study_name: str | None = None,
        out: str | os.PathLike[str] | None = None,
        timesteps: int = DEFAULT_TIMESTEPS,
        eval_freq: int | None = None,
        n_eval_episodes: int = DEFAULT_EVAL_EPISODES,
        seed: int | None = None,
        sampler: str = "tpe",
        pruner: str = "median",
        startup_trials: int = DEFAULT_STARTUP_TRIALS,
        algo: str = DEFAULT_ALGO,
        n_jobs: int = 1,
    ) -> TuneConfig:
        """Check the options and fill in the defaults.

        :param env_id: see the class
        :param trials: see the class
        :param storage: see the class (default: the journal file ``OUT/journal.log``)
        :param study_name: see the class (default: ``ALGO-ENV_ID``, e.g. ``tabular_q-CartPole-v1``)
        :param out: see the class (default: ``runs/tune/ENV_ID``)
        :param timesteps: see the class
        :param eval_freq: see the class (default: a tenth of ``timesteps``)
        :param n_eval_episodes: see the class
        :param seed: see the class
        :param sampler: see the class
        :param pruner: see the class
        :param startup_trials: see the class
        :param algo: see the class
        :param n_jobs: see the class
        :raises ValueError: naming the option at fault
        """
        _check_counts(trials, timesteps, n_eval_episodes, startup_trials, n_jobs)
        eval_freq = _eval_freq(eval_freq, timesteps)
        _check_choices(seed, sampler, pruner, algo)
        # A file given as --out is refused now, not when the report is written after every trial.
        folder = _check_out(pathlib.Path(out) if out is not None else pathlib.Path("runs", "tune", env_id))
        name = study_name if study_name is not None else f"{algo}-{env_id}"
        for option, text in (("--study-name", name), ("--storage", storage)):
            if text is not None and not text.strip():
                raise ValueError(f"{option} must not be empty")
        return cls(
            env_id=env_id,
            trials=trials,
            storage=storage if storage is not None else str(folder / "journal.log"),
            study_name=name,
            out=folder,
            timesteps=timesteps,
            eval_freq=eval_freq,
            n_eval_episodes=n_eval_episodes,
            seed=seed,
            sampler=sampler,
            pruner=pruner,
            startup_trials=startup_trials,
            algo=algo,
            n_jobs=int(n_jobs),
        )

    @property
    def best_path(self) -> pathlib.Path:
        """Where the best trial is written: ``OUT/STUDY_NAME.best.json``."""
        return self.out / f"{re.sub(r'[^A-Za-z0-9._-]', '_', self.study_name)}.best.json"

    def protocol(self) -> dict[str, Any]:
        """What makes trials comparable; every worker of a study must use the same."""
        return {
            "algo": self.algo,
            "env_id": self.env_id,
            "timesteps": self.timesteps,
            "eval_freq": self.eval_freq,
            "n_eval_episodes": self.n_eval_episodes,
        }


def _check_out(folder: pathlib.Path) -> pathlib.Path:
    """``--out`` as a path, refused if it, or a folder on its way, is a file."""
    for path in (folder, *folder.parents):
        if path.exists():
            if not path.is_dir():
                where = "is a file" if path == folder else f"lies below {path}, which is a file"
                raise ValueError(f"--out {str(folder)!r} {where}: give a folder")
            break
    return folder


def _check_int(name: str, value: Any, low: int) -> None:
    try:
        check_int(name, value, low)
    except TypeError as error:
        # The options are the command line's: every refusal is a usage error (exit 2, one line).
        raise ValueError(str(error)) from None


def _check_counts(
    trials: Any, timesteps: Any, n_eval_episodes: Any, startup_trials: Any, n_jobs: Any
) -> None:
    for name, value, low in (
        ("--n-jobs", n_jobs, 1),
        ("--n-trials", trials, 1),
        ("--n-timesteps", timesteps, 1),
        ("--n-eval-episodes", n_eval_episodes, 1),
        ("--n-startup-trials", startup_trials, 0),
    ):
        _check_int(name, value, low)


def _eval_freq(eval_freq: Any, timesteps: int) -> int:
    """``--eval-freq``, a tenth of the budget by default; at most the budget, so a trial is scored."""
    if eval_freq is None:
        eval_freq = max(timesteps // DEFAULT_EVALUATIONS, 1)
    _check_int("--eval-freq", eval_freq, 1)
    if eval_freq > timesteps:
        raise ValueError(
            f"--eval-freq {eval_freq} exceeds --n-timesteps {timesteps}: no trial would be scored"
        )
    return int(eval_freq)


def _check_choices(seed: Any, sampler: Any, pruner: Any, algo: Any) -> None:
    if seed is not None:
        _check_int("--seed", seed, 0)
        if seed > 2**31 - 1:
            raise ValueError(f"--seed must be at most {2**31 - 1}, got {shown(seed)}")
    if sampler not in SAMPLERS:
        raise ValueError(f"--sampler: unknown {shown(sampler)}; choose from {', '.join(SAMPLERS)}")
    if pruner not in PRUNERS:
        raise ValueError(f"--pruner: unknown {shown(pruner)}; choose from {', '.join(PRUNERS)}")
    try:
        get_algorithm(algo)
    except (TypeError, ValueError) as error:
        raise ValueError(f"--algo: {error}") from None


def optuna_module() -> Any:
    """Optuna, or :class:`~tabular_sb3.extras.MissingExtraError` naming the ``tune`` extra."""
    return require("optuna", "tune", "tabular-sb3 tune")
