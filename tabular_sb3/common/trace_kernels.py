"""The SB3 path's compiled kernels for the TD write with dense traces (Watkins's Q(lambda) and
SARSA(lambda)), with numba (the ``fast`` extra): :func:`trace_update`, one transition in one pass,
and :func:`row_values`, a state's action values. Bit for bit the numpy code's results; the tests
run both and compare them.
"""

from __future__ import annotations

import numpy as np

from tabular_sb3.common.compiled import compiled_on_first_call as _compiled

__all__ = ["row_values", "trace_update"]

#: Plain functions that the kernels call: compiled with the first kernel.
_HELPERS = ("_pairwise_sum", "_row_sums")


@_compiled
def trace_update(
    q_rows: np.ndarray,
    trace: np.ndarray,
    rates: np.ndarray,
    visits: np.ndarray,
    rows: np.ndarray,
    action: int,
    next_rows: np.ndarray,
    floats: np.ndarray,
    new: np.ndarray,
) -> int:  # pragma: no cover
    """One TD write with replacing traces, in place, operation for operation as the numpy code.

    ``floats`` holds ``target, gamma, lr, decay``, the per-visit step size's ``initial, power,
    floor, offset`` (``rates`` is empty for a constant ``lr``), and receives the target, the TD
    error and the sum of the step sizes applied in ``floats[8:11]``. The new values go to ``new``
    (float64, the table's size) before any write; once written, the action values of the state
    ``next_rows`` (as ``sum(axis=0)`` sums its rows; none when it is empty) go to
    ``new[:n_actions]``, for the explorer's next choice.

    :return: 0, or 1 if the TD error is not finite, 2 if a new value is not finite (then nothing
        was written)
    """
    flat_q, flat_visits = q_rows.reshape(-1), visits.reshape(-1)
    cells = rows * q_rows.shape[1] + action  # the taken entries, one per active row
    floats[8] = floats[0]
    delta = floats[0] - _pairwise_sum(flat_q, cells)
    floats[9] = delta  # for the caller's loss and error message
    scale = (1.0 / cells.shape[0]) * delta
    if not np.isfinite(scale):
        return 1
    per_visit = rates.shape[0] > 0
    step = scale * floats[2]
    for i in range(flat_q.shape[0]):
        new[i] = flat_q[i] + (rates[i] * scale * trace[i] if per_visit else trace[i] * step)
    applied = 0.0
    for cell in cells:  # the taken entries' traces count as replaced by 1 already
        new[cell] = flat_q[cell] + (rates[cell] * scale if per_visit else step)
        applied += rates[cell] if per_visit else 0.0
    floats[10] = applied  # the per-visit step sizes applied, for train/learning_rate
    for i in range(flat_q.shape[0]):
        if not np.isfinite(new[i]):
            return 2
    counts = np.empty(cells.shape[0], dtype=flat_visits.dtype)
    counts[:] = flat_visits[cells] + 1
    flat_q[:] = new
    initial, power, floor, offset = floats[4], floats[5], floats[6], floats[7]
    for k in range(cells.shape[0]):
        cell = cells[k]
        trace[cell] = 1.0
        flat_visits[cell] = counts[k]
        if per_visit:  # PerVisitStepSize.at(count + 1), for the next update
            rate = initial * (offset / (offset + np.float64(counts[k] + 1) - 1.0)) ** power
            rates[cell] = rate if rate >= floor else floor
    trace *= floats[3]
    _row_sums(q_rows, next_rows, new)
    return 0


@_compiled
def row_values(q_rows: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """The action values of the state ``rows`` (its active rows) into ``out[:n_actions]``,
    summed as numpy's ``q_rows[rows].sum(axis=0)`` sums them: in order, row after row."""
    _row_sums(q_rows, rows, out)


def _row_sums(q_rows: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    if rows.shape[0] > 0:
        for action in range(q_rows.shape[1]):
            value = q_rows[rows[0], action]
            for k in range(1, rows.shape[0]):
                value += q_rows[rows[k], action]
            out[action] = value


def _pairwise_sum(values: np.ndarray, cells: np.ndarray) -> float:  # pragma: no cover
    """``values[cells].sum()`` in numpy's own order: its pairwise sum, exact for up to 128 terms."""
    n = cells.shape[0]
    if n < 8:
        total = 0.0
        for k in range(n):
            total += values[cells[k]]
        return total
    partial = values[cells[:8]]
    k = 8
    while k < n - n % 8:  # numpy's 8 accumulators
        for j in range(8):
            partial[j] += values[cells[k + j]]
        k += 8
    total = (partial[0] + partial[1]) + (partial[2] + partial[3])
    total = total + ((partial[4] + partial[5]) + (partial[6] + partial[7]))
    while k < n:
        total += values[cells[k]]
        k += 1
    return total
