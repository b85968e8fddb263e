"""Watkins's Q(lambda): Q-learning's update rule with replacing eligibility traces, and
:func:`make_rule`, which gives a model one-step Q-learning or Q(lambda)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common import kernels, trace_kernels
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.td_stats import RowCache, TDStats
from tabular_sb3.tabular_q.updates import QLearning

__all__ = ["WatkinsQLambda", "make_rule"]

# The trace kernel's rates with a constant step size, and its next rows at an episode's end.
_NO_RATES = np.empty(0)
_NO_ROWS = np.empty(0, dtype=np.int64)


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
