"""Compiled kernels, with numba (the ``fast`` extra): each does a few dozen numpy calls' work in one
pass, with the same results bit for bit: the vector path's actions from the same draws
(:func:`epsilon_greedy`, :func:`break_ties`), Q-learning's targets (:func:`greedy_targets`), table
writes (:func:`td_write`), grid indices
(:func:`grid_index`) and adapter flags (:func:`step_flags`); the SB3 path's trace kernels are in
:mod:`~tabular_sb3.common.trace_kernels`. Callers use the kernels when numba is installed and
their numpy code otherwise; the tests run both and compare them. Nothing here draws random
numbers: the callers draw from the model's generator, as the numpy code does, and pass the draws in.
"""

from __future__ import annotations

import importlib.util

import numpy as np

from tabular_sb3.common.compiled import compiled_on_first_call as _compiled

__all__ = [
    "AVAILABLE",
    "break_ties",
    "epsilon_greedy",
    "greedy_targets",
    "grid_index",
    "step_flags",
    "td_write",
]

#: Whether numba is installed, so that the kernels can run. numba itself is imported only when a
#: kernel first runs: importing it costs half a second and 60 MB, which code that never reaches
#: the vector path should not pay.
AVAILABLE = importlib.util.find_spec("numba") is not None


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
def greedy_targets(
    q_rows: np.ndarray, next_rows: np.ndarray, rewards: np.ndarray, gamma: float
) -> np.ndarray:  # pragma: no cover
    """``rewards[i] + gamma * max_a q_rows[next_rows[i], a]`` for a batch, in float64: Q-learning's
    batched target, in the numpy code's order of operations, without its four temporary arrays.

    :raises ValueError: for a row outside the table (nothing is read out of bounds)
    """
    n_rows, n_actions = q_rows.shape
    out = np.empty(next_rows.shape[0], dtype=np.float64)
    for i in range(next_rows.shape[0]):
        row = next_rows[i]
        if row < 0 or row >= n_rows:
            raise ValueError("a next row is outside the table")
        best = np.float64(q_rows[row, 0])
        for action in range(1, n_actions):
            value = np.float64(q_rows[row, action])
            if value > best:
                best = value
        out[i] = np.float64(rewards[i]) + gamma * best
    return out


@_compiled
def td_write(
    flat_q: np.ndarray,
    flat_visits: np.ndarray,
    n_visits: int,
    cells: np.ndarray,
    targets: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    real: np.ndarray,
    lr: float,
    sums: np.ndarray,
    counts: np.ndarray,
    delta: np.ndarray,
) -> int:  # pragma: no cover
    """One batch of TD writes with the duplicate rule, in place: each entry moves once, by ``lr``
    times the mean TD error of the real transitions that took it (TD errors from the table before).
    A terminated transition's target is its reward. Entry ``cell``'s visits are
    ``flat_visits[cell % n_visits]`` (tables that share their counts are stacked).

    ``sums`` and ``counts`` are zeros of the table's size, and are zeros again on return. ``delta``
    receives the TD errors, 0 for the transitions that are not real (the numpy code's loss buffer).

    :return: -1, or the position in the batch of the first entry whose new value is not finite, in
        which case nothing was written and ``delta`` holds every transition's TD error
    """
    n = cells.shape[0]
    for i in range(n):
        # The numpy code's order of operations, in float64 whatever the table's dtype.
        value = np.float64(rewards[i]) if terminated[i] else targets[i]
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
                flat_visits[cell % n_visits] += counts[cell]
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
