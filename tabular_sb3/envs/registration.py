"""The package's own Gymnasium env ids, registered in one place by ``import tabular_sb3``.

To add an env: put its class in a module of :mod:`tabular_sb3.envs` and add its keywords for
``gymnasium.register`` to :data:`ENV_SPECS`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from tabular_sb3.envs.dyna_maze import DYNA_MAZE_ID
from tabular_sb3.envs.maximization_bias import MAXIMIZATION_BIAS_ID

__all__ = ["ENV_SPECS", "MOUNTAIN_CAR_ID", "VECTOR_IDS", "register_envs"]

#: The id under which :class:`~tabular_sb3.envs.MountainCarVectorEnv` is registered: a copy of
#: ``MountainCar-v0`` (same single env, same time limit) with a ``vector_entry_point``.
MOUNTAIN_CAR_ID = "tabular_sb3/MountainCar-v0"
#: Gymnasium ids whose vector version lives under another id.
VECTOR_IDS = {"MountainCar-v0": MOUNTAIN_CAR_ID}

#: The keywords of ``gymnasium.register`` for each of the package's env ids.
ENV_SPECS: tuple[dict[str, Any], ...] = (
    # Gymnasium's own MountainCar-v0 is left alone: a vector entry point there would change what
    # gym.make_vec("MountainCar-v0") builds for every program that imports this package.
    {
        "id": MOUNTAIN_CAR_ID,
        "entry_point": "gymnasium.envs.classic_control.mountain_car:MountainCarEnv",
        "vector_entry_point": "tabular_sb3.envs.mountain_car:MountainCarVectorEnv",
        "max_episode_steps": 200,
        "reward_threshold": -110.0,
    },
    # Sutton & Barto's Example 6.7 (examples/maximization_bias.py).
    {"id": MAXIMIZATION_BIAS_ID, "entry_point": "tabular_sb3.envs.maximization_bias:MaximizationBiasEnv"},
    # Sutton & Barto's Example 8.1 (examples/dyna_maze.py); no time limit, as in the book.
    {"id": DYNA_MAZE_ID, "entry_point": "tabular_sb3.envs.dyna_maze:DynaMazeEnv"},
)


def register_envs() -> None:
    """Register every id of :data:`ENV_SPECS` that is not registered yet (``import tabular_sb3`` calls it).

    Ids already in Gymnasium's registry are left as they are, so importing the package again, or
    after a program registered an id of its own under the same name, changes nothing.
    """
    for spec in ENV_SPECS:
        if spec["id"] not in gym.registry:
            gym.register(**spec)
