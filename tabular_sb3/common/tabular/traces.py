"""The TD write with replacing eligibility traces: Watkins's Q(lambda) and SARSA(lambda) write with it.

Each env keeps a dense trace per table entry. A write sets the taken entries' traces to 1, moves
every entry by its trace times the step size times the TD error, then decays the traces by
``gamma * lambda``; the algorithm decides when a trace is cut (:meth:`TraceWrite.cut`). A step
costs time in proportion to the table's size. With the ``fast`` extra the write runs as one
kernel (:func:`~tabular_sb3.common.trace_kernels.trace_update`), bit for bit the numpy code.
"""

from __future__ import annotations

import math

import numpy as np

from tabular_sb3.common import kernels, trace_kernels
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tabular.td_write import TDStats

__all__ = ["TraceWrite"]

# No next rows: the kernel leaves the next state's values alone.
_NO_ROWS = np.empty(0, dtype=np.int64)
_NO_RATES = np.empty(0)
# The kernel's sums equal numpy's pairwise sums up to this many active rows.
_KERNEL_ROWS = 128


class TraceWrite:
    """TD writes with replacing traces, one trace array per env.

    :param q_rows: the ``(rows, n_actions)`` table, written in place
    :param visits: the visit counts of the same shape, incremented in place
    :param stats: where the TD errors are recorded for the loss log
    :param gamma: the discount factor
    :param trace_lambda: lambda, in (0, 1]
    :param n_envs: the number of envs
    :param traces: traces saved by a previous ``learn`` call, shape ``(n_envs, q_rows.size)``
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`write`
    """

    def __init__(
        self,
        q_rows: np.ndarray,
        visits: np.ndarray,
        stats: TDStats,
        gamma: float,
        trace_lambda: float,
        n_envs: int,
        traces: np.ndarray | None = None,
        step_size: PerVisitStepSize | None = None,
    ) -> None:
        self.q_rows = q_rows
        self.stats = stats
        self._flat = q_rows.reshape(-1)
        self._flat_visits = visits.reshape(-1)
        self._n_actions = q_rows.shape[1]
        self._decay = gamma * trace_lambda
        self._step_size = step_size
        shape = (n_envs, self._flat.size)
        self._traces = np.zeros(shape) if traces is None or traces.shape != shape else traces.copy()
        self._trace_rows = list(self._traces)  # one view per env, made once
        # Per-visit step sizes of every entry, kept up to date for the entries that are visited.
        self._rates = None if step_size is None else step_size.at_array(self._flat_visits + 1)
        self._change = np.empty(self._flat.size)  # reused every step: no allocation per write
        self._values_out = self._change[: self._n_actions]  # where the kernels leave a state's values
        self._float64 = q_rows.dtype == np.float64
        # The kernel's floats (trace_kernels.trace_update says which), or None: the numpy code runs.
        self._floats: np.ndarray | None = None
        if kernels.AVAILABLE and self._float64:
            parts = (0.0,) * 4 if step_size is None else (step_size.initial, step_size.power)
            parts = parts if step_size is None else (*parts, step_size.floor, step_size.offset)
            self._floats = np.array([0.0, gamma, 0.0, self._decay, *parts, 0.0, 0.0, 0.0])
        self._kernel_rates = _NO_RATES if self._rates is None else self._rates
        # The last state whose values were read, and those values, until the table next changes:
        # the explorer and the next target ask for the same state.
        self._known: tuple[list[int] | None, list[float]] = (None, [])
        # The last two states given to the kernels, older first, with their rows as arrays: a
        # state is bootstrapped to (the target, the write), then written from, so each list is
        # converted once.
        self._arrays: tuple[list[int] | None, np.ndarray, list[int] | None, np.ndarray] = (None, _NO_ROWS) * 2

    def _array(self, rows: list[int]) -> np.ndarray:
        """``rows`` as the kernels take them: an int64 array, made once per state."""
        older, older_array, newer, newer_array = self._arrays
        if rows is newer:
            return newer_array
        if rows is older:
            return older_array
        array = np.array(rows, dtype=np.int64)
        self._arrays = (newer, newer_array, rows, array)
        return array

    def values(self, rows: list[int]) -> list[float]:
        """The action values of a state (the sum of its active rows), read from the table itself."""
        known_rows, known_values = self._known
        if rows is not known_rows:
            if self._floats is not None and len(rows) <= _KERNEL_ROWS:
                trace_kernels.row_values(self.q_rows, self._array(rows), self._change)
                known_values = self._values_out.tolist()
            else:
                known_values = self.q_rows[rows].sum(axis=0).tolist()
            self._known = (rows, known_values)
        return known_values

    def write(
        self, env: int, rows: list[int], action: int, target: float, lr: float, next_rows: list[int] | None
    ) -> None:
        """Move every entry towards ``target`` by its trace; the taken entries' traces become 1.

        :param env: the env the transition came from (its traces are used)
        :param rows: the state's active rows
        :param action: the action index
        :param target: the TD target
        :param lr: the step size (unused with per-visit step sizes)
        :param next_rows: the state reached, whose values the kernel reads after the write for the
            explorer's next choice (None: terminal)
        """
        self._known = (None, [])  # the table changes
        floats = self._floats
        if floats is not None and len(rows) <= _KERNEL_ROWS:
            floats[0], floats[2] = target, lr
            following = _NO_ROWS if next_rows is None else self._array(next_rows)
            args = (self._trace_rows[env], self._kernel_rates, self._flat_visits, self._array(rows), action)
            if trace_kernels.trace_update(self.q_rows, *args, following, floats, self._change):
                raise FloatingPointError(f"TD target={target}, TD error={float(floats[9])}")
            self.stats.pending.append(float(floats[9]))
            self.stats.rate_sum += floats[10]
            if next_rows is not None:  # the kernel summed the next state's rows after the write
                self._known = (next_rows, self._values_out.tolist())
            return
        self._write_numpy(env, rows, action, target, lr)

    def _write_numpy(self, env: int, rows: list[int], action: int, target: float, lr: float) -> None:
        cells = [row * self._n_actions + action for row in rows]
        flat = self._flat
        delta = target - float(flat[cells].sum())
        scale = (1.0 / len(rows)) * delta  # the step size is split across tilings
        if not math.isfinite(scale):
            raise FloatingPointError(f"TD target={target}, TD error={delta}")
        trace, change = self._traces[env], self._change
        # The change as if the taken pair's traces were already replaced by 1; they are, once the
        # new table is known to be finite, so a refused write leaves traces and table as they were.
        if self._rates is None:
            np.multiply(trace, scale * lr, out=change)
            change[cells] = scale * lr
        else:
            np.multiply(self._rates, scale, out=change)
            change *= trace
            applied = self._rates[cells]
            change[cells] = applied * scale
            self.stats.rate_sum += sum(applied.tolist())  # in order, as the kernel adds them
        # Checked as stored: a float32 table overflows long before the float64 arithmetic does.
        new_q = np.add(flat, change, out=change) if self._float64 else (flat + change).astype(flat.dtype)
        if not math.isfinite(float(new_q.sum())) and not np.isfinite(new_q).all():
            raise FloatingPointError(f"TD target={target}, TD error={delta}")
        flat[...] = new_q
        trace[cells] = 1.0  # replacing traces
        counts = self._flat_visits[cells] + 1
        self._flat_visits[cells] = counts
        if self._rates is not None and self._step_size is not None:
            rates = self._step_size.rates()
            self._rates[cells] = [rates[count + 1] for count in counts.tolist()]  # for the next write
        trace *= self._decay
        self.stats.pending.append(delta)

    def cut(self, env: int) -> None:
        """Clear ``env``'s traces: its backup ends here (Watkins's rule after an exploratory action)."""
        self._traces[env].fill(0.0)

    def end_episode(self, env: int) -> None:
        """An episode of ``env`` ended: its traces are cleared."""
        self._traces[env].fill(0.0)

    def state(self) -> np.ndarray:
        """The traces, to keep across ``learn`` calls and save with the model."""
        return self._traces
