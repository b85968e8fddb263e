"""The old import path of the grid and its wrappers, now in :mod:`tabular_sb3.common.discretizer` and
:mod:`tabular_sb3.common.wrappers`."""

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.wrappers import (
    DiscretizeObservation,
    EarlyTerminationPenalty,
    describe_grid_difference,
    find_discretizer,
    find_wrapper_attribute,
)

__all__ = [
    "DiscretizeObservation",
    "Discretizer",
    "EarlyTerminationPenalty",
    "describe_grid_difference",
    "find_discretizer",
    "find_wrapper_attribute",
]
