"""What every update rule of the family shares: the loss record of the TD errors (DQN's
``train/loss``), the row caches the rules read, and float32 rounding."""

from __future__ import annotations

import numpy as np

__all__ = ["LOSS_BLOCK", "RowCache", "TDStats", "huber_loss_sum", "round_to_float32"]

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
    return float(magnitude.sum())


class TDStats:
    """The Huber loss of the TD errors since the last log dump (DQN's ``train/loss``).

    ``pending`` takes single TD errors (a list append is the cheapest per-update record);
    :meth:`add_array` takes a batch.
    """

    __slots__ = ("count", "loss_sum", "pending", "rate_sum")

    def __init__(self) -> None:
        self.loss_sum = 0.0
        self.count = 0
        self.pending: list[float] = []
        #: The per-visit step sizes applied since the model last logged them (one entry each).
        self.rate_sum = 0.0

    def add(self, delta: float) -> None:
        """Record one TD error."""
        self.pending.append(delta)
        if len(self.pending) >= LOSS_BLOCK:
            self.flush()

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

        :param exact: include the pending TD errors; otherwise only the blocks already summed (if
            any), which costs nothing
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

    :param table_rows: a ``(rows, n_actions)`` array: the table or its visit counts
    """

    def __init__(self, table_rows: np.ndarray) -> None:
        super().__init__()
        self._table_rows = table_rows

    def __missing__(self, row: int) -> list:
        values: list = self._table_rows[row].tolist()
        self[row] = values
        return values


def round_to_float32(value: float) -> float:
    return float(np.float32(value))
