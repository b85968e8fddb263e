"""The old import path of the grid and the observation wrappers, now in :mod:`tabular_sb3.common`."""

from tabular_sb3.common.discretizer import (
    DiscretizeObservation,
    Discretizer,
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
