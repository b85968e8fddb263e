"""The vector loop's old import path: it lives in the algorithm package now.

:mod:`tabular_sb3.tabular_q.batched` (the loop, a method of the model) and
:mod:`tabular_sb3.tabular_q.batched_rule` (the batched rule and explorer).
"""

from tabular_sb3.tabular_q.batched import (
    LOG_EVERY_VECTOR_STEPS,
    BatchedLearning,
    TimestepProgressBar,
    check_supported,
    learn_vector,
    reads_infos,
    vector_env_for_table,
)
from tabular_sb3.tabular_q.batched_rule import BatchedEpsilonGreedy, BatchedQLearning

__all__ = [
    "LOG_EVERY_VECTOR_STEPS",
    "BatchedEpsilonGreedy",
    "BatchedLearning",
    "BatchedQLearning",
    "TimestepProgressBar",
    "check_supported",
    "learn_vector",
    "reads_infos",
    "vector_env_for_table",
]
