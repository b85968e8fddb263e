"""Epsilon-greedy action selection for the learn loop, with random draws taken in blocks."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["DRAW_BLOCK", "EpsilonGreedy"]

# One numpy call per block instead of one per step. The unused rest of a block is saved with the
# model, so a resumed run draws exactly the numbers an uninterrupted one would.
DRAW_BLOCK = 4096


class EpsilonGreedy:
    """Choose an action for a state: a uniform random action with probability epsilon, else greedy.

    Greedy ties are broken at random, or a zero-initialised table keeps choosing action 0 wherever
    it has learned nothing yet. Every decision uses one uniform draw, a random action or a tie one
    more, all from ``rng`` in blocks of ``DRAW_BLOCK``.

    :param values: ``values(state) -> list[float]``, the action values of a state
    :param n_actions: the number of actions
    :param rng: the model's generator
    :param pending: draws left over from a previous block, used first
    :param track_greedy: record in ``was_greedy`` whether the action just chosen was greedy
        (eligibility traces are cut after exploratory actions)
    """

    def __init__(
        self,
        values: Callable[[Any], list[float]],
        n_actions: int,
        rng: np.random.Generator,
        pending: list[float],
        track_greedy: bool = False,
    ) -> None:
        self._values = values
        self._n_actions = n_actions
        self._rng = rng
        self._draws = pending
        self._position = 0
        self._track_greedy = track_greedy
        self.was_greedy = True

    def pending(self) -> list[float]:
        """The draws not used yet, to save with the model."""
        return self._draws[self._position :]

    def choose(self, state: Any, epsilon: float) -> int:
        """The action index (from 0) for one state; with ``track_greedy``, ``was_greedy`` says
        whether it was a greedy one.

        :param state: a table row, or the active rows under tile coding
        :param epsilon: the probability of a random action
        :return: the action index
        """
        draws, position = self._draws, self._position
        if position >= len(draws) - 1:  # a decision needs up to two draws
            draws = self._draws = draws[position:] + self._rng.random(DRAW_BLOCK).tolist()
            position = 0
        if draws[position] < epsilon:
            # uniform in [0, 1) times n_actions floors to a uniform action index
            action = int(draws[position + 1] * self._n_actions)
            self._position = position + 2
            if self._track_greedy:
                values = self._values(state)
                self.was_greedy = values[action] == max(values)
            return action
        values = self._values(state)
        best = max(values)
        self.was_greedy = True
        if values.count(best) == 1:
            self._position = position + 1
            return values.index(best)
        ties = [action for action, value in enumerate(values) if value == best]
        self._position = position + 2
        return ties[int(draws[position + 1] * len(ties))]
