"""Tabular Q-learning as a first-class Stable-Baselines3 algorithm."""

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.tabular.policies import TabularPolicy
from tabular_sb3.common.wrappers import DiscretizeObservation, EarlyTerminationPenalty
from tabular_sb3.double_q import DoubleQ
from tabular_sb3.dyna_q import DynaQ
from tabular_sb3.envs import register_envs
from tabular_sb3.expected_sarsa import ExpectedSARSA
from tabular_sb3.n_step_sarsa import NStepSARSA
from tabular_sb3.sarsa import TabularSARSA
from tabular_sb3.tabular_q import TabularQ
from tabular_sb3.version import __version__

__all__ = [
    "DiscretizeObservation",
    "Discretizer",
    "DoubleQ",
    "DynaQ",
    "EarlyTerminationPenalty",
    "ExpectedSARSA",
    "NStepSARSA",
    "TabularPolicy",
    "TabularQ",
    "TabularSARSA",
    "__version__",
]

# The package's own env ids, registered on import as Gymnasium registers its own.
register_envs()
