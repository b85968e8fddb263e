"""The update rules that ``TabularQ.learn`` applies to each transition: one family, on features.

A state is the list of its active rows of the table: one row on a grid (a grid is one tiling),
one row per tiling under tile coding, where ``Q(s, a)`` is the sum of the active rows' entries and
each active entry moves by its step size over ``n_tilings`` times the TD error.

:class:`QLearning` is the family's base: ``values`` (what the explorer acts on), ``bootstrap``
(the seam where the family's targets differ) and ``update``, called once per transition with
``next_rows=None`` when the episode terminated (no bootstrap). Double Q-learning's two tables plug
into ``_two_tables``; :class:`~tabular_sb3.tabular_q.q_lambda.WatkinsQLambda` adds replacing
eligibility traces. Every change is written to the numpy table at once, so ``q_table`` is exact
whenever user code can look at it. The step size is the ``lr`` the loop passes, or with a
:class:`~tabular_sb3.schedules.PerVisitStepSize` ``initial / n ** power`` per table entry, ``n``
counting that entry's updates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.exploration import expected_value
from tabular_sb3.tabular_q.td_stats import LOSS_BLOCK, RowCache, TDStats, huber_loss_sum, round_to_float32

__all__ = [
    "LOSS_BLOCK",
    "QLearning",
    "RowCache",
    "TDStats",
    "expected_value",
    "huber_loss_sum",
    "round_to_float32",
]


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
    ) -> None:
        self._one_row = one_row
        self._q_rows = q_rows
        self._flat_q = q_rows.reshape(-1)
        self._flat_visits = visits.reshape(-1)
        self._n_actions = q_rows.shape[1]
        self._gamma = gamma
        self._stats = stats
        self._step_size = step_size
        cache = RowCache(q_rows)
        self.values = self._make_values(cache)
        self.bootstrap = self._make_bootstrap(self.values, cache)
        self.update = self._make_update(cache, RowCache(visits.reshape(q_rows.shape)))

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
        rates, rounding = self._write_parts()
        bootstrap, stats, pending, isfinite = self.bootstrap, self._stats, self._stats.pending, math.isfinite
        update_tilings = self._make_tilings_update(cache, counts_of)
        one_row, (sides, pick) = self._one_row, self._two_tables()
        greedy_grid = one_row and not sides and type(self)._make_bootstrap is QLearning._make_bootstrap

        def update(
            env: int,
            rows: list[int],
            action: int,
            reward: float,
            next_rows: list[int] | None,
            lr: float,
            own: RowCache = cache,
            own_flat: np.ndarray = flat_q,
            other: RowCache = cache,
            bootstrap: Callable[[list[int]], float] = bootstrap,
        ) -> None:
            """Learn one transition of env ``env`` (``next_rows`` None: no bootstrap) into ``own``."""
            if sides:  # two tables (Double Q): this transition teaches one, the other values its target
                own, own_flat, other, bootstrap = sides[pick() >= 0.5]
            if next_rows is None:
                target = reward
            elif greedy_grid:  # Q-learning's own target on a grid, inlined: one call less per step
                target = reward + gamma * max(own[next_rows[0]])
            elif sides and one_row:  # the greedy next action of own, as the other table values it
                next_values = own[next_rows[0]]
                target = reward + gamma * other[next_rows[0]][next_values.index(max(next_values))]
            else:
                target = reward + gamma * bootstrap(next_rows)
            if one_row or len(rows) == 1:  # a grid's entry is the value, and takes the whole step
                row = rows[0]
                entry, counts = own[row], counts_of[row]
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
                entry[action] = own_flat[cell] = value
                counts[action] = flat_visits[cell] = count
                if sides:  # two tables: the acting one holds their mean
                    mean = (value + other[row][action]) * 0.5
                    cache[row][action] = flat_q[cell] = mean if rounding is None else rounding(mean)
            else:
                delta = update_tilings(rows, action, target, lr, reward, own, own_flat, other)
            pending.append(delta)
            if len(pending) >= LOSS_BLOCK:
                stats.flush()

        return update

    def _write_parts(self) -> tuple[dict[int, float] | None, Callable[[float], float] | None]:
        """The per-visit step sizes by count (None: the loop's ``lr``), and the rounding of a
        float32 table's values (None for float64)."""
        rates = None if self._step_size is None else self._step_size.rates()
        return rates, None if self._q_rows.dtype == np.float64 else round_to_float32

    def _two_tables(self) -> tuple[tuple[Any, ...], Callable[[], float]]:
        """Double Q's seam, ``(sides, pick)``: ``sides[pick() >= 0.5]`` is what an update teaches,
        the table, its flat view, the table that values its target and the target's bootstrap.
        ``sides`` empty: one table, the acting one (and ``pick`` is never called)."""
        return (), float

    def _make_tilings_update(self, cache: RowCache, counts_of: RowCache) -> Callable[..., float]:
        """``update_tilings(rows, action, target, lr, reward, own, own_flat, other) -> delta``: the
        step split across tilings, taught to ``own`` (the acting table then is the mean of two)."""
        flat_visits, n_actions, flat_q = self._flat_visits, self._n_actions, self._flat_q
        rates, rounding = self._write_parts()
        stats, isfinite = self._stats, math.isfinite

        def update_tilings(
            rows: list[int],
            action: int,
            target: float,
            lr: float,
            reward: float,
            own: RowCache,
            own_flat: np.ndarray,
            other: RowCache,
        ) -> float:
            delta = target - sum(own[row][action] for row in rows)
            share = 1.0 / len(rows)  # the step size is split across tilings
            new_values, new_counts = [], []
            for row in rows:  # checked before any write: a refused update leaves the table as it was
                count = counts_of[row][action] + 1
                if rates is None:
                    value = own[row][action] + lr * share * delta
                else:
                    rate = rates[count]
                    stats.rate_sum += rate
                    value = own[row][action] + rate * share * delta
                if rounding is not None:
                    value = rounding(value)
                if not isfinite(value):
                    raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
                new_values.append(value)
                new_counts.append(count)
            for row, value, count in zip(rows, new_values, new_counts, strict=True):
                cell = row * n_actions + action
                own[row][action] = own_flat[cell] = value
                counts_of[row][action] = flat_visits[cell] = count
                if other is not own:  # two tables: the acting one holds their mean
                    mean = (value + other[row][action]) * 0.5
                    cache[row][action] = flat_q[cell] = mean if rounding is None else rounding(mean)
            return delta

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
