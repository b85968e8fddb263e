"""The package's own Gymnasium envs; importing this package registers their ids."""

from tabular_sb3.envs import maximization_bias
from tabular_sb3.envs.maximization_bias import MAXIMIZATION_BIAS_ID, MaximizationBiasEnv

__all__ = ["MAXIMIZATION_BIAS_ID", "MaximizationBiasEnv"]

maximization_bias.register()
