"""The bench's rows: one env and algorithm per row, each env in a fresh process, gathered in a report."""

from __future__ import annotations

import datetime
import functools
import json
import multiprocessing
import os
import pathlib
import platform
import resource
import statistics
from typing import Any, BinaryIO, cast

import gymnasium as gym
import stable_baselines3 as sb3

from tabular_sb3 import TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS, get_algorithm
from tabular_sb3.bench.breakdown import ENV_EXTRA, WHOLE, step_breakdown
from tabular_sb3.bench.timing import (
    BENCH_ENVS,
    bench_model,
    bench_preset,
    discretizer_costs,
    interleaved_seconds,
)
from tabular_sb3.bench.vector import VECTOR_BENCH_ENVS, bench_vector
from tabular_sb3.common.files import write_atomically
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.version import __version__

__all__ = ["ALGORITHM_ENVS", "algorithm_names", "algorithm_rows", "bench_env", "bench_rows", "run_bench"]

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


def algorithm_rows(names: tuple[str, ...] | None = None) -> list[tuple[str, tuple[str, ...]]]:
    """The ``--algos`` rows: for each env of :data:`ALGORITHM_ENVS`, the algorithms benched together
    (:func:`bench_rows`), TabularQ first as the reference of the others. All registered algorithms
    (:data:`~tabular_sb3.algorithms.TABULAR_ALGORITHMS`) by default, so that a newly registered
    one gets its rows.

    :param names: the algorithms to include (None: all registered ones; empty: no rows)
    :return: ``(env id, algorithm names)`` for each env
    :raises ValueError: for an unknown algorithm name
    """
    chosen = tuple(TABULAR_ALGORITHMS) if names is None else names
    for name in chosen:
        get_algorithm(name)
    if not chosen:
        return []
    family = (TabularQ.algorithm_name, *(name for name in chosen if name != TabularQ.algorithm_name))
    return [(env_id, family) for env_id in ALGORITHM_ENVS]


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
    return bench_rows(name, steps, repeats, (algorithm,), seed)[0]


def bench_rows(
    name: str, steps: int, repeats: int, algorithms: tuple[str, ...], seed: int = 0
) -> list[dict[str, Any]]:
    """:func:`bench_env` for several algorithms on one env, their chunks taking turns
    (:func:`~tabular_sb3.bench.timing.interleaved_seconds`), so that their ratios compare within one
    stretch of the machine's speed. Each row also gives the bytes of its model's tables.

    :param name: ``"ENV_ID"`` (its default preset) or ``"ENV_ID:PRESET"``
    :param steps: env steps per run, on each side, for each algorithm
    :param repeats: runs (each with fresh envs and fresh models)
    :param algorithms: registered algorithm names
    :param seed: the seed of every run
    :return: one row per algorithm, in the order given, JSON-ready
    """
    preset = bench_preset(name)
    variants = [(algorithm, arguments) for algorithm in algorithms for arguments in _variants(algorithm)]
    classes = tuple(_builder(algorithm, arguments) for algorithm, arguments in variants)
    runs = [interleaved_seconds(name, steps, classes, seed) for _ in range(repeats)]
    discretizer = discretizer_costs(preset.env_id)
    rows = []
    for index, ((algorithm, arguments), cls) in enumerate(zip(variants, classes, strict=True)):
        pairs_of = [run[index] for run in runs]
        ratios = [statistics.median(bare / learn for bare, learn in pairs) for pairs in pairs_of]
        row = {
            "env_id": preset.env_id,
            "preset": preset.name,
            "name": name,
            "algorithm": algorithm,
            **({"arguments": arguments} if arguments else {}),
            "steps": steps,
            "repeats": repeats,
            "bare_steps_per_second": statistics.median(steps / sum(b for b, _ in p) for p in pairs_of),
            "learn_steps_per_second": statistics.median(steps / sum(s for _, s in p) for p in pairs_of),
            "ratio": statistics.median(ratios),
            "ratios": ratios,
            "table_bytes": _table_bytes(bench_model(name, seed, cls)),
            "discretizer": discretizer,
            **_split_breakdown(step_breakdown(name, seed=seed, algorithm=cls)),
        }
        rows.append(row)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return [{**row, "peak_rss_bytes": peak} for row in rows]


def _variants(algorithm: str) -> tuple[dict[str, Any], ...]:
    """The constructor arguments of an algorithm's rows: its ``bench_variants`` (Dyna-Q's
    planning steps), else one row with none."""
    return tuple(getattr(get_algorithm(algorithm), "bench_variants", ())) or ({},)


def _builder(algorithm: str, arguments: dict[str, Any]) -> type[TabularAlgorithm]:
    """The class of a row, its variant's arguments bound (the harness calls it as the class)."""
    cls = get_algorithm(algorithm)
    return cast("type[TabularAlgorithm]", functools.partial(cls, **arguments)) if arguments else cls


def _table_bytes(model: TabularAlgorithm) -> int:
    """The bytes of a model's tables: its Q-table, visit counts and any tables of its own."""
    tables = [model.q_table, model.policy.visits, *(getattr(model, name) for name in model.extra_tables)]
    return sum(int(table.nbytes) for table in tables)


def _split_breakdown(parts: dict[str, float]) -> dict[str, dict[str, float]]:
    """The parts timed on their own (``breakdown_us``), apart from the two measured in interleaved
    chunks (``breakdown_whole_us``): a difference of two timings, which may come out negative."""
    measured = {name: parts.pop(name) for name in (ENV_EXTRA, WHOLE)}
    return {"breakdown_us": parts, "breakdown_whole_us": measured}


def _write_bytes(file: BinaryIO, content: bytes) -> None:
    file.write(content)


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
    :param algorithms: registered algorithm names whose :func:`algorithm_rows` are added (empty:
        none), each env's in one process with TabularQ's, interleaved (:func:`bench_rows`)
    :return: the report
    """
    context = multiprocessing.get_context("spawn")
    families = algorithm_rows(algorithms)
    results = []
    # An env the families cover gets its TabularQ row there, benched beside the others.
    for name in (name for name in envs if name not in dict(families)):
        with context.Pool(1) as pool:
            results.append(pool.apply(bench_env, (name, steps, repeats)))
    for env_id, family in families:
        with context.Pool(1) as pool:
            results += pool.apply(bench_rows, (env_id, steps, repeats, family))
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
        # Atomically: a link planted at the path is replaced, not written through.
        text = json.dumps(report, indent=2).encode()
        write_atomically(pathlib.Path(json_path), functools.partial(_write_bytes, content=text))
    return report
