"""The one explorer: epsilon-greedy actions, and the value of a state under its policy.

Two forms of one policy, each with the random-draw convention its path has always had (the
golden tables depend on both): :class:`EpsilonGreedy` decides one state at a time from draws taken
in blocks (the SB3 path and ``predict``), :class:`BatchedEpsilonGreedy` a batch at a time (the
vector path). :func:`expected_value` and :func:`expected_values` value a state under that policy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common import kernels

__all__ = ["DRAW_BLOCK", "BatchedEpsilonGreedy", "EpsilonGreedy", "expected_value", "expected_values"]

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
        ties = values.count(best)
        action = values.index(best)
        if ties == 1:
            self._position = position + 1
            return action
        self._position = position + 2
        # the tied actions in order, one of them uniformly: skip to the n-th best
        for _ in range(int(draws[position + 1] * ties)):
            action = values.index(best, action + 1)
        return action

    def choose_valid(
        self, state: Any, epsilon: float, values_of: Callable[[Any], list[float]], valid: list[int]
    ) -> int:
        """:meth:`choose` among the valid actions only: a random action is uniform over ``valid``,
        the greedy one (ties at random) the best of them. The same draws as :meth:`choose`, so
        with every action valid it chooses as :meth:`choose` does.

        :param state: the state's active rows of the table
        :param epsilon: the probability of a random action
        :param values_of: ``values_of(state) -> list[float]``, the state's action values
        :param valid: the valid action indices, in order (not empty)
        :return: the action index
        """
        draws, position = self._draws, self._position
        if position >= len(draws) - 1:
            draws = self._draws = draws[position:] + self._rng.random(DRAW_BLOCK).tolist()
            position = 0
        values = values_of(state)
        best = max([values[action] for action in valid])
        if draws[position] < epsilon:
            action = valid[int(draws[position + 1] * len(valid))]
            self._position = position + 2
            self.was_greedy = values[action] == best
            return action
        self.was_greedy = True
        ties = [action for action in valid if values[action] == best]
        if len(ties) == 1:
            self._position = position + 1
            return ties[0]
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


def expected_value(values: list[float], epsilon: float) -> float:
    """The value of a state under the epsilon-greedy policy :class:`EpsilonGreedy` follows.

    A random action has probability ``epsilon / n``; the greedy ones share ``1 - epsilon``, and
    all of them have the best value, so ties need no counting.

    :param values: the state's action values
    :param epsilon: the probability of a random action
    """
    return (1.0 - epsilon) * max(values) + epsilon * (sum(values) / len(values))


def expected_values(values: np.ndarray, epsilon: float) -> np.ndarray:
    """Each row's value under the epsilon-greedy policy, ``(1 - epsilon) * max + epsilon * mean``,
    as a new float64 array (ties need no counting: the greedy ones share ``1 - epsilon`` and all
    have the best value). The sum runs over the actions in order, as
    :func:`expected_value` adds them, so the two agree bit for bit.

    :param values: the ``(batch, n_actions)`` action values
    :param epsilon: the probability of a random action
    """
    values = np.asarray(values, dtype=np.float64)
    best = values.max(axis=1)
    total = values[:, 0].copy()
    for action in range(1, values.shape[1]):
        total += values[:, action]
    total /= values.shape[1]
    total *= epsilon
    best *= 1.0 - epsilon
    best += total
    return best


# No exploration draws, when epsilon is 0.
_NO_DRAWS = np.zeros(0, dtype=np.float64)


class BatchedEpsilonGreedy:
    """Epsilon-greedy actions for a batch of states, ties broken at random, from ``rng``.

    Each env first draws one uniform number ``u``: it explores when ``u < epsilon``, and then takes
    action ``floor(u / epsilon * n_actions)``, which given ``u < epsilon`` is uniform. The others
    act greedily; their ties (common in a zero-initialised table, rare later) take more draws: one
    per tied env with two actions, one per (env, action) of the batch with more.

    :param q_rows: the ``(n_states, n_actions)`` table
    :param rng: the model's generator
    :param n_envs: the batch size
    :param compiled: use :mod:`~tabular_sb3.common.kernels` (default: when numba is installed)
    """

    def __init__(
        self, q_rows: np.ndarray, rng: np.random.Generator, n_envs: int, compiled: bool | None = None
    ) -> None:
        self._q_rows = q_rows
        self._rng = rng
        self._n_actions = q_rows.shape[1]
        # Each row's first entry in the flattened batch of values (the numpy code, above 2 actions).
        self._offsets = np.arange(n_envs, dtype=np.intp) * self._n_actions
        self.compiled = kernels.AVAILABLE if compiled is None else compiled

    def select(self, rows: np.ndarray, epsilon: float) -> np.ndarray:
        """The action indices (from 0), one per row.

        :param rows: the rows of the table, one per env
        :param epsilon: the probability of a random action
        """
        return self.select_cells(rows, epsilon)[0]

    def select_cells(self, rows: np.ndarray, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`select`, and the table entries taken, ``rows * n_actions + actions``, computed
        at once (the env may write its next observations into the array ``rows`` views).

        :param rows: the rows of the table, one per env
        :param epsilon: the probability of a random action
        :return: the action indices and the flat table entries
        """
        # One uniform u per env, scaled to v = u * n_actions / epsilon: the env explores when
        # v < n_actions (u < epsilon, up to a rounding of v), and then takes action floor(v).
        draws, scale = _NO_DRAWS, 0.0
        if epsilon > 0.0:
            draws, scale = self._rng.random(len(rows)), self._n_actions / epsilon
        if self.compiled:
            return self._select_compiled(rows, draws, scale)
        chosen = self._select_numpy(rows, draws * scale)
        return chosen, rows * self._n_actions + chosen

    def select_cells_masked(
        self, rows: np.ndarray, epsilon: float, masks: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`select_cells` among each row's valid actions (numpy, with or without numba).

        One uniform ``u`` per env, as unmasked: it explores when ``u < epsilon`` and takes the
        ``floor(u / epsilon * n_valid)``-th valid action; greedy ties among the valid actions take
        one random key per (env, action) of the batch, as the unmasked numpy code above 2 actions.

        :param rows: the rows of the table, one per env
        :param epsilon: the probability of a random action
        :param masks: the ``(n_envs, n_actions)`` valid actions (each row with at least one)
        :return: the action indices and the flat table entries
        """
        values = np.where(masks, self._q_rows.take(rows, axis=0), -np.inf)
        greedy = values.argmax(axis=1)
        ties = values == values.max(axis=1, keepdims=True)
        tied = ties.sum(axis=1) > 1
        explore = None
        if epsilon > 0.0:
            draws = self._rng.random(len(rows))
            explore = draws < epsilon
            tied &= ~explore
        if tied.any():
            greedy = np.where(ties, self._rng.random(values.shape), -1.0).argmax(axis=1)
        if explore is not None and explore.any():
            n_valid = masks.sum(axis=1)
            rank = np.minimum((draws / epsilon * n_valid).astype(np.intp), n_valid - 1)
            picked = (np.cumsum(masks, axis=1) > rank[:, None]).argmax(axis=1)
            greedy = np.where(explore, picked, greedy)
        chosen = greedy.astype(np.intp, copy=False)
        return chosen, rows * self._n_actions + chosen

    def _select_numpy(self, rows: np.ndarray, scaled: np.ndarray) -> np.ndarray:
        n_actions, rng = self._n_actions, self._rng
        values = self._q_rows.take(rows, axis=0)
        explore = np.less(scaled, n_actions) if len(scaled) else None
        if n_actions == 2:
            # Two columns: one comparison each for the greedy action and the ties.
            first, second = values[:, 0], values[:, 1]
            greedy = np.greater(second, first, out=np.empty(len(rows), dtype=np.intp))
            ties = np.equal(second, first)
            if explore is not None:
                ties &= ~explore
            n_tied = np.count_nonzero(ties)
            if n_tied:
                greedy[ties] = rng.random(n_tied) < 0.5  # either action, with probability 1/2
        else:
            greedy = values.argmax(axis=1)  # the lowest index among ties
            best = values.reshape(-1).take(greedy + self._offsets)
            ties = values == best[:, None]
            tied = ties.sum(axis=1) > 1
            if explore is not None:
                tied &= ~explore
            if tied.any():
                # A random key per best action, and -1 for the others: the largest key is a
                # uniform choice among a row's best actions (the only one where there is no tie).
                greedy = np.where(ties, rng.random(values.shape), -1.0).argmax(axis=1)
        if explore is not None:
            np.copyto(greedy, scaled, where=explore, casting="unsafe")  # unsafe: floors
        return greedy

    def _select_compiled(
        self, rows: np.ndarray, draws: np.ndarray, scale: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`select_cells` through the kernels: the same draws, taken in the same order."""
        q_rows = self._q_rows
        chosen = np.empty(len(rows), dtype=np.intp)
        cells = np.empty(len(rows), dtype=np.int64)
        n_tied = kernels.epsilon_greedy(q_rows, rows, draws, scale, chosen, cells)
        if n_tied < 0:
            raise ValueError(f"a row of {rows} is out of range for a table of {len(q_rows)} rows")
        if n_tied:
            shape = (n_tied, 1) if self._n_actions == 2 else (len(rows), self._n_actions)
            kernels.break_ties(q_rows, rows, draws, scale, self._rng.random(shape), chosen, cells)
        return chosen, cells
