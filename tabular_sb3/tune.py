"""``tabular-sb3 tune ENV_ID``: an Optuna search over TabularQ's representation and hyperparameters.

Each trial trains one TabularQ on ENV_ID and is scored by
:class:`~tabular_sb3.callbacks.PeriodicEvalCallback`: the mean greedy return of every evaluation is
reported to the trial (``trial.report``), a trial the pruner stops is ended there
(``optuna.TrialPruned``), and a finished trial's value is the mean return of its last evaluation.

The search space (:class:`SearchSpace`):

- the representation, for a ``Box`` observation: a uniform grid (``bins`` per dimension) or tile
  coding (``tiles`` per dimension, ``n_tilings``), over the bounds of the env id's preset where it
  has one (CartPole's velocities), else the box's. Dimensions the preset's grid ignores (one bin)
  stay ignored by the grid. The ranges are capped so that a table has at most
  :data:`TABLE_ENTRIES_LIMIT` entries. Other observations are tabulated as they are;
- ``learning_rate`` (a constant step size), ``gamma``, ``trace_lambda``, and the epsilon schedule:
  ``exploration_initial_eps``, ``exploration_final_eps``, ``exploration_fraction``.

The env is built as the id's ``default`` preset builds it (its time limit included, e.g.
CliffWalking's), with the trial's representation in place of the preset's.

Trials live in an Optuna storage, so several workers, on one machine or many, can run one study:
each ``tabular-sb3 tune`` process is a worker that adds ``--n-trials`` trials to the study named
``--study-name`` in ``--storage``. The default storage is a journal file, which Optuna recommends
for several processes on one machine (or on a shared NFS); any Optuna RDB URL works too (SQLite for
one machine, PostgreSQL or MySQL for many). Needs the ``tune`` extra (Optuna).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import pathlib
import re
import socket
import urllib.parse
import uuid
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.callbacks import PeriodicEvalCallback
from tabular_sb3.common.checks import check_int, shown
from tabular_sb3.extras import require
from tabular_sb3.presets import EnvSpec, get_preset
from tabular_sb3.tabular_q import TabularQ
from tabular_sb3.tabular_q.policies import check_spaces
from tabular_sb3.tile_coding import TileCoding
from tabular_sb3.wrappers import DiscretizeObservation, Discretizer

__all__ = [
    "GAMMAS",
    "N_TILINGS",
    "TABLE_ENTRIES_LIMIT",
    "TRACE_LAMBDAS",
    "Candidate",
    "SearchSpace",
    "TuneConfig",
    "TuneResult",
    "best_trial_report",
    "make_storage",
    "objective",
    "open_study",
    "redact_storage",
    "run_tune",
]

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
_WRAPPER_PATHS = {
    "grid": "tabular_sb3.wrappers.DiscretizeObservation",
    "tiles": "tabular_sb3.tile_coding.TileCoding",
}
_DIVERGED = "non-finite TD update"  # the start of TabularQ's error for a TD update that overflowed


# ------------------------------------------------------------------------------ configuration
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
    ) -> TuneConfig:
        """Check the options and fill in the defaults.

        :param env_id: see the class
        :param trials: see the class
        :param storage: see the class (default: the journal file ``OUT/journal.log``)
        :param study_name: see the class (default: ``tabular_q-ENV_ID``)
        :param out: see the class (default: ``runs/tune/ENV_ID``)
        :param timesteps: see the class
        :param eval_freq: see the class (default: a tenth of ``timesteps``)
        :param n_eval_episodes: see the class
        :param seed: see the class
        :param sampler: see the class
        :param pruner: see the class
        :param startup_trials: see the class
        :raises ValueError: naming the option at fault
        """
        for name, value, low in (
            ("--n-trials", trials, 1),
            ("--n-timesteps", timesteps, 1),
            ("--n-eval-episodes", n_eval_episodes, 1),
            ("--n-startup-trials", startup_trials, 0),
        ):
            _check_int(name, value, low)
        if eval_freq is None:
            eval_freq = max(timesteps // DEFAULT_EVALUATIONS, 1)
        _check_int("--eval-freq", eval_freq, 1)
        if eval_freq > timesteps:
            raise ValueError(
                f"--eval-freq {eval_freq} exceeds --n-timesteps {timesteps}: no trial would be scored"
            )
        if seed is not None:
            _check_int("--seed", seed, 0)
            if seed > 2**31 - 1:
                raise ValueError(f"--seed must be at most {2**31 - 1}, got {shown(seed)}")
        if sampler not in SAMPLERS:
            raise ValueError(f"--sampler: unknown {shown(sampler)}; choose from {', '.join(SAMPLERS)}")
        if pruner not in PRUNERS:
            raise ValueError(f"--pruner: unknown {shown(pruner)}; choose from {', '.join(PRUNERS)}")
        folder = pathlib.Path(out) if out is not None else pathlib.Path("runs", "tune", env_id)
        name = study_name if study_name is not None else f"tabular_q-{env_id}"
        if not name.strip():
            raise ValueError("--study-name must not be empty")
        if storage is not None and not storage.strip():
            raise ValueError("--storage must not be empty")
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
        )

    @property
    def best_path(self) -> pathlib.Path:
        """Where the best trial is written: ``OUT/STUDY_NAME.best.json``."""
        return self.out / f"{re.sub(r'[^A-Za-z0-9._-]', '_', self.study_name)}.best.json"

    def protocol(self) -> dict[str, Any]:
        """What makes trials comparable; every worker of a study must use the same."""
        return {
            "env_id": self.env_id,
            "timesteps": self.timesteps,
            "eval_freq": self.eval_freq,
            "n_eval_episodes": self.n_eval_episodes,
        }


def _check_int(name: str, value: Any, low: int) -> None:
    try:
        check_int(name, value, low)
    except TypeError as error:
        # The options are the command line's: every refusal is a usage error (exit 2, one line).
        raise ValueError(str(error)) from None


# ------------------------------------------------------------------------------- search space
@dataclasses.dataclass(frozen=True)
class Candidate:
    """One point of the search space: a representation and TabularQ's hyperparameters.

    :param representation: ``"table"`` (the observations as they are), ``"grid"`` or ``"tiles"``
    :param wrapper: the keyword arguments of ``DiscretizeObservation`` (grid) or ``TileCoding``
        (tiles); None for a table
    :param hyperparameters: TabularQ's keyword arguments
    """

    representation: str
    wrapper: dict[str, Any] | None
    hyperparameters: dict[str, Any]

    def make_env(self, base: EnvSpec) -> gym.Env:
        """The env of a trial: ``base`` (the preset's env, without its representation), then this one."""
        env = base.make_env()
        if self.representation == "grid":
            return DiscretizeObservation(env, **(self.wrapper or {}))
        if self.representation == "tiles":
            return TileCoding(env, **(self.wrapper or {}))
        return env

    def zoo_entry(self, base: EnvSpec, timesteps: int) -> dict[str, Any]:
        """This candidate as an entry of ``tabular_q.yml``, for ``python -m tabular_sb3.zoo train``."""
        wrappers: list[dict[str, Any]] = []
        if base.early_termination_penalty is not None:
            wrappers.append(
                {"tabular_sb3.wrappers.EarlyTerminationPenalty": {"penalty": base.early_termination_penalty}}
            )
        if self.representation in _WRAPPER_PATHS:
            wrappers.append({_WRAPPER_PATHS[self.representation]: dict(self.wrapper or {})})
        entry: dict[str, Any] = {"policy": "TabularPolicy", "n_timesteps": timesteps}
        if wrappers:
            entry["env_wrapper"] = wrappers
        if base.max_episode_steps is not None:
            entry["env_kwargs"] = {"max_episode_steps": base.max_episode_steps}
        entry.update(self.hyperparameters)
        return entry


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """The search space of an env id (see the module docstring). Build it with :meth:`for_env`.

    :param env_id: the env id
    :param base: how the env is built before the representation: the default preset's time limit
        and reward shaping, or plain ``gym.make``
    :param representations: ``("grid", "tiles")`` for a ``Box`` observation, ``("table",)`` otherwise
    :param bounds: the ``low``/``high`` given to the representation (the preset's), or empty to use
        the box's own
    :param ignored: per dimension, whether the preset's grid gives it a single bin
    :param max_bins: the largest ``bins`` searched
    :param max_tiles: the largest ``tiles`` searched
    """

    env_id: str
    base: EnvSpec
    representations: tuple[str, ...]
    bounds: dict[str, list[float]]
    ignored: tuple[bool, ...]
    max_bins: int
    max_tiles: int

    @classmethod
    def for_env(cls, env_id: str) -> SearchSpace:
        """The search space of ``env_id``.

        :param env_id: a registered Gymnasium id
        :raises ValueError: if TabularQ cannot learn the env, or a ``Box`` observation has infinite
            bounds that no preset replaces
        """
        preset = get_preset(env_id)
        base = EnvSpec(env_id=env_id)
        if preset is not None:
            base = dataclasses.replace(preset.env_spec(), discretizer=None, tile_coding=None)
        probe = base.make_env()
        try:
            observation_space, action_space = probe.observation_space, probe.action_space
        finally:
            probe.close()
        if not isinstance(observation_space, spaces.Box):
            try:
                check_spaces(observation_space, action_space)
            except TypeError as error:
                raise ValueError(f"{env_id}: {error}") from None
            return cls(env_id, base, ("table",), {}, (), 0, 0)
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"{env_id}: TabularQ needs Discrete actions, got {action_space}")
        given = dict((preset.discretize or preset.tile_code or {}) if preset is not None else {})
        bounds = {key: list(given[key]) for key in ("low", "high") if given.get(key) is not None}
        try:
            grid = Discretizer.from_box(observation_space, 1, **bounds)
        except ValueError as error:
            raise ValueError(f"{env_id} has no preset giving finite bounds to search over: {error}") from None
        n_dims, n_actions = grid.n_dims, int(action_space.n)
        preset_bins = given.get("bins")
        ignored = (
            tuple(int(b) == 1 for b in preset_bins)
            if isinstance(preset_bins, (list, tuple)) and len(preset_bins) == n_dims
            else (False,) * n_dims
        )
        max_bins = _largest(MAX_BINS, lambda b: b ** (n_dims - sum(ignored)) * n_actions)
        max_tiles = _largest(MAX_TILES, lambda t: (t + 1) ** n_dims * max(N_TILINGS) * n_actions)
        representations = tuple(
            name for name, largest in (("grid", max_bins), ("tiles", max_tiles)) if largest >= 2
        )
        if not representations:
            raise ValueError(
                f"{env_id}: even 2 bins per dimension exceed the table limit of {TABLE_ENTRIES_LIMIT} entries"
            )
        return cls(env_id, base, representations, bounds, ignored, max_bins, max_tiles)

    def sample(self, trial: Any) -> Candidate:
        """Draw a candidate from an Optuna trial (``optuna.trial.FixedTrial`` replays one).

        :param trial: the trial
        :return: the candidate
        """
        representation = (
            trial.suggest_categorical("representation", list(self.representations))
            if len(self.representations) > 1
            else self.representations[0]
        )
        wrapper: dict[str, Any] | None = None
        if representation == "grid":
            bins = trial.suggest_int("bins", 2, self.max_bins)
            wrapper = {"bins": [1 if ignored else bins for ignored in self.ignored], **self.bounds}
        elif representation == "tiles":
            tiles = trial.suggest_int("tiles", 2, self.max_tiles)
            n_tilings = trial.suggest_categorical("n_tilings", list(N_TILINGS))
            wrapper = {"tiles": tiles, "n_tilings": n_tilings, **self.bounds}
        low, high = LEARNING_RATES
        hyperparameters = {
            "learning_rate": trial.suggest_float("learning_rate", low, high, log=True),
            "gamma": trial.suggest_categorical("gamma", list(GAMMAS)),
            "trace_lambda": trial.suggest_categorical("trace_lambda", list(TRACE_LAMBDAS)),
            "exploration_initial_eps": trial.suggest_float("exploration_initial_eps", 0.0, 1.0),
            "exploration_final_eps": trial.suggest_float("exploration_final_eps", 0.0, FINAL_EPS_HIGH),
            "exploration_fraction": trial.suggest_float("exploration_fraction", 0.0, 1.0),
        }
        return Candidate(representation, wrapper, hyperparameters)


