"""What a comparison runs: the algorithms, their budgets and hyperparameters, and the run specs.

A :class:`RunSpec` is one (algorithm, seed) training run, complete and JSON-serializable, so any
backend can execute it. Its :attr:`RunSpec.key` hashes everything that can change its result, so a
finished run is reused exactly when its configuration is unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math
import os
import pathlib
import re
import tempfile
from collections.abc import Mapping
from functools import cache
from importlib import resources
from typing import Any

import gymnasium as gym
import stable_baselines3
import torch

from tabular_sb3.presets import get_preset
from tabular_sb3.schedules import SerializableSchedule, schedule_to_json
from tabular_sb3.version import __version__

__all__ = [
    "ALGORITHMS",
    "DEFAULT_TIMESTEPS",
    "FINAL_EVAL_EPISODES",
    "QUICK",
    "SOLVED_THRESHOLDS",
    "CompareConfig",
    "RunSpec",
    "check_env_id",
    "check_out",
    "default_timesteps",
    "dqn_settings",
    "package_versions",
    "parse_algos",
    "parse_timesteps",
    "tabular_q_settings",
    "zoo_entry",
    "zoo_source",
]

ALGORITHMS = ("tabular_q", "dqn")
LABELS = {"tabular_q": "TabularQ", "dqn": "DQN"}
# The env ids' reward_threshold in Gymnasium's registry; others have none unless --threshold.
SOLVED_THRESHOLDS = {
    "MountainCar-v0": -110.0,
    "CartPole-v1": 475.0,
    "CartPole-v0": 195.0,
    "Acrobot-v1": -100.0,
}
# Env ids without rl-zoo values train both algorithms this long.
DEFAULT_TIMESTEPS = 100_000
FINAL_EVAL_EPISODES = 100
# --quick: a first look in about a minute on two cores (MountainCar: DQN ~10 s per 5k steps).
QUICK = {"seeds": 2, "timesteps": 10_000, "eval_freq": 2_000, "n_eval_episodes": 5, "final_eval_episodes": 20}
# The eval env is seeded at the start of training, and again before the final evaluation, so that
# every algorithm of a seed is evaluated from the same start states. Offsets keep them apart from
# the training env's seed.
EVAL_SEED_OFFSET = 1_000_000
FINAL_EVAL_SEED_OFFSET = 2_000_000
# Bump when the runner changes what a run measures or writes: finished runs are then run again.
# 2: TensorBoard runs named ALGO_seedK_1 under tb/, with TabularQ's maps and the final evaluation.
PROTOCOL_VERSION = 2


# ------------------------------------------------------------------------ rl-zoo hyperparameters
@cache
def _zoo() -> dict[str, Any]:
    text = resources.files("tabular_sb3.compare").joinpath("zoo_dqn.json").read_text(encoding="utf-8")
    return json.loads(text)


def zoo_source() -> dict[str, str]:
    """Where the DQN hyperparameters come from (repository, file, commit)."""
    return dict(_zoo()["source"])


def zoo_entry(env_id: str) -> dict[str, Any] | None:
    """rl-baselines3-zoo's tuned DQN entry of an env id (``n_timesteps``, ``policy``,
    ``hyperparameters``), or None if the zoo has none.

    :param env_id: a Gymnasium id
    """
    entry = _zoo()["envs"].get(env_id)
    return None if entry is None else json.loads(json.dumps(entry))  # a copy the caller may change


def default_timesteps(env_id: str) -> int:
    """The default budget of both algorithms: DQN's zoo ``n_timesteps``, else ``DEFAULT_TIMESTEPS``.

    :param env_id: a Gymnasium id
    """
    entry = zoo_entry(env_id)
    return DEFAULT_TIMESTEPS if entry is None else int(entry["n_timesteps"])


def dqn_settings(env_id: str) -> dict[str, Any]:
    """DQN's policy and keyword arguments for an env id, with where they come from.

    :param env_id: a Gymnasium id
    :return: ``{"source", "policy", "hyperparameters"}``; without zoo values the hyperparameters
        are empty: SB3's defaults
    """
    entry = zoo_entry(env_id)
    if entry is None:
        return {
            "source": (
                f"stable-baselines3 {stable_baselines3.__version__} defaults (no rl-zoo entry for {env_id})"
            ),
            "policy": "MlpPolicy",
            "hyperparameters": {},
        }
    source = zoo_source()
    return {
        "source": f"{source['repository']} {source['file']} at {source['commit'][:12]}",
        "policy": entry["policy"],
        "hyperparameters": entry["hyperparameters"],
    }


def tabular_q_settings(env_id: str) -> dict[str, Any]:
    """TabularQ's preset for an env id, as data: its name, description, hyperparameters and the
    full env description (discretizer grid included).

    :param env_id: a Gymnasium id
    :return: ``{"source", "preset", "description", "hyperparameters", "env_spec"}``
    """
    preset = get_preset(env_id)
    if preset is None:
        return {
            "source": f"tabular_sb3 {__version__} defaults (no preset for {env_id})",
            "preset": None,
            "description": None,
            "hyperparameters": {},
            "env_spec": None,
        }
    return {
        "source": f"tabular_sb3 {__version__} preset {preset.name!r}",
        "preset": preset.name,
        "description": preset.description,
        # Through JSON, so tuples become lists as they will be in result files; schedules (e.g. a
        # PerVisitStepSize) are described as in model files.
        "hyperparameters": json.loads(json.dumps(_described(preset.hyperparameters))),
        "env_spec": preset.env_spec().to_json(),
    }


def _described(hyperparameters: Mapping[str, Any]) -> dict[str, Any]:
    return {
        name: schedule_to_json(value) if isinstance(value, SerializableSchedule) else value
        for name, value in hyperparameters.items()
    }


def package_versions() -> dict[str, str]:
    """The versions that a run's result depends on; part of every run's key."""
    return {
        "tabular_sb3": __version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "torch": torch.__version__,
    }


# ------------------------------------------------------------------------------- CLI parsing
def parse_algos(text: str) -> tuple[str, ...]:
    """``"tabular_q,dqn"`` to ``("tabular_q", "dqn")``, refusing unknown and repeated names.

    :param text: comma-separated algorithm names
    :raises ValueError: naming ``--algos``
    """
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    if not names:
        raise ValueError(f"--algos needs at least one of {', '.join(ALGORITHMS)}")
    unknown = [name for name in names if name not in ALGORITHMS]
    if unknown:
        raise ValueError(f"--algos: unknown {', '.join(unknown)}; choose from {', '.join(ALGORITHMS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--algos names an algorithm twice: {text}")
    return names


def _positive_int(text: str, name: str) -> int:
    cleaned = text.strip().replace("_", "")
    try:
        value = float(cleaned) if re.fullmatch(r"[0-9.]+e[0-9]+", cleaned, re.IGNORECASE) else int(cleaned)
    except ValueError:
        raise ValueError(f"{name} must be a positive integer, got {text!r}") from None
    if not math.isfinite(value) or value != int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {text!r}")
    return int(value)


def parse_timesteps(text: str) -> dict[str, int]:
    """``"50000"`` (every algorithm) or ``"tabular_q=300000,dqn=120000"`` (per algorithm).

    :param text: the ``--timesteps`` value; ``1.2e5`` and ``120_000`` are accepted
    :return: ``{"*": n}`` for one number, else ``{algo: n}``
    :raises ValueError: naming ``--timesteps``
    """
    if "=" not in text:
        return {"*": _positive_int(text, "--timesteps")}
    budgets: dict[str, int] = {}
    for part in text.split(","):
        algo, sep, value = part.partition("=")
        algo = algo.strip()
        if not sep or algo not in ALGORITHMS:
            raise ValueError(
                f"--timesteps: {part.strip()!r} is not ALGO=N with ALGO one of {', '.join(ALGORITHMS)}"
            )
        if algo in budgets:
            raise ValueError(f"--timesteps gives {algo} twice")
        budgets[algo] = _positive_int(value, f"--timesteps {algo}")
    return budgets


def check_env_id(env_id: str) -> None:
    """Refuse an env id Gymnasium does not know, before any run starts.

    ``module:EnvId`` imports ``module`` first, as ``gym.make`` does.

    :raises ValueError: naming ``ENV_ID``
    """
    module, _, name = env_id.rpartition(":")
    try:
        if module:
            importlib.import_module(module)
        gym.spec(name)
    except (gym.error.Error, ImportError) as error:
        raise ValueError(f"ENV_ID {env_id!r}: {error}") from None


# ---------------------------------------------------------------------------------- run specs
def _hash(data: Any) -> str:
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One training run: an algorithm on an env with one seed, and how it is evaluated.

    Everything a backend needs to execute it (:func:`tabular_sb3.compare.runner.execute_run`), in
    plain JSON types.

    :param env_id: the Gymnasium id
    :param algo: ``"tabular_q"`` or ``"dqn"``
    :param seed: the seed of the model and its training env
    :param timesteps: the training budget in env steps
    :param eval_freq: evaluate every this many env steps
    :param n_eval_episodes: episodes per periodic evaluation
    :param final_eval_episodes: episodes of the final evaluation
    :param settings: the algorithm's hyperparameters and their source (:func:`dqn_settings`,
        :func:`tabular_q_settings`)
    :param versions: :func:`package_versions`
    :param out: the comparison's output folder
    """

    env_id: str
    algo: str
    seed: int
    timesteps: int
    eval_freq: int
    n_eval_episodes: int
    final_eval_episodes: int
    settings: dict[str, Any]
    versions: dict[str, str]
    out: str

    def identity(self) -> dict[str, Any]:
        """What the run's result depends on (the output folder does not)."""
        data = dataclasses.asdict(self)
        del data["out"]
        data["protocol"] = {
            "version": PROTOCOL_VERSION,
            "deterministic": True,
            "eval_seed_offset": EVAL_SEED_OFFSET,
            "final_eval_seed_offset": FINAL_EVAL_SEED_OFFSET,
        }
        return data

    @property
    def key(self) -> str:
        """12 hex digits of the SHA-256 of :meth:`identity`."""
        return _hash(self.identity())[:12]

    @property
    def run_id(self) -> str:
        return f"{self.algo}_seed{self.seed}_{self.key}"

    @property
    def run_dir(self) -> pathlib.Path:
        """Where the run keeps ``result.json``, its log and a failure's traceback."""
        return pathlib.Path(self.out) / "runs" / self.run_id

    @property
    def tb_log_name(self) -> str:
        """The run's name in TensorBoard, algorithm and seed: ``TabularQ_seed0``, ``DQN_seed0``."""
        return f"{LABELS[self.algo]}_seed{self.seed}"

    @property
    def tensorboard_root(self) -> pathlib.Path:
        """``out/tb``, every run's ``tensorboard_log``: ``tensorboard --logdir out/tb`` lists them."""
        return pathlib.Path(self.out) / "tb"

    @property
    def tensorboard_dir(self) -> pathlib.Path:
        """``out/tb/TB_LOG_NAME_1``: the folder SB3 makes for the run (it appends ``_1`` to
        :attr:`tb_log_name` where no earlier attempt's folder is left; the runner removes those)."""
        return self.tensorboard_root / f"{self.tb_log_name}_1"

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSpec:
        return cls(**data)


