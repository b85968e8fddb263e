"""``tabular-sb3 bench``: how close ``TabularQ.learn`` runs to the bare environment loop.

Every figure is measured in one run, on one machine, and compared as a ratio within that run:

- ``TabularQ.learn`` on a ``make_vec_env`` VecEnv (Monitor and the preset's discretizer
  included), with SB3's full per-step obligations (callbacks, the info buffer, the truncation
  bootstrap, logging);
- the bare loop: an identical VecEnv stepped through the actions ``learn`` took, and nothing
  else, so that its episodes end and reset where ``learn``'s did;
- the discretizer's cost per observation against the course lab's inline ``np.round`` rounding;
- peak resident memory, each env measured in its own process;
- a per-step cost breakdown of the learn loop's parts, against the whole they add up to;
- the vector path (:func:`bench_vector`): Gymnasium's native vector env (``N = 256`` envs) stepped
  bare, against ``TabularQ.learn`` on it, with the default callback and with a callback list, and
  the cost of each part of a vector step;
- with ``--algos``, rows for each registered tabular algorithm on Taxi-v4 and CliffWalking-v1
  (:func:`algorithm_rows`), each env's algorithms benched in one process, their chunks taking
  turns (:func:`bench_rows`), against TabularQ's row measured beside them.

``learn`` and the bare loop alternate in chunks of :data:`CHUNK_STEPS` steps, so that a slow
moment of the machine hits both sides alike: the ratio of a run is the median of its chunk pairs'
ratios, and the report gives the median over ``repeats`` runs (fresh envs and model each). The
vector sides take turns in the same way, in chunks of :data:`VECTOR_CHUNK_STEPS` vector steps.

The modules: :mod:`~tabular_sb3.bench.timing` (the harness), :mod:`~tabular_sb3.bench.breakdown`,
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
