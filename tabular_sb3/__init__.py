"""Tabular Q-learning as a first-class Stable-Baselines3 algorithm."""

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.wrappers import DiscretizeObservation, EarlyTerminationPenalty
from tabular_sb3.envs import register_envs
from tabular_sb3.tabular_q import TabularPolicy, TabularQ
from tabular_sb3.version import __version__

__all__ = [
    "DiscretizeObservation",
    "Discretizer",
    "EarlyTerminationPenalty",
    "TabularPolicy",
    "TabularQ",
    "__version__",
]

# The package's own env ids, registered on import as Gymnasium registers its own.
register_envs()
