"""Compiled kernels, with numba (the ``fast`` extra): each does a few dozen numpy calls' work in one
pass, with the same results bit for bit: the vector path's actions from the same draws
(:func:`epsilon_greedy`, :func:`break_ties`), table updates (:func:`td_update`), grid indices
(:func:`grid_index`) and adapter flags (:func:`step_flags`), and the SB3 path's Watkins's Q(lambda)
with dense traces (:func:`trace_update`). Callers use them when numba is installed and their numpy
code otherwise; the tests run both and compare them. Nothing here draws random numbers: the
callers draw from the model's generator, as the numpy code does, and pass the draws in.
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "AVAILABLE",
    "break_ties",
    "epsilon_greedy",
    "grid_index",
    "step_flags",
    "td_update",
    "trace_update",
]

#: Whether numba is installed, so that the kernels can run. numba itself is imported only when a
#: kernel first runs: importing it costs half a second and 60 MB, which code that never reaches
#: the vector path should not pay.
AVAILABLE = importlib.util.find_spec("numba") is not None


#: Plain functions that kernels call: compiled with the first kernel.
_HELPERS = ("_pairwise_sum", "_row_sums", "_trace_target")


def _compiled(function: Callable[..., Any]) -> Callable[..., Any]:
    """``function``, compiled by numba on its first call.

    The compiled function then takes this wrapper's place in the module, so that later calls
    through ``kernels.<name>`` go straight to numba's dispatcher.
    """

    compiled: Callable[..., Any] | None = None

    @functools.wraps(function)
    def call(*args: Any) -> Any:
        nonlocal compiled  # for callers that hold the wrapper itself
        if compiled is None:
            import numba

            for name in _HELPERS:  # the plain functions kernels call must be compiled first
                if not hasattr(globals()[name], "py_func"):
                    globals()[name] = numba.njit(cache=True, nogil=True)(globals()[name])
            # cache=True keeps the machine code next to this file: a new process does not compile.
            compiled = numba.njit(cache=True, nogil=True)(function)
            globals()[function.__name__] = compiled
        return compiled(*args)

    return call


@_compiled
def epsilon_greedy(
    q_rows: np.ndarray, rows: np.ndarray, draws: np.ndarray, scale: float, out: np.ndarray, cells: np.ndarray
) -> int:  # pragma: no cover
    """Each row's action into ``out`` and its table entry, ``row * n_actions + action``, into
    ``cells``: where ``draws[i] * scale < n_actions`` (``scale = n_actions / epsilon``; ``draws`` is
    empty for no exploration) a random action, the integer part of that product; else the greedy
    action, the lowest index among the best.

    :return: how many greedy rows have more than one best action (ties, for :func:`break_ties`),
        or -1 if a row is out of range (then nothing is written)
    """
    n_rows, n_actions = q_rows.shape
    for i in range(rows.shape[0]):
        if rows[i] < 0 or rows[i] >= n_rows:
            return -1
    explores = draws.shape[0] > 0
    tied = 0
    for i in range(rows.shape[0]):
        row = rows[i]
        if explores and draws[i] * scale < n_actions:
            action = int(draws[i] * scale)
        else:
            action = 0
            best = q_rows[row, 0]
            n_best = 1
            for candidate in range(1, n_actions):
                value = q_rows[row, candidate]
                if value > best:
                    best, action, n_best = value, candidate, 1
                elif value == best:
                    n_best += 1
            if n_best > 1:
                tied += 1
        out[i] = action
        cells[i] = row * n_actions + action
    return tied


@_compiled
def break_ties(
    q_rows: np.ndarray,
    rows: np.ndarray,
    draws: np.ndarray,
    scale: float,
    tie_draws: np.ndarray,
    out: np.ndarray,
    cells: np.ndarray,
) -> None:  # pragma: no cover
    """Replace the action (and table entry) of each greedy row with a tie (:func:`epsilon_greedy`)
    by a uniform choice among its best actions.

    ``draws`` and ``scale`` are :func:`epsilon_greedy`'s. With two actions ``tie_draws`` has shape
    ``(n_tied, 1)``, one number per tied row in row order, and the second action is taken when it is
    below 1/2; with more, it has shape ``(len(rows), n_actions)`` and the best action with the
    largest draw is taken. These are the numpy code's rules for the same draws.
    """
    n_actions = q_rows.shape[1]
    explores = draws.shape[0] > 0
    position = 0
    for i in range(rows.shape[0]):
        if explores and draws[i] * scale < n_actions:
            continue
        row = rows[i]
        best = q_rows[row, 0]
        n_best = 1
        for action in range(1, n_actions):
            if q_rows[row, action] > best:
                best, n_best = q_rows[row, action], 1
            elif q_rows[row, action] == best:
                n_best += 1
        if n_best == 1:
            continue
        if n_actions == 2:
            chosen = 1 if tie_draws[position, 0] < 0.5 else 0
            position += 1
        else:
            chosen, key = -1, -1.0
            for action in range(n_actions):
                if q_rows[row, action] == best and tie_draws[i, action] > key:
                    chosen, key = action, tie_draws[i, action]
        out[i] = chosen
        cells[i] = row * n_actions + chosen


@_compiled
def td_update(
    flat_q: np.ndarray,
    flat_visits: np.ndarray,
    n_actions: int,
    cells: np.ndarray,
    rewards: np.ndarray,
    next_rows: np.ndarray,
    terminated: np.ndarray,
    real: np.ndarray,
    gamma: float,
    lr: float,
    sums: np.ndarray,
    counts: np.ndarray,
    delta: np.ndarray,
) -> int:  # pragma: no cover
    """One batch of Q-learning with the duplicate rule, in place: each entry moves once, by ``lr``
    times the mean TD error of the real transitions that took it (TD errors from the table before).

    ``sums`` and ``counts`` are zeros of the table's size, and are zeros again on return. ``delta``
    receives the TD errors, 0 for the transitions that are not real (the numpy code's loss buffer).

    :return: -1, or the position in the batch of the first entry whose new value is not finite, in
        which case nothing was written and ``delta`` holds every transition's TD error
    """
    n = cells.shape[0]
    for i in range(n):
        base = next_rows[i] * n_actions
        best = flat_q[base]
        for action in range(1, n_actions):
            if flat_q[base + action] > best:
                best = flat_q[base + action]
        # The numpy code's order of operations, in float64 whatever the table's dtype.
        value = 0.0 if terminated[i] else np.float64(best)
        value *= gamma
        value += np.float64(rewards[i])
        value -= np.float64(flat_q[cells[i]])
        delta[i] = value
    for i in range(n):
        if real[i]:
            sums[cells[i]] += delta[i]
            counts[cells[i]] += 1
    bad = -1
    for i in range(n):
        cell = cells[i]
        if counts[cell] and not np.isfinite(np.float64(flat_q[cell]) + sums[cell] / counts[cell] * lr):
            bad = i
            break
    for i in range(n):
        cell = cells[i]
        if counts[cell]:
            if bad < 0:
                flat_q[cell] = np.float64(flat_q[cell]) + sums[cell] / counts[cell] * lr
                flat_visits[cell] += counts[cell]
            sums[cell] = 0.0
            counts[cell] = 0
    if bad < 0:
        for i in range(n):
            if not real[i]:
                delta[i] = 0.0
    return bad


@_compiled
def grid_index(
    batch: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    strides: np.ndarray,
    edges: np.ndarray,
    offsets: np.ndarray,
    scales: np.ndarray,
    index: np.ndarray,
    clips: np.ndarray,
) -> int:  # pragma: no cover
    """``Discretizer.index_batch`` in one pass: each row's flat index into ``index``, and the values
    outside ``[low, high]`` counted per dimension and added to ``clips``.

    Dimension ``d`` has the edges ``edges[offsets[d]:offsets[d + 1]]`` (float64): a float32 value
    compares with a float64 edge exactly as its float64 conversion does, which is what numpy's
    ``searchsorted`` on the same edges gives. Where ``scales[d]`` is not 0 (a uniform grid of ``n``
    bins over ``[low, high]``, ``scales[d] = n / (high - low)``) the search starts from the bin the
    arithmetic gives and steps to the exact one, comparing with the edges; elsewhere it bisects.
    Both give the number of edges ``<= value``.

    :return: -1, or ``row * n_dims + dim`` of the first NaN in row-major order (then ``clips`` is
        as it was and ``index`` incomplete)
    """
    n_rows, n_dims = batch.shape
    counted = np.zeros(n_dims, dtype=np.int64)
    for i in range(n_rows):
        flat = 0
        for d in range(n_dims):
            value = np.float64(batch[i, d])
            if value != value:
                return i * n_dims + d
            start, stop = offsets[d], offsets[d + 1]
            # The edges lie strictly inside (low, high): a value at or past a bound is past all of them.
            if value <= low[d]:
                found = start
                counted[d] += value < low[d]
            elif value >= high[d]:
                found = stop
                counted[d] += value > high[d]
            elif scales[d] != 0.0:
                found = start + min(int((value - low[d]) * scales[d]), stop - start)
                while found > start and edges[found - 1] > value:
                    found -= 1
                while found < stop and edges[found] <= value:
                    found += 1
            else:
                lo, hi = start, stop
                while lo < hi:  # numpy's searchsorted(side="right")
                    middle = (lo + hi) // 2
                    if edges[middle] <= value:
                        lo = middle + 1
                    else:
                        hi = middle
                found = lo
            flat += (found - start) * strides[d]
        index[i] = flat
    for d in range(n_dims):
        clips[d] += counted[d]
    return -1


@_compiled
def step_flags(
    terminated: np.ndarray,
    truncated: np.ndarray,
    rewards: np.ndarray,
    returns: np.ndarray,
    pending: np.ndarray,
    dones: np.ndarray,
    real: np.ndarray,
) -> tuple[int, int]:  # pragma: no cover
    """The adapter's per-step bookkeeping in one pass: ``dones = terminated | truncated``, the
    episode returns grown by the rewards, and ``real = ~pending`` (the envs not in a reset step).

    :return: ``(number of dones, number of pending resets)``
    """
    n_done = 0
    n_pending = 0
    for i in range(terminated.shape[0]):
        done = terminated[i] or truncated[i]
        dones[i] = done
        n_done += done
        returns[i] += np.float64(rewards[i])
        real[i] = not pending[i]
        n_pending += pending[i]
    return n_done, n_pending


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
    """One transition of Watkins's Q(lambda), in place, operation for operation as the numpy code.

    ``floats`` holds ``reward, gamma, lr, decay``, the per-visit step size's ``initial, power,
    floor, offset`` (``rates`` is empty for a constant ``lr``), and receives the target, the TD
    error and the sum of the step sizes applied in ``floats[8:11]``. ``next_rows`` is empty when
    there is no bootstrap. The new values go to ``new`` (float64, the table's size) before any
    write; once written, the next state's action values (as ``sum(axis=0)`` sums its rows) go to
    ``new[:n_actions]``, for the explorer's next choice.

    :return: 0, or 1 if the TD error is not finite, 2 if a new value is not finite (then nothing
        was written)
    """
    flat_q, flat_visits = q_rows.reshape(-1), visits.reshape(-1)
    cells = rows * q_rows.shape[1] + action  # the taken entries, one per active row
    delta = _trace_target(q_rows, next_rows, floats) - _pairwise_sum(flat_q, cells)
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


def _trace_target(q_rows: np.ndarray, next_rows: np.ndarray, floats: np.ndarray) -> float:  # pragma: no cover
    """The TD target into ``floats[8]``, the next state's rows summed as ``sum(axis=0)`` does."""
    target = floats[0]
    if next_rows.shape[0] > 0:
        best = 0.0
        for action in range(q_rows.shape[1]):
            value = q_rows[next_rows[0], action]
            for k in range(1, next_rows.shape[0]):
                value += q_rows[next_rows[k], action]
            if action == 0 or value > best:  # Python's max: the first of equal values
                best = value
        target = floats[0] + floats[1] * best
    floats[8] = target
    return target


def _row_sums(q_rows: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """The action values of the state ``rows`` into ``out[:n_actions]``, summed as ``sum(axis=0)``."""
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
