"""The package's own Gymnasium envs. ``import tabular_sb3`` registers their ids (see :mod:`.registration`)."""

from tabular_sb3.envs.mountain_car import MountainCarVectorEnv
from tabular_sb3.envs.registration import ENV_SPECS, MOUNTAIN_CAR_ID, VECTOR_IDS, register_envs

__all__ = ["ENV_SPECS", "MOUNTAIN_CAR_ID", "VECTOR_IDS", "MountainCarVectorEnv", "register_envs"]
