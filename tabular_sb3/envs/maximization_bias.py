"""Sutton & Barto's maximization-bias MDP (Example 6.7) as a Gymnasium env, where Q-learning's
max over noisy estimates prefers the worse action (``docs/guide/which_algorithm.md`` shows it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tabular_sb3.common.checks import check_finite, check_range

__all__ = ["B_ACTIONS", "LEFT", "MAXIMIZATION_BIAS_ID", "RIGHT", "MaximizationBiasEnv", "optimal_left_share"]

#: The id the env is registered under (by ``import tabular_sb3``).
MAXIMIZATION_BIAS_ID = "tabular_sb3/MaximizationBias-v0"
#: A's two actions: "left" (to B) and "right" (the end).
LEFT, RIGHT = 0, 1
#: The number of B's actions (the book's "many"), and the size of the action space.
B_ACTIONS = 10

STATE_A, STATE_B, END = 0, 1, 2


def optimal_left_share(epsilon: float) -> float:
    """The share of episodes in which the optimal epsilon-greedy agent goes left from A: greedy
    "right", and "left" for half of the random actions, which are uniform over A's two.

    :param epsilon: the probability of a uniform random (valid) action
    :return: ``epsilon / 2``
    """
    return epsilon / 2


class MaximizationBiasEnv(gym.Env[Any, Any]):
    """The MDP of Sutton & Barto's Example 6.7: from A (observation 0) "left" (action 0) leads to
    B (observation 1) and "right" (action 1) ends the episode, both with reward 0; from B each of
    ten actions ends it with a reward drawn from N(-0.1, 1). The episode ends in observation 2.

    Gymnasium gives every state one action space, ``Discrete(10)``; **A has two valid actions, 0
    and 1, which** :meth:`action_masks` **tells** (sb3-contrib's convention, which the tabular
    algorithms read by themselves); A refuses the others. The step from A reports ``info["left"]``.

    :param mean: the mean of B's rewards (the book's -0.1)
    :param std: their standard deviation (the book's 1)

    >>> env = MaximizationBiasEnv()
    >>> env.reset(seed=0)[0], env.action_masks().astype(int).tolist()
    (0, [1, 1, 0, 0, 0, 0, 0, 0, 0, 0])
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, mean: float = -0.1, std: float = 1.0) -> None:
        self.mean = check_finite("mean", mean)
        self.std = check_range("std", std, 0.0)
        self.observation_space = spaces.Discrete(3)
        self.action_space = spaces.Discrete(B_ACTIONS)
        self._state = STATE_A

    def action_masks(self) -> np.ndarray:
        """The valid actions of the current state: 0 and 1 in A, all ten in B, none at the end."""
        mask = np.zeros(B_ACTIONS, dtype=np.bool_)
        if self._state == STATE_A:
            mask[[LEFT, RIGHT]] = True
        elif self._state == STATE_B:
            mask[:] = True
        return mask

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
        """Take an action: in A, 0 goes left to B and 1 right to the end; in B, each ends.

        :param action: 0 or 1 in A, an action in 0..9 in B
        :return: observation, reward, terminated, truncated (always False) and info (``"left"``
            at the step from A)
        :raises ValueError: for an action out of range or not valid in A (:meth:`action_masks`),
            or a step after the episode's end
        """
        if not self.action_space.contains(action):
            raise ValueError(f"action must be one of 0..{B_ACTIONS - 1}, got {action!r}")
        if self._state == END:
            raise ValueError("the episode has ended: call reset() first")
        if self._state == STATE_A:
            if int(action) not in (LEFT, RIGHT):
                raise ValueError(
                    f"action {int(action)} is not valid in A, whose actions are 0 (left) and 1 (right): "
                    "mask the others with action_masks() (the tabular algorithms do by themselves)"
                )
            left = int(action) == LEFT
            self._state = STATE_B if left else END
            return self._state, 0.0, not left, False, {"left": left}
        self._state = END
        reward = float(self.np_random.normal(self.mean, self.std))
        return END, reward, True, False, {}
