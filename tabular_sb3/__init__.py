"""Tabular Q-learning as a first-class Stable-Baselines3 algorithm."""

from tabular_sb3 import envs as _envs  # noqa: F401  (registers the package's env ids)
from tabular_sb3.double_q import DoubleQ
from tabular_sb3.expected_sarsa import ExpectedSARSA
from tabular_sb3.sarsa import TabularSARSA
from tabular_sb3.tabular_q import TabularPolicy, TabularQ
from tabular_sb3.version import __version__
from tabular_sb3.wrappers import DiscretizeObservation, Discretizer, EarlyTerminationPenalty

__all__ = [
    "DiscretizeObservation",
    "Discretizer",
    "DoubleQ",
    "EarlyTerminationPenalty",
    "ExpectedSARSA",
    "TabularPolicy",
    "TabularQ",
    "TabularSARSA",
    "__version__",
]
