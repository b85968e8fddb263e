"""``tabular-sb3 tune ENV_ID``: an Optuna search over a tabular algorithm's representation and
hyperparameters (``--algo``: any name of :data:`~tabular_sb3.algorithms.TABULAR_ALGORITHMS`,
``tabular_q`` by default).

Each trial trains one model of the algorithm on ENV_ID and is scored by
:class:`~tabular_sb3.common.eval_callback.PeriodicEvalCallback`: the mean greedy return of every evaluation is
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

The package: :mod:`~tabular_sb3.tune.config` (the worker's options), :mod:`~tabular_sb3.tune.space`
(the search space), :mod:`~tabular_sb3.tune.objective` (one trial), :mod:`~tabular_sb3.tune.study`
(the study and its report).
"""

from tabular_sb3.tune.config import (
    DEFAULT_ALGO,
    DEFAULT_EVAL_EPISODES,
    DEFAULT_TIMESTEPS,
    EVAL_SEED_OFFSET,
    GAMMAS,
    MAX_BINS,
    MAX_TILES,
    N_TILINGS,
    REPORT_FORMAT,
    TABLE_ENTRIES_LIMIT,
    TRACE_LAMBDAS,
    TuneConfig,
)
from tabular_sb3.tune.objective import objective
from tabular_sb3.tune.space import Candidate, SearchSpace, supports_traces
from tabular_sb3.tune.study import (
    TuneResult,
    best_trial_report,
    make_storage,
    open_study,
    redact_storage,
    run_tune,
)

__all__ = [
    "DEFAULT_ALGO",
    "DEFAULT_EVAL_EPISODES",
    "DEFAULT_TIMESTEPS",
    "EVAL_SEED_OFFSET",
    "GAMMAS",
    "MAX_BINS",
    "MAX_TILES",
    "N_TILINGS",
    "REPORT_FORMAT",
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
    "supports_traces",
]
