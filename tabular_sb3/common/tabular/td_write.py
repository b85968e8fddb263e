"""The one-step TD write of the SB3 path: an entry moves towards the target its algorithm computed.

A state is the list of its active rows of the table: one row on a grid (a grid is one tiling),
one row per tiling under tile coding, where ``Q(s, a)`` is the sum of the active rows' entries and
each active entry moves by its step size over ``n_tilings`` times the TD error. The write knows no
algorithm: it is given the target (:mod:`~tabular_sb3.common.tabular.rule`). Every change goes to the
numpy table at once, so ``q_table`` is exact whenever user code looks at it; the Python-list copies
of the rows it reads from (:class:`RowCache`) live for one ``learn`` call.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from tabular_sb3.common.schedules import PerVisitStepSize

__all__ = ["LOSS_BLOCK", "RowCache", "StepWrite", "TDStats", "huber_loss_sum", "round_to_float32"]

# TD errors wait in a list until this many, then their Huber losses are summed in numpy.
LOSS_BLOCK = 4_096


def huber_loss_sum(delta: np.ndarray) -> float:
    """The sum of the Huber losses (threshold 1) of TD errors: DQN's loss, as a function of them.

    :param delta: the TD errors
    """
    magnitude = np.abs(delta)
    clipped = np.minimum(magnitude, 1.0)
    # Huber(d) = m * (|d| - m / 2) with m = min(|d|, 1). Not np.dot: BLAS may start threads.
    magnitude -= 0.5 * clipped
    magnitude *= clipped
    with np.errstate(over="ignore"):  # a sum past the float range is logged as inf, not warned of
        return float(magnitude.sum())


# The smallest magnitude that float32 rounds to infinity: halfway between its largest and 2**128.
_FLOAT32_OVERFLOW = 2.0**128 - 2.0**103


def round_to_float32(value: float) -> float:
    """``value`` as a float32 table stores it (infinite past float32's range, without numpy's
    overflow warning: the write refuses a non-finite value with its own error)."""
    if abs(value) >= _FLOAT32_OVERFLOW:  # False for NaN, which stays NaN
        return math.copysign(math.inf, value)
    return float(np.float32(value))


class TDStats:
    """The Huber loss of the TD errors since the last log dump (DQN's ``train/loss``).

    The SB3 path's writes append single TD errors to :attr:`pending`, and the learn loop sums
    them a block of ``LOSS_BLOCK`` at a time (:meth:`flush`); :meth:`add_array` takes a batch.
    """

    __slots__ = ("count", "loss_sum", "pending", "rate_sum")

    def __init__(self) -> None:
        self.loss_sum = 0.0
        self.count = 0
        self.pending: list[float] = []
        #: The per-visit step sizes applied since the model last logged them (one entry each).
        self.rate_sum = 0.0

    def add_array(self, delta: np.ndarray, count: int) -> None:
        """Record ``count`` TD errors given as ``delta`` (zeros in it count as no loss)."""
        self.loss_sum += huber_loss_sum(delta)
        self.count += count

    def flush(self) -> None:
        """Sum the pending TD errors' losses."""
        if self.pending:
            self.add_array(np.array(self.pending), len(self.pending))
            self.pending.clear()

    def mean_loss(self, exact: bool = True) -> float | None:
        """The mean loss since the last :meth:`reset` (None without any TD error).

        :param exact: include the pending TD errors; otherwise only the blocks already summed
        """
        if exact or not self.count:
            self.flush()
        return self.loss_sum / self.count if self.count else None

    def reset(self) -> None:
        self.loss_sum = 0.0
        self.count = 0
        self.pending.clear()


class RowCache(dict):
    """Python-list copies of table rows, made on first use.

    The learn loop reads short rows far faster from Python lists than from numpy. The cache is
    only valid while every write goes through both it and the table, so it lives for one ``learn``.

    :param table_rows: a ``(rows, n_actions)`` array: a table or its visit counts
    """

    def __init__(self, table_rows: np.ndarray) -> None:
        super().__init__()
        self._table_rows = table_rows

    def __missing__(self, row: int) -> list:
        values: list = self._table_rows[row].tolist()
        self[row] = values
        return values


class StepWrite:
    """One-step TD writes into a table (and its visit counts), on the active rows of a state.

    Values are computed in float64 and stored rounded to the table's dtype, so a float32 table
    learns exactly what it holds. A write whose result is not finite raises ``FloatingPointError``
    before anything is written.

    :param q_rows: the ``(rows, n_actions)`` table, written in place
    :param visits: the visit counts of the same shape, incremented in place
    :param stats: where the TD errors are recorded for the loss log
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`write`
    :param counts: the visits' cache of another write on the same visits (tables sharing counts)
    :param one_row: whether every state is one row (no tile coding): its values are that row

    >>> table, visits = np.zeros((3, 2)), np.zeros((3, 2), dtype=np.int64)
    >>> StepWrite(table, visits, TDStats()).write(0, [1], 0, 1.0, 0.5, None)
    >>> table[1].tolist(), visits[1].tolist()
    ([0.5, 0.0], [1, 0])
    """

    def __init__(
        self,
        q_rows: np.ndarray,
        visits: np.ndarray,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        counts: RowCache | None = None,
        one_row: bool = False,
    ) -> None:
        self.q_rows = q_rows
        self.visits = visits
        self.rows = RowCache(q_rows)
        self.counts = RowCache(visits) if counts is None else counts
        self.stats = stats
        self.step_size = step_size
        self._flat = q_rows.reshape(-1)
        self._flat_visits = visits.reshape(-1)
        self._n_actions = q_rows.shape[1]
        self._rates = None if step_size is None else step_size.rates()
        self._rounding = None if q_rows.dtype == np.float64 else round_to_float32
        self._one_row = one_row
        #: ``values(rows)``: the action values of a state, as the explorer and the targets read them.
        self.values: Callable[[list[int]], list[float]] = self._row_values if one_row else self._summed_values

    def on(self, q_rows: np.ndarray) -> StepWrite:
        """A write of the same kind into another table of this shape, sharing the visit counts."""
        return StepWrite(q_rows, self.visits, self.stats, self.step_size, self.counts, self._one_row)

    def _row_values(self, rows: list[int]) -> list[float]:
        """A state's values when every state is one row: that row."""
        return self.rows[rows[0]]

    def _summed_values(self, rows: list[int]) -> list[float]:
        """A state's values: its row, or the sum of its active rows."""
        if len(rows) == 1:
            return self.rows[rows[0]]
        return [sum(column) for column in zip(*[self.rows[row] for row in rows], strict=True)]

    def put(self, row: int, action: int, value: float) -> None:
        """Set one entry, rounded to the table's dtype (a table derived from others, as Double Q's mean)."""
        self.rows[row][action] = self._flat[row * self._n_actions + action] = (
            value if self._rounding is None else self._rounding(value)
        )

    def write(
        self, env: int, rows: list[int], action: int, target: float, lr: float, next_rows: list[int] | None
    ) -> None:
        """Move the state's entries for ``action`` towards ``target``.

        :param env: the env the transition came from (traces keep one per env; unused here)
        :param rows: the state's active rows
        :param action: the action index
        :param target: the TD target
        :param lr: the step size (unused with per-visit step sizes)
        :param next_rows: the state reached (unused here)
        """
        if not self._one_row and len(rows) > 1:
            self._write_tilings(rows, action, target, lr)
            return
        row = rows[0]
        entry, counts = self.rows[row], self.counts[row]
        count = counts[action] + 1
        delta = target - entry[action]
        if self._rates is None:
            value = entry[action] + lr * delta
        else:
            rate = self._rates[count]
            self.stats.rate_sum += rate
            value = entry[action] + rate * delta
        if self._rounding is not None:
            value = self._rounding(value)
        if not math.isfinite(value):
            raise FloatingPointError(f"TD target={target}, TD error={delta}")
        cell = row * self._n_actions + action
        entry[action] = self._flat[cell] = value
        counts[action] = self._flat_visits[cell] = count
        self.stats.pending.append(delta)

    def _write_tilings(self, rows: list[int], action: int, target: float, lr: float) -> None:
        """The step split across the active rows (tilings), checked before any of them is written."""
        cache, counts_of = self.rows, self.counts
        delta = target - sum(cache[row][action] for row in rows)
        share = 1.0 / len(rows)
        new_values, new_counts = [], []
        for row in rows:
            count = counts_of[row][action] + 1
            if self._rates is None:
                value = cache[row][action] + lr * share * delta
            else:
                rate = self._rates[count]
                self.stats.rate_sum += rate
                value = cache[row][action] + rate * share * delta
            if self._rounding is not None:
                value = self._rounding(value)
            if not math.isfinite(value):
                raise FloatingPointError(f"TD target={target}, TD error={delta}")
            new_values.append(value)
            new_counts.append(count)
        for row, value, count in zip(rows, new_values, new_counts, strict=True):
            cell = row * self._n_actions + action
            cache[row][action] = self._flat[cell] = value
            counts_of[row][action] = self._flat_visits[cell] = count
        self.stats.pending.append(delta)

    def end_episode(self, env: int) -> None:
        """An episode of ``env`` ended (traces clear; nothing to do here)."""

    def state(self) -> np.ndarray | None:
        """What the write keeps across ``learn`` calls (traces; None here)."""
        return None
