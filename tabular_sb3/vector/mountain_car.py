"""The old import path of :mod:`tabular_sb3.envs.mountain_car`, where the code now lives."""

from tabular_sb3.envs.mountain_car import (
    MountainCarVectorEnv,
)

__all__ = ["MountainCarVectorEnv"]
