"""The old import path of :mod:`tabular_sb3.common.vector_wrappers`, where the code now lives."""

from tabular_sb3.common.vector_wrappers import (
    DiscretizeVectorObservation,
)

__all__ = ["DiscretizeVectorObservation"]