def _default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    """A whole comparison: every algorithm over every seed, under one evaluation protocol.

    :param env_id: the Gymnasium id
    :param algos: the algorithms, in the report's order
    :param seeds: the number of seeds (seeds 0 to ``seeds - 1``)
    :param timesteps: the budget of each algorithm
    :param eval_freq: evaluate every this many env steps
    :param n_eval_episodes: episodes per periodic evaluation
    :param final_eval_episodes: episodes of the final evaluation
    :param threshold: the mean return that counts as solved, or None
    :param threshold_source: where ``threshold`` comes from, for the report
    :param out: the output folder
    :param jobs: parallel runs
    :param backend: the name of the backend that executes the runs
    :param quick: whether ``--quick`` chose the budgets
    :param address: the Ray cluster of ``--backend ray`` (``ray.init``'s address); None starts a
        local Ray instance
    """

    env_id: str
    algos: tuple[str, ...]
    seeds: int
    timesteps: dict[str, int]
    eval_freq: int
    n_eval_episodes: int
    final_eval_episodes: int
    threshold: float | None
    threshold_source: str
    out: pathlib.Path
    jobs: int
    backend: str = "local"
    quick: bool = False
    address: str | None = None

    @classmethod
    def create(
        cls,
        env_id: str,
        *,
        algos: tuple[str, ...] = ALGORITHMS,
        seeds: int | None = None,
        timesteps: dict[str, int] | None = None,
        eval_freq: int | None = None,
        n_eval_episodes: int | None = None,
        final_eval_episodes: int | None = None,
        threshold: float | None = None,
        out: str | os.PathLike[str] | None = None,
        jobs: int | None = None,
        backend: str = "local",
        quick: bool = False,
        address: str | None = None,
    ) -> CompareConfig:
        """Fill in the defaults: ``--quick``'s budgets, or the full ones; given values win over both.

        :param timesteps: :func:`parse_timesteps`'s output; missing algorithms get
            :func:`default_timesteps` (``--quick``: its budget)
        :raises ValueError: naming the argument at fault
        """
        base: dict[str, Any] = (
            dict(QUICK)
            if quick
            else {
                "seeds": 5,
                "timesteps": default_timesteps(env_id),
                "eval_freq": 5_000,
                "n_eval_episodes": 20,
                "final_eval_episodes": FINAL_EVAL_EPISODES,
            }
        )
        given = dict(timesteps or {})
        every = given.pop("*", None)
        budgets = {algo: given.get(algo, every or base["timesteps"]) for algo in algos}
        unused = set(given) - set(algos)
        if unused:
            raise ValueError(f"--timesteps gives {', '.join(sorted(unused))}, which --algos leaves out")
        if threshold is None:
            threshold = SOLVED_THRESHOLDS.get(env_id)
            source = "none" if threshold is None else f"{env_id}'s reward_threshold in Gymnasium"
        else:
            source = "--threshold"
        config = cls(
            env_id=env_id,
            algos=tuple(algos),
            seeds=base["seeds"] if seeds is None else seeds,
            timesteps=budgets,
            eval_freq=base["eval_freq"] if eval_freq is None else eval_freq,
            n_eval_episodes=base["n_eval_episodes"] if n_eval_episodes is None else n_eval_episodes,
            final_eval_episodes=(
                base["final_eval_episodes"] if final_eval_episodes is None else final_eval_episodes
            ),
            threshold=threshold,
            threshold_source=source,
            out=check_out(out) if out is not None else check_out(default_out(env_id)),
            jobs=_default_jobs() if jobs is None else jobs,
            backend=backend,
            quick=quick,
            address=address,
        )
        config.check()
        return config

    def check(self) -> None:
        """:raises ValueError: naming the argument at fault"""
        for name in ("seeds", "eval_freq", "n_eval_episodes", "final_eval_episodes", "jobs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")
        if self.address is not None and self.backend != "ray":
            raise ValueError(f"--address names a Ray cluster: it needs --backend ray, not {self.backend}")
        for algo, budget in self.timesteps.items():
            if budget < self.eval_freq:
                raise ValueError(
                    f"--eval-freq {self.eval_freq} exceeds {algo}'s --timesteps {budget}: "
                    "it would never be evaluated during training"
                )

    def settings(self, algo: str) -> dict[str, Any]:
        """The hyperparameters of an algorithm here, with their source."""
        return tabular_q_settings(self.env_id) if algo == "tabular_q" else dqn_settings(self.env_id)

    def run_specs(self) -> list[RunSpec]:
        """One spec per (algorithm, seed), seeds inner, in the report's order."""
        versions = package_versions()
        specs = []
        for algo in self.algos:
            settings = self.settings(algo)
            for seed in range(self.seeds):
                specs.append(
                    RunSpec(
                        env_id=self.env_id,
                        algo=algo,
                        seed=seed,
                        timesteps=self.timesteps[algo],
                        eval_freq=self.eval_freq,
                        n_eval_episodes=self.n_eval_episodes,
                        final_eval_episodes=self.final_eval_episodes,
                        settings=settings,
                        versions=versions,
                        out=str(self.out),
                    )
                )
        return specs


def check_out(out: str | os.PathLike[str]) -> pathlib.Path:
    """Refuse an output folder that cannot be one, before any run starts: an empty path, a file
    (or a path below one), or a place where this process cannot create and write files.

    Nothing is left behind: writing is tried with a temporary folder, removed at once.

    :param out: the ``--out`` value
    :return: it as a path
    :raises ValueError: naming ``--out`` and the reason
    """
    if not str(out).strip():
        raise ValueError("--out must not be empty (give . for the current folder)")
    path = pathlib.Path(out)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        where = "is a file" if existing == path else f"lies below {existing}, which is a file"
        raise ValueError(f"--out {str(out)!r} {where}: give a folder")
    try:
        tempfile.TemporaryDirectory(dir=existing, prefix=".tabular-sb3-probe-").cleanup()
    except OSError as error:
        raise ValueError(
            f"--out {str(out)!r}: cannot write in {existing} ({error.strerror or error})"
        ) from None
    return path


def default_out(env_id: str) -> pathlib.Path:
    """``runs/compare/ENV_ID``, with characters unsafe in a folder name replaced."""
    return pathlib.Path("runs") / "compare" / re.sub(r"[^A-Za-z0-9._-]", "_", env_id)
