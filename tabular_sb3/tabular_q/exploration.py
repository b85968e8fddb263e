"""Epsilon-greedy action selection for the learn loop, with random draws taken in blocks."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

__all__ = ["DRAW_BLOCK", "EpsilonGreedy", "current_epsilon", "expected_value"]

# One numpy call per block instead of one per step. The unused rest of a block is saved with the
# model, so a resumed run draws exactly the numbers an uninterrupted one would.
DRAW_BLOCK = 4096


class EpsilonGreedy:
    """Choose an action for a state: a uniform random action with probability epsilon, else greedy.

    The package's one explorer, used by ``learn`` and by ``predict(deterministic=False)``. Greedy
    ties are broken at random, or a zero-initialised table keeps choosing action 0 wherever it has
    learned nothing yet. Every decision uses one uniform draw, a random action or a tie one more,
    all from ``rng`` in blocks of ``DRAW_BLOCK``.

    :param n_actions: the number of actions
    :param rng: the model's generator
    :param pending: draws left over from a previous block, used first

    >>> import numpy as np
    >>> explorer = EpsilonGreedy(2, np.random.default_rng(0), [])
    >>> explorer.choose([3], 0.0, lambda rows: [0.0, 1.0]), explorer.was_greedy
    (1, True)
    """

    def __init__(self, n_actions: int, rng: np.random.Generator, pending: list[float]) -> None:
        self._n_actions = n_actions
        self._rng = rng
        self._draws = pending
        self._position = 0
        #: Whether :attr:`was_greedy` is kept up to date after a random action (it costs a
        #: look at the state's values, which a rule that never reads it can skip).
        self.track_greedy = True
        #: Whether the action just chosen was a greedy one (eligibility traces are cut after
        #: exploratory actions).
        self.was_greedy = True

    def pending(self) -> list[float]:
        """The draws not used yet, to save with the model."""
        return self._draws[self._position :]

    def draw(self) -> float:
        """One uniform draw in [0, 1) from the same stream (Double Q-learning's pick of a table)."""
        position = self._position
        try:  # free unless it raises, once a block
            value = self._draws[position]
        except IndexError:
            self._draws = self._rng.random(DRAW_BLOCK).tolist()
            position, value = 0, self._draws[0]
        self._position = position + 1
        return value

    def choose(self, state: Any, epsilon: float, values_of: Callable[[Any], list[float]]) -> int:
        """The action index (from 0) for one state; :attr:`was_greedy` tells whether it was greedy
        (after a random action, only with :attr:`track_greedy`).

        :param state: the state's active rows of the table
        :param epsilon: the probability of a random action
        :param values_of: ``values_of(state) -> list[float]``, the state's action values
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
            if self.track_greedy:  # only then are the values needed for a random action
                values = values_of(state)
                self.was_greedy = values[action] == max(values)
            return action
        values = values_of(state)
        best = max(values)
        self.was_greedy = True
        if values.count(best) == 1:
            self._position = position + 1
            return values.index(best)
        ties = [index for index, value in enumerate(values) if value == best]
        self._position = position + 2
        return ties[int(draws[position + 1] * len(ties))]

    def choose_all(
        self, states: list[Any], epsilon: float, values_of: Callable[[Any], list[float]]
    ) -> tuple[list[int], list[bool]]:
        """:meth:`choose` for each state in turn, and whether each choice was greedy.

        :param states: one state per env, each its active rows of the table
        :param epsilon: the probability of a random action
        :param values_of: ``values_of(state) -> list[float]``, a state's action values
        :return: the action indices (from 0) and their ``was_greedy`` flags
        """
        actions, greedy = [], []
        for state in states:
            actions.append(self.choose(state, epsilon, values_of))
            greedy.append(self.was_greedy)
        return actions, greedy


def current_epsilon(model: Any) -> Callable[[], float]:
    """``model.exploration_rate`` as it is at each call: what a rule whose target depends on the
    explorer's epsilon reads. A ``partial`` of ``getattr`` makes no Python call frame, as a lambda would.

    :param model: the model whose loop sets ``exploration_rate``
    """
    return partial(getattr, model, "exploration_rate")


def expected_value(values: list[float], epsilon: float) -> float:
    """The value of a state under the epsilon-greedy policy :class:`EpsilonGreedy` follows.

    A random action has probability ``epsilon / n``; the greedy ones share ``1 - epsilon``, and
    all of them have the best value, so ties need no counting.

    :param values: the state's action values
    :param epsilon: the probability of a random action
    """
    return (1.0 - epsilon) * max(values) + epsilon * (sum(values) / len(values))
