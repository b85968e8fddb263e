"""Epsilon-greedy action selection for the learn loop, with random draws taken in blocks."""

from __future__ import annotations

import numpy as np

from tabular_sb3.tabular_q.updates import RowCache

__all__ = ["EpsilonGreedy"]

# One numpy call per block instead of one per step. The unused rest of a block is saved with the
# model, so a resumed run draws exactly the numbers an uninterrupted one would.
DRAW_BLOCK = 4096


class EpsilonGreedy:
    """Choose one action per row: a uniform random action with probability epsilon, else greedy.

    Greedy ties are broken at random, or a zero-initialised table keeps choosing action 0 wherever
    it has learned nothing yet. Every decision uses one uniform draw, a random action or a tie one
    more, all from ``rng`` in blocks of ``DRAW_BLOCK``.

    :param cache: the row cache of the table
    :param n_actions: the number of actions
    :param rng: the model's generator
    :param pending: draws left over from a previous block, used first
    """

    def __init__(
        self, cache: RowCache, n_actions: int, rng: np.random.Generator, pending: list[float]
    ) -> None:
        self._cache = cache
        self._n_actions = n_actions
        self._rng = rng
        self._draws = pending
        self._position = 0

    def pending(self) -> list[float]:
        """The draws not used yet, to save with the model."""
        return self._draws[self._position :]

    def select(self, rows: list[int], epsilon: float) -> list[int]:
        """The action indices (from 0) for the given table rows.

        :param rows: one table row per env
        :param epsilon: the probability of a random action
        :return: one action index per row
        """
        cache, draws, position = self._cache, self._draws, self._position
        chosen = []
        for row in rows:
            if position >= len(draws) - 1:  # a decision needs up to two draws
                draws = self._draws = draws[position:] + self._rng.random(DRAW_BLOCK).tolist()
                position = 0
            if draws[position] < epsilon:
                # uniform in [0, 1) times n_actions floors to a uniform action index
                chosen.append(int(draws[position + 1] * self._n_actions))
                position += 2
                continue
            position += 1
            values = cache[row]
            best = max(values)
            if values.count(best) == 1:
                chosen.append(values.index(best))
            else:
                ties = [action for action, value in enumerate(values) if value == best]
                chosen.append(ties[int(draws[position] * len(ties))])
                position += 1
        self._position = position
        return chosen
