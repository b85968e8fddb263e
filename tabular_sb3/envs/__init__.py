"""The package's own Gymnasium envs; ``import tabular_sb3`` registers their ids.

Adding an env: its class in a module here, an entry in
:data:`~tabular_sb3.envs.registration.ENV_SPECS`, and its name exported below.
"""

from tabular_sb3.envs.dyna_maze import DYNA_MAZE_ID, DynaMazeEnv
from tabular_sb3.envs.maximization_bias import MAXIMIZATION_BIAS_ID, MaximizationBiasEnv
from tabular_sb3.envs.mountain_car import MountainCarVectorEnv
from tabular_sb3.envs.registration import ENV_SPECS, MOUNTAIN_CAR_ID, VECTOR_IDS, register_envs

__all__ = [
    "DYNA_MAZE_ID",
    "ENV_SPECS",
    "MAXIMIZATION_BIAS_ID",
    "MOUNTAIN_CAR_ID",
    "VECTOR_IDS",
    "DynaMazeEnv",
    "MaximizationBiasEnv",
    "MountainCarVectorEnv",
    "register_envs",
]
