"""The TD update rules that ``TabularQ.learn`` applies to each transition.

This is the seam between the learn loop (env steps, callbacks, logging) and the table. The loop
calls ``update(s, a, r, s_next, lr)`` once per transition; ``s_next`` is None when the episode
terminated (no bootstrap). The rule reads rows through a :class:`RowCache` and writes every change
through to the numpy table at once, so ``q_table`` is exact whenever user code can look at it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["RowCache", "TDStats", "UpdateFn", "q_learning_update"]

#: ``update(state_row, action, reward, next_row_or_None, learning_rate) -> td_error``
UpdateFn = Callable[[int, int, float, "int | None", float], float]


class TDStats:
    """The Huber loss of the TD errors since the last log dump (DQN logs its Huber loss as
    ``train/loss``; a table has no loss to minimise, so this is the same function of the TD error)."""

    __slots__ = ("count", "loss_sum")

    def __init__(self) -> None:
        self.loss_sum = 0.0
        self.count = 0

    def mean_loss(self) -> float:
        return self.loss_sum / self.count

    def reset(self) -> None:
        self.loss_sum = 0.0
        self.count = 0


class RowCache(dict):
    """Python-list copies of table rows, made on first use.

    Reading a 3-element Python list costs a tenth of reading a numpy row, so the learn loop reads
    rows from here. It is only valid while every write goes through both the cache and the table,
    which is why it lives for one ``learn`` call.

    :param q_rows: the ``(n_states, n_actions)`` table
    """

    def __init__(self, q_rows: np.ndarray) -> None:
        super().__init__()
        self._q_rows = q_rows

    def __missing__(self, row: int) -> list[float]:
        values: list[float] = self._q_rows[row].tolist()
        self[row] = values
        return values


def q_learning_update(
    q_rows: np.ndarray, visits: np.ndarray, cache: RowCache, gamma: float, stats: TDStats
) -> UpdateFn:
    """One-step Q-learning, ``Q(s, a) += lr * (r + gamma * max_a' Q(s', a') - Q(s, a))``.

    Values are computed in float64 and stored rounded to the table's dtype, and the cache keeps the
    stored value, so a float32 table learns exactly what it holds.

    :param q_rows: the ``(n_states, n_actions)`` table, written in place
    :param visits: the visit counts of the same shape, incremented in place
    :param cache: the row cache of ``q_rows``
    :param gamma: the discount factor
    :param stats: where the Huber loss of each TD error is added up
    :return: the update function
    """
    n_actions = q_rows.shape[1]
    flat_q = q_rows.reshape(-1)
    flat_visits = visits.reshape(-1)
    store: Callable[[float], float] = float if q_rows.dtype == np.float64 else _round_to_float32
    isfinite = math.isfinite

    def update(row: int, action: int, reward: float, next_row: int | None, lr: float) -> float:
        values = cache[row]
        target = reward if next_row is None else reward + gamma * max(cache[next_row])
        delta = target - values[action]
        new_value = store(values[action] + lr * delta)
        if not isfinite(new_value):
            raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
        values[action] = new_value
        cell = row * n_actions + action
        flat_q[cell] = new_value
        flat_visits[cell] += 1
        magnitude = abs(delta)
        stats.loss_sum += 0.5 * delta * delta if magnitude < 1.0 else magnitude - 0.5
        stats.count += 1
        return delta

    return update


def _round_to_float32(value: float) -> float:
    return float(np.float32(value))
