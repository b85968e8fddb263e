"""The update rules that ``TabularQ.learn`` applies to each transition: one family, on features.

A state is the list of its active rows of the table: one row on a grid (a grid is one tiling),
one row per tiling under tile coding, where ``Q(s, a)`` is the sum of the active rows' entries and
each active entry moves by its step size over ``n_tilings`` times the TD error.

:class:`QLearning` is the family's base: ``values`` (what the explorer acts on), ``target`` (the
seam where the family's members differ) and ``update``, called once per transition with
``next_rows=None`` when the episode terminated (no bootstrap). :class:`WatkinsQLambda` adds
replacing eligibility traces. Every change is written to the numpy table at once, so ``q_table``
is exact whenever user code can look at it. The step size is the ``lr`` the loop passes, or with a
:class:`~tabular_sb3.schedules.PerVisitStepSize` ``initial / n ** power`` per table entry, ``n``
counting that entry's updates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common import kernels, trace_kernels
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.exploration import expected_value
from tabular_sb3.tabular_q.td_stats import LOSS_BLOCK, RowCache, TDStats, huber_loss_sum, round_to_float32

__all__ = [
    "LOSS_BLOCK",
    "QLearning",
    "RowCache",
    "TDStats",
    "WatkinsQLambda",
    "expected_value",
    "huber_loss_sum",
    "make_rule",
    "round_to_float32",
]

# The trace kernel's rates with a constant step size, and its next rows at an episode's end.
_NO_RATES = np.empty(0)
_NO_ROWS = np.empty(0, dtype=np.int64)


class QLearning:
    """One-step Q-learning (Watkins, 1989) on the active rows of a state.

    ``values`` and ``update`` are closures over the table and its caches, built once: the loop
    calls them at every step, and local names are the cheapest to read. Values are computed in
    float64 and stored rounded to the table's dtype, so a float32 table learns exactly what it
    holds. A non-finite update raises ``FloatingPointError`` before anything is written.

    :param q_rows: the ``(rows, n_actions)`` table, written in place
    :param visits: the visit counts of the same shape, incremented in place
    :param gamma: the discount factor
    :param stats: where the TD errors are recorded for the loss log
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to ``update``
    :param one_row: whether every state is one row (a grid), which skips the sums over rows
    :param cache: the table's row cache, if another rule reads it too (Double Q's other table)
    :param counts: the visit counts' row cache, if another rule writes them too
    """

    #: Whether the loop must call :meth:`end_episode` (traces).
    traces = False
    #: Whether the loop must call :meth:`after_actions` once the next actions are chosen.
    hooks_choice = False
    #: Whether :meth:`after_actions` reads whether each action was greedy (Watkins's trace cut).
    reads_greedy = False

    def __init__(
        self,
        q_rows: np.ndarray,
        visits: np.ndarray,
        gamma: float,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        one_row: bool = False,
        cache: RowCache | None = None,
        counts: RowCache | None = None,
    ) -> None:
        self._one_row = one_row
        self._q_rows = q_rows
        self._flat_q = q_rows.reshape(-1)
        self._flat_visits = visits.reshape(-1)
        self._n_actions = q_rows.shape[1]
        self._gamma = gamma
        self._stats = stats
        self._step_size = step_size
        cache = RowCache(q_rows) if cache is None else cache
        self.values = self._make_values(cache)
        self.bootstrap = self._make_bootstrap(self.values, cache)
        counts = RowCache(visits.reshape(q_rows.shape)) if counts is None else counts
        self.update = self._make_update(cache, counts)

    def _make_values(self, cache: RowCache) -> Callable[[list[int]], list[float]]:
        if self._one_row:
            return lambda rows: cache[rows[0]]  # a grid's row is its values

        def values(rows: list[int]) -> list[float]:
            """The action values of a state: the sum of its active rows (one row on a grid)."""
            if len(rows) == 1:
                return cache[rows[0]]
            return [sum(column) for column in zip(*[cache[row] for row in rows], strict=True)]

        return values

    def _make_bootstrap(
        self, values: Callable[[list[int]], list[float]], cache: RowCache
    ) -> Callable[[list[int]], float]:
        """``bootstrap(next_rows)``, the value a target bootstraps from: the family's seam.

        Q-learning's is the greedy value of the next state.
        """

        if self._one_row:
            return lambda next_rows: max(cache[next_rows[0]])

        def bootstrap(next_rows: list[int]) -> float:
            # A grid's row is its values: read from the cache without a call to values().
            return max(cache[next_rows[0]]) if len(next_rows) == 1 else max(values(next_rows))

        return bootstrap

    def _make_update(self, cache: RowCache, counts_of: RowCache) -> Callable[..., None]:
        flat_q, flat_visits, n_actions, gamma = self._flat_q, self._flat_visits, self._n_actions, self._gamma
        rates = None if self._step_size is None else self._step_size.rates()
        rounding = None if self._q_rows.dtype == np.float64 else round_to_float32
        bootstrap, stats, isfinite = self.bootstrap, self._stats, math.isfinite
        pending = stats.pending

        update_tilings = self._make_tilings_update(cache, counts_of)

        # Q-learning's own target on a grid is inlined: one call less per step.
        one_row = self._one_row
        greedy_grid = one_row and type(self)._make_bootstrap is QLearning._make_bootstrap

        def update(
            env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
        ) -> None:
            """Learn one transition of env ``env`` (``next_rows`` None: no bootstrap)."""
            if next_rows is None:
                target = reward
            elif greedy_grid:
                target = reward + gamma * max(cache[next_rows[0]])
            else:
                target = reward + gamma * bootstrap(next_rows)
            if (
                one_row or len(rows) == 1
            ):  # a grid (one tiling): its entry is the value, and takes the whole step
                row = rows[0]
                entry, counts = cache[row], counts_of[row]
                count = counts[action] + 1
                delta = target - entry[action]
                if rates is None:
                    value = entry[action] + lr * delta
                else:
                    rate = rates[count]
                    stats.rate_sum += rate
                    value = entry[action] + rate * delta
                if rounding is not None:
                    value = rounding(value)
                if not isfinite(value):
                    raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
                cell = row * n_actions + action
                entry[action] = flat_q[cell] = value
                counts[action] = flat_visits[cell] = count
            else:
                delta = target - sum(cache[row][action] for row in rows)
                update_tilings(rows, action, delta, lr, reward, target)
            pending.append(delta)
            if len(pending) >= LOSS_BLOCK:
                stats.flush()

        return update

    def _make_tilings_update(self, cache: RowCache, counts_of: RowCache) -> Callable[..., None]:
        """``update_tilings(rows, action, delta, lr, reward, target)``: the step split across tilings."""
        flat_q, flat_visits, n_actions = self._flat_q, self._flat_visits, self._n_actions
        rates = None if self._step_size is None else self._step_size.rates()
        rounding = None if self._q_rows.dtype == np.float64 else round_to_float32
        stats, isfinite = self._stats, math.isfinite

        def update_tilings(
            rows: list[int], action: int, delta: float, lr: float, reward: float, target: float
        ) -> None:
            share = 1.0 / len(rows)  # the step size is split across tilings
            new_values, new_counts = [], []
            for row in rows:  # checked before any write: a refused update leaves the table as it was
                count = counts_of[row][action] + 1
                if rates is None:
                    value = cache[row][action] + lr * share * delta
                else:
                    rate = rates[count]
                    stats.rate_sum += rate
                    value = cache[row][action] + rate * share * delta
                if rounding is not None:
                    value = rounding(value)
                if not isfinite(value):
                    raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
                new_values.append(value)
                new_counts.append(count)
            for row, value, count in zip(rows, new_values, new_counts, strict=True):
                cell = row * n_actions + action
                cache[row][action] = flat_q[cell] = value
                counts_of[row][action] = flat_visits[cell] = count

        return update_tilings

    def update_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        """Learn the last transition of an episode (``next_rows``: the truncated state, or None)."""
        self.update(env, rows, action, reward, next_rows, lr)

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None) -> None:
        """Called with the actions just chosen, one per env, and with :attr:`reads_greedy` whether
        each was greedy (the seam for rules that wait for the next action, and for Watkins's trace
        cut); ``chosen`` None: ``learn`` ends, and no next action will be chosen."""

    def pending_state(self) -> list[Any] | None:
        """Transitions waiting for their next action, to keep across ``learn`` calls (None: none)."""
        return None

    def end_episode(self, env: int) -> None:
        """Called when ``env``'s episode ended, after its last update (for traces)."""

    def trace_state(self) -> np.ndarray | None:
        """The eligibility traces, to save with the model (None without traces)."""
        return None


