"""Envs for tests/test_compare.py and tests/test_compare_ray.py, importable by the worker processes
as ``compare_envs:<id>``."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
from gymnasium import spaces


class FlakyChain(gym.Env):
    """Five-step episodes on four states; ``reset(seed=1)`` fails, so seed 1's runs fail."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Discrete(4)
        self.action_space = spaces.Discrete(2)
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        if seed == 1:
            raise RuntimeError("FlakyChain fails with seed 1, on purpose")
        super().reset(seed=seed)
        self.steps = 0
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        self.steps += 1
        return min(self.steps, 3), float(action), False, self.steps == 5, {}


class FragileChain(FlakyChain):
    """A :class:`FlakyChain` whose ``reset(seed=2)`` kills its process: seed 2's runs crash their
    worker rather than raise."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        if seed == 2:
            os._exit(3)
        return super().reset(seed=seed, options=options)


gym.register("FlakyChain-v0", entry_point=FlakyChain)
gym.register("FragileChain-v0", entry_point=FragileChain)
