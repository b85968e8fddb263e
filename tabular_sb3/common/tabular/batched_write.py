"""The vector path's TD write: a batch of transitions in a few numpy calls (or one numba kernel).

**The duplicate rule.** Several envs can take the same action in the same state in one batch.
Applying ``lr * TD error`` once per env would move that entry by up to ``n_envs`` times the step
size, and diverges. Instead every TD error of a batch is computed from the table as it was before
the batch, and each distinct entry moves once, by the step size times the **mean** of its TD
errors: ``Q(s, a) += lr * mean_i(target_i - Q(s, a))``. Its visit count grows by the number of envs
that took it. With a :class:`~tabular_sb3.common.schedules.PerVisitStepSize` the step size is that
of the entry's next visit, ``initial / (n + 1) ** power``, ``n`` counting its visits before the
batch. The write knows no algorithm: the targets come from the algorithm's ``batched_target``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tabular_sb3.common import kernels
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tabular.td_write import TDStats

__all__ = ["BatchedWrite", "row_max"]

# Up to this many table entries, a batch is learned with a few operations on the whole table;
# above it, by sorting the batch's entries, whose cost does not grow with the table.
_DENSE_CELLS = 4_096
# TD errors are buffered for this many vector steps before their Huber losses are added up.
_LOSS_BLOCK_STEPS = 64


def row_max(values: np.ndarray) -> np.ndarray:
    """The maximum of each row of a ``(batch, n_actions)`` array, as a new array.

    numpy's ``max(axis=1)`` costs several times more than a few column-wise ``maximum`` calls when
    the rows are this short.

    :param values: the action values, one row per state
    """
    n_actions = values.shape[1]
    if n_actions == 1 or n_actions > 8:
        return values.max(axis=1)
    best = np.maximum(values[:, 0], values[:, 1])
    for action in range(2, n_actions):
        np.maximum(best, values[:, action], out=best)
    return best


class BatchedWrite:
    """Batched TD writes into one table, or into tables stacked on top of each other that share
    the visit counts (Double Q's two).

    Values are computed in float64 and stored in the table's dtype. A non-finite result raises
    ``ValueError`` before anything is written. The Huber losses of the TD errors go to ``stats``
    in blocks: :meth:`flush_losses` adds the buffered ones.

    :param tables: the ``(rows, n_actions)`` table, or ``(k, rows, n_actions)`` stacked tables
    :param visits: the ``(rows, n_actions)`` visit counts, incremented in place
    :param stats: where the Huber losses are added up (DQN's ``train/loss``)
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`write`
    :param n_envs: the largest batch (sizes the loss buffer)
    :param compiled: use :func:`~tabular_sb3.common.kernels.td_write` (default: when numba is
        installed; never with per-visit step sizes)
    :param names: the stacked tables' names, for the messages
    """

    def __init__(
        self,
        tables: np.ndarray,
        visits: np.ndarray,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        n_envs: int = 1,
        compiled: bool | None = None,
        names: tuple[str, ...] = ("q_table",),
    ) -> None:
        self.tables = tables
        self._names = names
        self.visits = visits
        self.stats = stats
        self.step_size = step_size
        self._flat = tables.reshape(-1)
        self._flat_visits = visits.reshape(-1)
        self._n_visits = self._flat_visits.size
        self._n_cells = self._flat.size
        self._shared = self._n_cells > self._n_visits  # stacked tables share the counts
        self._n_envs = n_envs
        # A small table is updated whole (a few operations on all its entries cost less than
        # gathering and scattering the batch's); a large one, or per-visit step sizes, per entry.
        self._dense = step_size is None and not self._shared and self._n_cells <= _DENSE_CELLS
        self._scratch = np.empty(self._n_cells if self._dense else 0, dtype=np.float64)
        self._losses = np.empty(max(_LOSS_BLOCK_STEPS * n_envs, 1), dtype=np.float64)
        self._n_losses = 0
        self._loss_count = 0
        self.compiled = (kernels.AVAILABLE if compiled is None else compiled) and step_size is None
        if self.compiled:
            self._sums = np.zeros(self._n_cells, dtype=np.float64)
            self._counts = np.zeros(self._n_cells, dtype=np.int64)
            self._all_real = np.ones(n_envs, dtype=np.bool_)

    def on(self, tables: np.ndarray, names: tuple[str, ...]) -> BatchedWrite:
        """A write of the same kind into other (stacked) tables, sharing the visit counts.

        :param tables: the ``(k, rows, n_actions)`` tables
        :param names: their names, for the messages
        """
        arguments = (self.visits, self.stats, self.step_size, self._n_envs, self.compiled, names)
        return BatchedWrite(tables, *arguments)

    def write(
        self,
        cells: np.ndarray,
        targets: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        lr: float,
        real: np.ndarray | None = None,
        n_real: int | None = None,
    ) -> None:
        """Move each taken entry towards the mean of its targets.

        :param cells: the flat entries taken (``row * n_actions + action``, plus ``k * rows *
            n_actions`` for the ``k``-th stacked table)
        :param targets: their TD targets (float64; written in place)
        :param rewards: their rewards: the target of a terminated transition
        :param terminated: which transitions ended in a terminal state
        :param lr: the step size (ignored with per-visit step sizes)
        :param real: which of them are transitions (the others are left out), or None for all
        :param n_real: how many are (default: counted from ``real``)
        :raises ValueError: if a written value would be NaN or infinite
        """
        if len(cells) == 0:
            return
        if n_real is None:
            n_real = len(cells) if real is None else int(np.count_nonzero(real))
        if self.compiled:
            self._write_compiled(cells, targets, rewards, terminated, lr, real, n_real)
            return
        if np.count_nonzero(terminated):
            np.copyto(targets, rewards, where=terminated)
        delta = targets
        delta -= self._flat.take(cells)  # float64 even for a float32 table
        if self._dense:
            self._write_table(cells, delta, lr, real, rewards)
            self._add_losses(delta, real, n_real)
        else:
            if real is not None:
                cells, delta, rewards = cells[real], delta[real], rewards[real]
            self._write_entries(cells, delta, lr, rewards)
            self._add_losses(delta, None, n_real)

    def _write_compiled(
        self,
        cells: np.ndarray,
        targets: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        lr: float,
        real: np.ndarray | None,
        n_real: int,
    ) -> None:
        delta = self._loss_block(len(cells))  # the kernel writes the TD errors into the loss buffer
        mask = self._all_real[: len(cells)] if real is None else real
        arguments = (self._flat, self._flat_visits, self._n_visits, cells, targets, rewards, terminated, mask)
        bad = kernels.td_write(*arguments, lr, self._sums, self._counts, delta)
        if bad >= 0:
            raise self._refusal(cells, bad, delta, rewards)
        self._n_losses += len(cells)
        self._loss_count += n_real

    def _write_table(
        self, cells: np.ndarray, delta: np.ndarray, lr: float, real: np.ndarray | None, rewards: np.ndarray
    ) -> None:
        """The dense rule: per-entry sums and counts over the whole table, then one add."""
        n_cells = self._n_cells
        # Non-transitions are counted in an extra bin past the table's end, which is dropped.
        binned = cells if real is None else np.where(real, cells, n_cells)
        sums: np.ndarray = np.bincount(binned, weights=delta, minlength=n_cells + 1)[:n_cells]
        counts = np.bincount(binned, minlength=n_cells + 1)[:n_cells]
        sums /= np.maximum(counts, 1)  # entries nobody took have a sum of 0
        sums *= lr
        candidate = np.add(self._flat, sums, out=self._scratch)
        if not math.isfinite(float(candidate.sum())):
            self._refuse(cells, candidate.take(cells), delta, rewards)
        self._flat[...] = candidate
        self._flat_visits += counts

    def _write_entries(self, cells: np.ndarray, delta: np.ndarray, lr: float, rewards: np.ndarray) -> None:
        """The sparse rule: group the batch's entries by sorting them, then write each one."""
        if len(cells) == 0:
            return
        order = np.argsort(cells, kind="stable")
        ordered = cells[order]
        starts = np.empty(len(cells), dtype=np.bool_)
        starts[0] = True
        np.not_equal(ordered[1:], ordered[:-1], out=starts[1:])
        group = np.empty(len(cells), dtype=np.intp)
        group[order] = np.cumsum(starts) - 1
        # Like the dense rule, this sums each entry's TD errors in batch order: the same means.
        sums = np.bincount(group, weights=delta)
        counts = np.bincount(group)
        mean = sums.take(group) / counts.take(group)
        rate: Any = lr
        if self.step_size is not None:
            rate = self.step_size.at_array(self._flat_visits.take(cells % self._n_visits) + 1)
            self.stats.rate_sum += float(rate.sum())
        mean *= rate
        new_values = np.add(mean, self._flat.take(cells), dtype=np.float64)
        if not math.isfinite(float(new_values.sum())):
            self._refuse(cells, new_values, delta, rewards)
        self._flat[cells] = new_values  # duplicates write the same value
        entries = ordered[starts]
        if self._shared:  # two stacked entries of one pair may both move in a batch: unbuffered adds
            np.add.at(self._flat_visits, entries % self._n_visits, counts)
        else:
            self._flat_visits[entries] += counts

    def _refuse(
        self, cells: np.ndarray, new_values: np.ndarray, delta: np.ndarray, rewards: np.ndarray
    ) -> None:
        bad = np.flatnonzero(~np.isfinite(new_values))
        if len(bad):  # else a finite table whose sum overflowed
            raise self._refusal(cells, int(bad[0]), delta, rewards)

    def _refusal(self, cells: np.ndarray, first: int, delta: np.ndarray, rewards: np.ndarray) -> ValueError:
        """The error for a batch whose transition ``first`` would make a table non-finite."""
        table, entry = divmod(int(cells[first]), self._n_visits)
        return ValueError(
            f"non-finite TD update of {self._names[table]} entry {entry}: reward={float(rewards[first])}, "
            f"TD error={float(delta[first])}; "
            + ("the tables were left as they were" if self._shared else "the table was left as it was")
            + " before this batch"
        )

    def _loss_block(self, n: int) -> np.ndarray:
        """The next ``n`` free places of the loss buffer (flushed first if it is full)."""
        if self._n_losses + n > len(self._losses):
            self.flush_losses()
            if n > len(self._losses):
                self._losses = np.empty(n, dtype=np.float64)
        return self._losses[self._n_losses : self._n_losses + n]

    def _add_losses(self, delta: np.ndarray, real: np.ndarray | None, n_real: int) -> None:
        """Buffer the TD errors of ``n_real`` transitions (a left-out one is stored as 0: no loss)."""
        n = len(delta)
        block = self._loss_block(n)
        if real is None:
            block[...] = delta
        else:
            np.multiply(delta, real, out=block)
        self._n_losses += n
        self._loss_count += n_real

    def flush_losses(self) -> None:
        """Add the Huber losses of the buffered TD errors to ``stats`` (left-out ones are zeros)."""
        if self._loss_count:
            self.stats.add_array(self._losses[: self._n_losses], self._loss_count)
        self._n_losses = 0
        self._loss_count = 0
