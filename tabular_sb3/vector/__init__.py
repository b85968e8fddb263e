"""TabularQ on Gymnasium's native vector envs: batched discretization, autoreset and updates.

``TabularQ(envs)`` with a Gymnasium ``VectorEnv`` (discretized, e.g. by
:class:`DiscretizeVectorObservation`) presents it to SB3 as a ``VecEnv`` and learns whole
batches at a time in numpy (``docs/guide/vector.md`` describes the path)::

    envs = gym.make_vec("CartPole-v1", num_envs=256, vectorization_mode="vector_entry_point")
    envs = DiscretizeVectorObservation(envs, (1, 1, 6, 12), low=..., high=...)
    model = TabularQ(envs).learn(1_000_000)

``import tabular_sb3`` registers :data:`MOUNTAIN_CAR_ID`, ``"tabular_sb3/MountainCar-v0"`` (see
:mod:`tabular_sb3.envs`): Gymnasium's ``MountainCar-v0`` with a ``vector_entry_point``. So
``gym.make_vec("tabular_sb3/MountainCar-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds a :class:`MountainCarVectorEnv`, while ``gym.make`` of the same id builds Gymnasium's own
env (with its 200-step limit).
"""

from tabular_sb3.common.vector_wrappers import DiscretizeVectorObservation
from tabular_sb3.envs.mountain_car import MountainCarVectorEnv
from tabular_sb3.envs.registration import MOUNTAIN_CAR_ID
from tabular_sb3.vector.make import make_vector_env

__all__ = [
    "MOUNTAIN_CAR_ID",
    "DiscretizeVectorObservation",
    "MountainCarVectorEnv",
    "make_vector_env",
]