def _largest(cap: int, entries: Callable[[int], int]) -> int:
    """The largest size up to ``cap`` whose table fits :data:`TABLE_ENTRIES_LIMIT` (0 if even 2 does not)."""
    size = cap
    while size >= 2 and entries(size) > TABLE_ENTRIES_LIMIT:
        size -= 1
    return size if size >= 2 else 0


# ------------------------------------------------------------------------------------ trials
class _ReportToTrial(BaseCallback):
    """Run by :class:`PeriodicEvalCallback` after each evaluation: report it, stop if pruned."""

    def __init__(self, trial: Any) -> None:
        super().__init__()
        self.trial = trial
        self.pruned_at: int | None = None

    def _on_step(self) -> bool:
        evaluation = self.parent
        if not isinstance(evaluation, PeriodicEvalCallback):
            raise TypeError("_ReportToTrial must be a PeriodicEvalCallback's callback_after_eval")
        self.trial.report(float(evaluation.last_mean_reward), step=int(self.num_timesteps))
        if self.trial.should_prune():
            self.pruned_at = int(self.num_timesteps)
            return False  # stops learn(); the objective then raises TrialPruned
        return True


def objective(trial: Any, config: TuneConfig, space: SearchSpace) -> float:
    """Train and score one trial.

    :param trial: the Optuna trial
    :param config: the worker's configuration
    :param space: the env's search space
    :return: the mean greedy return of the last evaluation
    :raises optuna.TrialPruned: when the pruner stops the trial, or its TD updates overflow
    """
    optuna = _optuna()
    # Which worker ran the trial, for studies shared by several processes or machines.
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
    candidate = space.sample(trial)
    seed = (config.seed or 0) + trial.number
    model = TabularQ(candidate.make_env(space.base), seed=seed, verbose=0, **candidate.hyperparameters)
    reporter = _ReportToTrial(trial)
    evaluation = PeriodicEvalCallback(
        candidate.make_env(space.base),
        callback_after_eval=reporter,
        eval_freq=config.eval_freq,
        n_eval_episodes=config.n_eval_episodes,
        verbose=0,
    )
    # Every trial is evaluated from the same start states.
    evaluation.eval_env.seed(EVAL_SEED_OFFSET + (config.seed or 0))
    try:
        model.learn(config.timesteps, callback=evaluation)
    except ValueError as error:
        if not str(error).startswith(_DIVERGED):
            raise
        trial.set_user_attr("diverged", str(error))
        raise optuna.TrialPruned(f"diverged: {error}") from None
    finally:
        trial.set_user_attr("timesteps", int(model.num_timesteps))
        evaluation.eval_env.close()
        if model.env is not None:
            model.env.close()
    if reporter.pruned_at is not None:
        raise optuna.TrialPruned(f"pruned at step {reporter.pruned_at}")
    return float(evaluation.history[-1]["mean_reward"])


