"""``tabular-sb3 tune ENV_ID``: an Optuna search over a tabular algorithm's representation and
hyperparameters (``--algo``, ``tabular_q`` by default), each trial scored by its greedy evaluations.

Workers share a study through an Optuna storage (a journal file by default). Needs the ``tune``
extra; ``docs/guide/zoo.md`` ("Tuning") gives the search space and the storage choices. The
package: :mod:`~tabular_sb3.tune.config` (the worker's options), :mod:`~tabular_sb3.tune.space`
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
