"""The old import path of :mod:`tabular_sb3.common.callbacks`, where the code now lives."""

from tabular_sb3.common.callbacks import (
    RECORD_SCALARS,
    EpsilonScheduleCallback,
    EvaluationRecord,
    PeriodicEvalCallback,
    SuccessFn,
)

__all__ = [
    "RECORD_SCALARS",
    "EpsilonScheduleCallback",
    "EvaluationRecord",
    "PeriodicEvalCallback",
    "SuccessFn",
]