class WatkinsQLambda(QLearning):
    """Watkins's Q(lambda) with replacing traces.

    Traces are set to 1 on the taken pair, decay by ``gamma * lambda`` per step, are cut when the
    next action is exploratory (not greedy), and are cleared at episode ends. They are dense numpy
    arrays, one per env, so a step costs time in proportion to the table's size.

    :param trace_lambda: lambda, in (0, 1]
    :param n_envs: the number of envs (each has its own traces)
    :param traces: traces saved by a previous ``learn`` call, shape ``(n_envs, q_rows.size)``
    """

    traces = True
    hooks_choice = True
    reads_greedy = True

    def __init__(
        self, *args: Any, trace_lambda: float, n_envs: int, traces: np.ndarray | None, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        self.update = self._trace_update
        self._decay = self._gamma * trace_lambda
        shape = (n_envs, self._flat_q.size)
        self._traces = np.zeros(shape) if traces is None or traces.shape != shape else traces.copy()
        # Per-visit step sizes of every entry, kept up to date for the entries that are visited.
        self._rates = None if self._step_size is None else self._step_size.at_array(self._flat_visits + 1)
        self._change = np.empty(self._flat_q.size)  # reused every step: no allocation per update
        self._float64 = self._q_rows.dtype == np.float64
        # trace_kernels.trace_update's floats (its docstring says which), or None: the numpy code runs.
        self._kernel_floats: np.ndarray | None = None
        self._kernel_rates = _NO_RATES if self._rates is None else self._rates
        self._trace_rows = list(self._traces)  # one view per env, made once
        if kernels.AVAILABLE and self._float64:
            step = self._step_size
            parts = (0.0,) * 4 if step is None else (step.initial, step.power, step.floor, step.offset)
            self._kernel_floats = np.array([0.0, self._gamma, 0.0, self._decay, *parts, 0.0, 0.0, 0.0])
        self._kernel_bootstraps = type(self)._make_bootstrap is WatkinsQLambda._make_bootstrap  # else: target

    def _make_bootstrap(
        self, values: Callable[[list[int]], list[float]], cache: RowCache
    ) -> Callable[[list[int]], float]:
        # The whole table changes at every step: no row cache.
        return lambda next_rows: max(values(next_rows))

    def _make_values(self, cache: RowCache) -> Callable[[list[int]], list[float]]:
        q_rows, rule = self._q_rows, self
        # The last state whose values were read, and those values, until the table next changes:
        # the explorer and the next target (SARSA's) ask for the same state.
        self._known: tuple[list[int] | None, list[float]] = (None, [])

        def values(rows: list[int]) -> list[float]:
            # Every entry may change at every step, so values are read from the table itself.
            known_rows, known_values = rule._known
            if rows is not known_rows:
                if rule._kernel_floats is not None and len(rows) <= 128:  # the kernel sums as numpy
                    trace_kernels.row_values(q_rows, np.array(rows), rule._change)
                    known_values = rule._change[: rule._n_actions].tolist()
                else:
                    known_values = q_rows[rows].sum(axis=0).tolist()
                rule._known = (rows, known_values)
            return known_values

        return values

    def _trace_update(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        floats = self._kernel_floats
        if floats is not None and len(rows) <= 128:  # the kernel's sum is numpy's up to 128 terms
            floats[2] = lr
            if next_rows is None or self._kernel_bootstraps:
                floats[0] = reward
                next_array = _NO_ROWS if next_rows is None else np.array(next_rows)
            else:  # the target as the numpy code computes it, given as a reward without bootstrap
                floats[0], next_array = reward + self._gamma * self.bootstrap(next_rows), _NO_ROWS
            self._known = (None, [])  # the table changes
            args = (self._trace_rows[env], self._kernel_rates, self._flat_visits, np.array(rows), action)
            if trace_kernels.trace_update(self._q_rows, *args, next_array, floats, self._change):
                target, delta = float(floats[8]), float(floats[9])
                raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
            self._stats.add(float(floats[9]))
            self._stats.rate_sum += floats[10]
            if len(next_array):  # the kernel sums the next state's rows too: the explorer's next ask
                self._known = (next_rows, self._change[: self._n_actions].tolist())
            return
        n_actions = self._n_actions
        cells = [row * n_actions + action for row in rows]
        flat_q = self._flat_q
        current = float(flat_q[cells].sum())
        target = reward if next_rows is None else reward + self._gamma * self.bootstrap(next_rows)
        self._known = (None, [])  # the table changes
        delta = target - current
        scale = (1.0 / len(rows)) * delta  # the step size is split across tilings
        if not math.isfinite(scale):
            raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
        trace = self._traces[env]
        change = self._change
        # The change as if the taken pair's traces were already replaced by 1; they are, once the
        # new table is known to be finite, so a refused update leaves traces and table as they were.
        if self._rates is None:
            np.multiply(trace, scale * lr, out=change)
            change[cells] = scale * lr
        else:
            np.multiply(self._rates, scale, out=change)
            change *= trace
            applied = self._rates[cells]
            change[cells] = applied * scale
            self._stats.rate_sum += sum(applied.tolist())  # in order, as the kernel adds them
        # Checked as stored: a float32 table overflows long before the float64 arithmetic does.
        new_q = (
            np.add(flat_q, change, out=change) if self._float64 else (flat_q + change).astype(flat_q.dtype)
        )
        if not math.isfinite(float(new_q.sum())) and not np.isfinite(new_q).all():
            raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
        flat_q[...] = new_q
        trace[cells] = 1.0  # replacing traces
        counts = self._flat_visits[cells] + 1
        self._flat_visits[cells] = counts
        if self._rates is not None and self._step_size is not None:
            rates = self._step_size.rates()
            self._rates[cells] = [rates[count + 1] for count in counts.tolist()]  # for the next update
        trace *= self._decay
        self._stats.add(delta)

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None) -> None:
        for env, was_greedy in enumerate(greedy or ()):
            if not was_greedy:
                self._traces[env].fill(0.0)  # Watkins: an exploratory action ends the backup

    def end_episode(self, env: int) -> None:
        self._traces[env].fill(0.0)

    def trace_state(self) -> np.ndarray | None:
        return self._traces


def make_rule(
    q_rows: np.ndarray,
    visits: np.ndarray,
    gamma: float,
    stats: TDStats,
    trace_lambda: float = 0.0,
    n_envs: int = 1,
    step_size: PerVisitStepSize | None = None,
    traces: np.ndarray | None = None,
    one_row: bool = False,
) -> QLearning:
    """The update rule of a model: one-step Q-learning, or Q(lambda) when ``trace_lambda > 0``.

    :param q_rows: the ``(rows, n_actions)`` table, written in place
    :param visits: the visit counts of the same shape, incremented in place
    :param gamma: the discount factor
    :param stats: where the TD errors are recorded for the loss log
    :param trace_lambda: lambda of Watkins's Q(lambda); 0 is one-step Q-learning
    :param n_envs: the number of envs (each has its own traces)
    :param step_size: per-visit step sizes, or None to use the ``lr`` the loop passes
    :param traces: traces saved by a previous ``learn`` call
    :param one_row: whether every state is one row (a grid)
    :return: the rule
    """
    if trace_lambda > 0.0:
        return WatkinsQLambda(
            q_rows, visits, gamma, stats, step_size, trace_lambda=trace_lambda, n_envs=n_envs, traces=traces
        )
    return QLearning(q_rows, visits, gamma, stats, step_size, one_row)
