"""What a comparison runs: the algorithms, their budgets and hyperparameters, and the run specs.

A :class:`RunSpec` is one (algorithm, seed) training run, complete and JSON-serializable, so any
backend can execute it. Its :attr:`RunSpec.key` hashes everything that can change its result, so a
finished run is reused exactly when its configuration is unchanged. The algorithms' settings live
in :mod:`tabular_sb3.compare.settings`, the option checks in :mod:`tabular_sb3.compare.options`;
both are re-exported here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
from typing import Any

from tabular_sb3.compare.options import (
    MAX_SEEDS,
    check_actions,
    check_out,
    default_out,
)
from tabular_sb3.compare.settings import (
    ALGORITHMS,
    algorithm_label,
    default_timesteps,
    dqn_settings,
    is_tabular,
    known_algorithms,
    package_versions,
    tabular_settings,
)

__all__ = [
    "FINAL_EVAL_EPISODES",
    "QUICK",
    "SOLVED_THRESHOLDS",
    "CompareConfig",
    "RunSpec",
]

# The env ids' reward_threshold in Gymnasium's registry; others have none unless --threshold.
SOLVED_THRESHOLDS = {
    "MountainCar-v0": -110.0,
    "CartPole-v1": 475.0,
    "CartPole-v0": 195.0,
    "Acrobot-v1": -100.0,
}
FINAL_EVAL_EPISODES = 100
# --quick: a first look in about a minute on two cores.
QUICK = {"seeds": 2, "timesteps": 10_000, "eval_freq": 2_000, "n_eval_episodes": 5, "final_eval_episodes": 20}
FULL = {"seeds": 5, "eval_freq": 5_000, "n_eval_episodes": 20, "final_eval_episodes": FINAL_EVAL_EPISODES}
# The eval env is seeded at the start of training, and again before the final evaluation, so that
# every algorithm of a seed is evaluated from the same start states. Offsets keep them apart from
# the training env's seed.
EVAL_SEED_OFFSET = 1_000_000
FINAL_EVAL_SEED_OFFSET = 2_000_000
# Bump when the runner changes what a run measures or writes: finished runs are then run again.
# 2: TensorBoard runs named ALGO_seedK_1 under tb/, with TabularQ's maps and the final evaluation.
PROTOCOL_VERSION = 2


# ---------------------------------------------------------------------------------- run specs
def _hash(data: Any) -> str:
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One training run: an algorithm on an env with one seed, and how it is evaluated.

    Everything a backend needs to execute it (:func:`tabular_sb3.compare.execute.execute_run`), in
    plain JSON types.

    :param env_id: the Gymnasium id
    :param algo: a registry name (``"tabular_q"``, ...) or ``"dqn"``
    :param seed: the seed of the model and its training env
    :param timesteps: the training budget in env steps
    :param eval_freq: evaluate every this many env steps
    :param n_eval_episodes: episodes per periodic evaluation
    :param final_eval_episodes: episodes of the final evaluation
    :param settings: the algorithm's hyperparameters and their source (:func:`dqn_settings`,
        :func:`tabular_settings`)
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
        return f"{algorithm_label(self.algo)}_seed{self.seed}"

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
        """:param data: :meth:`to_json`'s dict"""
        return cls(**data)


def _budgets(algos: tuple[str, ...], timesteps: dict[str, int], default: int) -> dict[str, int]:
    """Each algorithm's budget: its own ``--timesteps``, else the one for all, else ``default``."""
    given = dict(timesteps)
    every = given.pop("*", None)
    unused = set(given) - set(algos)
    if unused:
        raise ValueError(f"--timesteps gives {', '.join(sorted(unused))}, which --algos leaves out")
    return {algo: given.get(algo, every or default) for algo in algos}


def _threshold(env_id: str, threshold: float | None) -> tuple[float | None, str]:
    """The solved threshold and where it comes from, for the report."""
    if threshold is not None:
        return threshold, "--threshold"
    known = SOLVED_THRESHOLDS.get(env_id)
    return known, "none" if known is None else f"{env_id}'s reward_threshold in Gymnasium"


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

        :param env_id: the Gymnasium id
        :param algos: registry names and ``"dqn"``, in the report's order
        :param seeds: see the class (default 5; ``--quick``: 2)
        :param timesteps: :func:`parse_timesteps`'s output; missing algorithms get
            :func:`default_timesteps` (``--quick``: its budget)
        :param eval_freq: see the class
        :param n_eval_episodes: see the class
        :param final_eval_episodes: see the class
        :param threshold: see the class (default: :data:`SOLVED_THRESHOLDS`)
        :param out: see the class (default: ``runs/compare/ENV_ID``)
        :param jobs: see the class (default: the cores this process may use)
        :param backend: see the class
        :param quick: see the class
        :param address: see the class
        :raises ValueError: naming the argument at fault
        """
        base: dict[str, Any] = dict(QUICK) if quick else {**FULL, "timesteps": default_timesteps(env_id)}
        given = {"seeds": seeds, "eval_freq": eval_freq, "n_eval_episodes": n_eval_episodes}
        given["final_eval_episodes"] = final_eval_episodes
        threshold, source = _threshold(env_id, threshold)
        config = cls(
            env_id=env_id,
            algos=tuple(algos),
            timesteps=_budgets(tuple(algos), timesteps or {}, base["timesteps"]),
            threshold=threshold,
            threshold_source=source,
            out=check_out(out) if out is not None else check_out(default_out(env_id)),
            jobs=_default_jobs() if jobs is None else jobs,
            backend=backend,
            quick=quick,
            address=address,
            **{name: base[name] if value is None else value for name, value in given.items()},
        )
        config.check()
        check_actions(env_id, config.algos)
        return config

    def check(self) -> None:
        """:raises ValueError: naming the argument at fault"""
        known = known_algorithms()
        unknown = [algo for algo in self.algos if algo not in known]
        if unknown or not self.algos:
            raise ValueError(
                f"--algos: unknown {', '.join(unknown) or 'none given'}; choose from {', '.join(known)}"
            )
        for name in ("seeds", "eval_freq", "n_eval_episodes", "final_eval_episodes", "jobs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")
        if self.seeds > MAX_SEEDS:
            raise ValueError(f"--seeds must be at most {MAX_SEEDS:,}, got {self.seeds:,}")
        if self.address is not None and self.backend != "ray":
            raise ValueError(f"--address names a Ray cluster: it needs --backend ray, not {self.backend}")
        for algo, budget in self.timesteps.items():
            if budget < self.eval_freq:
                raise ValueError(
                    f"--eval-freq {self.eval_freq} exceeds {algo}'s --timesteps {budget}: "
                    "it would never be evaluated during training"
                )

    def settings(self, algo: str) -> dict[str, Any]:
        """The hyperparameters of an algorithm here, with their source.

        :param algo: a registry name or ``"dqn"``
        """
        if is_tabular(algo):
            return tabular_settings(self.env_id, algo)
        return dqn_settings(self.env_id)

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