# ------------------------------------------------------------------------------------ studies
def _optuna() -> Any:
    return require("optuna", "tune", "tabular-sb3 tune")


def make_storage(storage: str) -> Any:
    """The Optuna storage of ``--storage``: an RDB URL as it is, else a journal file at that path.

    :param storage: ``sqlite:///...``, ``postgresql://...`` (anything with ``://``), or a file path
    :return: what ``optuna.create_study(storage=...)`` takes
    """
    if "://" in storage:
        return storage
    optuna = _optuna()
    path = pathlib.Path(storage)
    path.parent.mkdir(parents=True, exist_ok=True)
    return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))


def _sampler(config: TuneConfig) -> Any:
    optuna = _optuna()
    if config.sampler == "random":
        return optuna.samplers.RandomSampler(seed=config.seed)
    return optuna.samplers.TPESampler(n_startup_trials=config.startup_trials, seed=config.seed)


def _pruner(config: TuneConfig) -> Any:
    optuna = _optuna()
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
    optuna = _optuna()
    study = optuna.create_study(
        study_name=config.study_name,
        storage=make_storage(config.storage),
        sampler=sampler if sampler is not None else _sampler(config),
        pruner=pruner if pruner is not None else _pruner(config),
        direction="maximize",
        load_if_exists=True,
    )
    protocol = config.protocol()
    stored = study.user_attrs.get("protocol")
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
    :raises ValueError: for an env the search space cannot cover, or a study run with other settings
    """
    _optuna()
    space = SearchSpace.for_env(config.env_id)
    study = open_study(config, sampler=sampler, pruner=pruner)
    try:
        study.optimize(
            lambda trial: objective(trial, config, space), n_trials=config.trials, gc_after_trial=True
        )
    finally:
        # Also when interrupted: the finished trials are in the storage, and the best so far is written.
        report = best_trial_report(study, config, space)
        path = _write_json(config.best_path, report) if report is not None else None
    return TuneResult(study, report, path)


def best_trial_report(study: Any, config: TuneConfig, space: SearchSpace) -> dict[str, Any] | None:
    """The study's best trial, with the TabularQ arguments and the rl-zoo3 yml entry it stands for.

    :param study: the study
    :param config: the worker's configuration
    :param space: the env's search space
    :return: a JSON-ready dict, or None when no trial has finished
    """
    optuna = _optuna()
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
            "tabular_q": candidate.hyperparameters,
        },
        # JSON is YAML: this pastes into a tabular_q.yml for python -m tabular_sb3.zoo train.
        "zoo": {config.env_id: candidate.zoo_entry(space.base, config.timesteps)},
    }


def redact_storage(storage: str) -> str:
    """The storage with any password in its URL replaced by ``***``, for logs and reports.

    >>> redact_storage("postgresql://optuna:secret@db.example/optuna")
    'postgresql://optuna:***@db.example/optuna'
    """
    parts = urllib.parse.urlsplit(storage)
    if "://" not in storage or parts.password is None:
        return storage
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@", 1)
    return urllib.parse.urlunsplit(parts._replace(netloc=netloc))


def _write_json(path: pathlib.Path, data: dict[str, Any]) -> pathlib.Path:
    """Write atomically: several workers may finish at once, and a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_plain(data), indent=2, allow_nan=False) + "\n"
    # Unique per writer, also across machines sharing the folder; opened normally, so the umask applies.
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        temporary.write_text(text, encoding="utf-8")
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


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
