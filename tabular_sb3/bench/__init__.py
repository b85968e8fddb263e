"""``tabular-sb3 bench``: how close ``TabularQ.learn`` runs to the bare environment loop.

Each row's ratio compares ``learn`` with a bare loop replaying its actions, the two alternating in
chunks of :data:`CHUNK_STEPS` steps so that a slow moment of the machine hits both alike; the
report gives the median over ``repeats`` runs, with peak memory, the discretizer's cost, a per-step
breakdown, the vector path (:func:`bench_vector`) and the family's rows (:func:`algorithm_rows`).
``docs/guide/performance.md`` says how each figure is measured. The modules:
:mod:`~tabular_sb3.bench.timing` (the harness), :mod:`~tabular_sb3.bench.breakdown`,
:mod:`~tabular_sb3.bench.rows` (the rows and the whole run), :mod:`~tabular_sb3.bench.vector` and
:mod:`~tabular_sb3.bench.report`.
"""

from __future__ import annotations

from tabular_sb3.bench import rows, timing, vector
from tabular_sb3.bench.report import format_report
from tabular_sb3.bench.rows import algorithm_names, algorithm_rows, bench_env, bench_rows, run_bench
from tabular_sb3.bench.timing import (
    bench_model,
    bench_preset,
    discretizer_costs,
    interleaved_seconds,
    make_bench_env,
    paired_seconds,
    rollout_observations,
)
from tabular_sb3.bench.vector import bench_vector, vector_breakdown

# The constants again, each with its doc comment here, where the API page reads them.
#: ``ENV_ID`` or ``ENV_ID:PRESET``. MountainCar's ``grid`` row is the SB3-path target's loop (a
#: ``DiscretizeObservation`` grid); its default preset tile-codes and keeps eligibility traces.
BENCH_ENVS = timing.BENCH_ENVS
#: The bare loop and ``learn`` alternate in chunks of this many steps.
CHUNK_STEPS = timing.CHUNK_STEPS
#: The envs on which ``--algos`` adds a row per registered tabular algorithm.
ALGORITHM_ENVS = rows.ALGORITHM_ENVS
#: The vector bench's envs.
VECTOR_BENCH_ENVS = vector.VECTOR_BENCH_ENVS
#: The vector bench's chunk, in vector steps.
VECTOR_CHUNK_STEPS = vector.VECTOR_CHUNK_STEPS
#: The vector bench's hyperparameters.
VECTOR_HYPERPARAMETERS = vector.VECTOR_HYPERPARAMETERS

__all__ = [
    "ALGORITHM_ENVS",
    "BENCH_ENVS",
    "CHUNK_STEPS",
    "VECTOR_BENCH_ENVS",
    "VECTOR_CHUNK_STEPS",
    "VECTOR_HYPERPARAMETERS",
    "algorithm_names",
    "algorithm_rows",
    "bench_env",
    "bench_model",
    "bench_preset",
    "bench_rows",
    "bench_vector",
    "discretizer_costs",
    "format_report",
    "interleaved_seconds",
    "make_bench_env",
    "paired_seconds",
    "rollout_observations",
    "run_bench",
    "vector_breakdown",
]
