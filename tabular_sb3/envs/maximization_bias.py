"""Sutton & Barto's maximization-bias MDP (Example 6.7) as a Gymnasium env, where Q-learning's
max over noisy estimates prefers the worse action (``docs/guide/which_algorithm.md`` shows it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium import spaces

from tabular_sb3.common.checks import check_finite, check_range

__all__ = ["LEFT_ACTIONS", "MAXIMIZATION_BIAS_ID", "MaximizationBiasEnv", "optimal_left_share"]

#: The id the env is registered under (by ``import tabular_sb3``).
MAXIMIZATION_BIAS_ID = "tabular_sb3/MaximizationBias-v0"
#: The actions that mean "left" in state A; the others mean "right".
LEFT_ACTIONS = range(5)

STATE_A, STATE_B, END = 0, 1, 2


def optimal_left_share(epsilon: float) -> float:
    """The share of episodes in which the optimal epsilon-greedy agent goes left from A.

    :param epsilon: the probability of a uniform random action
    :return: ``epsilon * 5 / 10``
    """
    return epsilon * len(LEFT_ACTIONS) / 10


class MaximizationBiasEnv(gym.Env[Any, Any]):
    """The MDP of Sutton & Barto's Example 6.7: from A (observation 0) "left" leads to B
    (observation 1), "right" ends the episode; from B every action ends it with a normal reward.
    Every state has ten actions (Gymnasium's one action space): **in A, 0-4 mean "left" and 5-9
    "right"**, so a uniform random action is "left" with probability 5/10, as in the book. The
    episode ends in observation 2; the step from A reports ``info["left"]``.

    :param mean: the mean of B's rewards (the book's -0.1)
    :param std: their standard deviation (the book's 1)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, mean: float = -0.1, std: float = 1.0) -> None:
        self.mean = check_finite("mean", mean)
        self.std = check_range("std", std, 0.0)
        self.observation_space = spaces.Discrete(3)
        self.action_space = spaces.Discrete(10)
        self._state = STATE_A

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict]:
        """Start an episode in A.

        :param seed: seeds the reward draws of B (None: keep the current generator)
        :param options: unused
        :return: observation 0 (A) and an empty info
        """
        super().reset(seed=seed)
        self._state = STATE_A
        return STATE_A, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Take an action: in A, 0-4 go left to B and 5-9 go right and end; in B, each ends.

        :param action: an action in 0..9
        :return: observation, reward, terminated, truncated (always False) and info (``"left"``
            at the step from A)
        :raises ValueError: for an action out of range, or a step after the episode's end
        """
        if not self.action_space.contains(action):
            raise ValueError(f"action must be one of 0..9, got {action!r}")
        if self._state == END:
            raise ValueError("the episode has ended: call reset() first")
        if self._state == STATE_A:
            left = int(action) in LEFT_ACTIONS
            self._state = STATE_B if left else END
            return self._state, 0.0, not left, False, {"left": left}
        self._state = END
        reward = float(self.np_random.normal(self.mean, self.std))
        return END, reward, True, False, {}
