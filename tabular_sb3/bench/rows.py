"""The bench's rows: one env and algorithm per row, each in a fresh process, gathered in a report."""

from __future__ import annotations

import datetime
import json
import multiprocessing
import os
import platform
import resource
import statistics
from typing import Any

import gymnasium as gym
import stable_baselines3 as sb3

from tabular_sb3.algorithms import TABULAR_ALGORITHMS, get_algorithm
from tabular_sb3.bench.breakdown import ENV_EXTRA, WHOLE, step_breakdown
from tabular_sb3.bench.timing import BENCH_ENVS, bench_preset, discretizer_costs, paired_seconds
from tabular_sb3.bench.vector import VECTOR_BENCH_ENVS, bench_vector
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.version import __version__

__all__ = ["ALGORITHM_ENVS", "algorithm_names", "algorithm_rows", "bench_env", "run_bench"]

#: The envs on which ``--algos`` compares the registered algorithms: small discrete tables, so a
#: row's cost is the algorithm's own loop and update rule.
ALGORITHM_ENVS = ("Taxi-v4", "CliffWalking-v1")


def algorithm_names(text: str) -> tuple[str, ...]:
    """The algorithms ``--algos`` names: comma-separated registered names, ``"all"``, or none.

    :param text: the option's value
    :raises ValueError: for an unknown name, listing the known ones
    """
    if text == "all":
        return tuple(TABULAR_ALGORITHMS)
    names = tuple(name for name in text.split(",") if name)
    for name in names:
        get_algorithm(name)
    return names


def algorithm_rows(names: tuple[str, ...] | None = None) -> list[tuple[str, type[TabularQ]]]:
    """``(row name, algorithm class)`` for each env of :data:`ALGORITHM_ENVS` and each registered
    algorithm (:data:`~tabular_sb3.algorithms.TABULAR_ALGORITHMS`), so that a newly registered
    algorithm gets its rows.

    :param names: the algorithms to include (None: all registered ones)
    :return: the rows, env by env
    :raises ValueError: for an unknown algorithm name
    """
    classes = list(TABULAR_ALGORITHMS.values()) if names is None else [get_algorithm(n) for n in names]
    return [(env_id, cls) for env_id in ALGORITHM_ENVS for cls in classes]


def bench_env(
    name: str, steps: int, repeats: int, seed: int = 0, algorithm: str = "tabular_q"
) -> dict[str, Any]:
    """Bench one env: interleaved bare and learn chunks, discretizer costs, breakdown, peak memory.

    :param name: ``"ENV_ID"`` (its default preset) or ``"ENV_ID:PRESET"``
    :param steps: env steps per run, on each side
    :param repeats: runs (each with fresh envs and a fresh model)
    :param seed: the seed of every run
    :param algorithm: the registered name of the algorithm that learns
        (:data:`~tabular_sb3.algorithms.TABULAR_ALGORITHMS`)
    :return: the figures, JSON-ready
    """
    preset = bench_preset(name)
    env_id = preset.env_id
    cls = get_algorithm(algorithm)
    bare, learn, ratios = [], [], []
    for _ in range(repeats):
        pairs = paired_seconds(name, steps, seed, algorithm=cls)
        bare.append(steps / sum(seconds for seconds, _ in pairs))
        learn.append(steps / sum(seconds for _, seconds in pairs))
        ratios.append(statistics.median(bare_s / learn_s for bare_s, learn_s in pairs))
    return {
        "env_id": env_id,
        "preset": preset.name,
        "name": name,
        "algorithm": algorithm,
        "steps": steps,
        "repeats": repeats,
        "bare_steps_per_second": statistics.median(bare),
        "learn_steps_per_second": statistics.median(learn),
        "ratio": statistics.median(ratios),
        "ratios": ratios,
        "discretizer": discretizer_costs(env_id),
        **_split_breakdown(step_breakdown(name, seed=seed, algorithm=cls)),
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def _split_breakdown(parts: dict[str, float]) -> dict[str, dict[str, float]]:
    """The parts timed on their own (``breakdown_us``), apart from the two measured in interleaved
    chunks (``breakdown_whole_us``): a difference of two timings, which may come out negative."""
    measured = {name: parts.pop(name) for name in (ENV_EXTRA, WHOLE)}
    return {"breakdown_us": parts, "breakdown_whole_us": measured}


def run_bench(
    envs: tuple[str, ...] = BENCH_ENVS,
    steps: int = 50_000,
    repeats: int = 5,
    json_path: str | None = None,
    vector_envs: tuple[str, ...] = VECTOR_BENCH_ENVS,
    vector_steps: int = 1_000_000,
    n_envs: int = 256,
    algorithms: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Bench each env in a fresh process (so its peak memory is its own) and gather the figures.

    :param envs: ``ENV_ID`` or ``ENV_ID:PRESET`` names (see :func:`bench_preset`)
    :param steps: env steps per run
    :param repeats: bare/learn pairs per env (and rounds of the vector runs)
    :param json_path: where to write the JSON report (None: nowhere)
    :param vector_envs: env ids for the vector path (:func:`bench_vector`; empty: none)
    :param vector_steps: env steps per vector run
    :param n_envs: envs of the vector path
    :param algorithms: registered algorithm names whose :func:`algorithm_rows` are added (empty: none)
    :return: the report
    """
    context = multiprocessing.get_context("spawn")
    rows = [(name, "tabular_q") for name in envs]
    rows += [(name, cls.algorithm_name) for name, cls in algorithm_rows(algorithms)]
    results = []
    for name, algorithm in rows:
        with context.Pool(1) as pool:
            results.append(pool.apply(bench_env, (name, steps, repeats, 0, algorithm)))
    vector_results = []
    for env_id in vector_envs:
        with context.Pool(1) as pool:
            vector_results.append(pool.apply(bench_vector, (env_id, n_envs, vector_steps, repeats)))
    report = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
        },
        "versions": {
            "tabular_sb3": __version__,
            "stable_baselines3": sb3.__version__,
            "gymnasium": gym.__version__,
        },
        "envs": results,
        "vector": vector_results,
    }
    if json_path is not None:
        with open(json_path, "w") as file:
            json.dump(report, file, indent=2)
    return report
