"""The TD update rules that ``TabularQ.learn`` applies to each transition.

This is the seam between the learn loop (env steps, callbacks, logging) and the table. A
:class:`Learner` gives the loop two functions: ``values(state)``, the action values the explorer
acts on, and ``update(env, state, action, reward, next_state, lr)``, called once per transition
(``next_state`` is None when the episode terminated: no bootstrap). A state is what
``TabularPolicy.vec_obs_to_rows`` returns for one env: a row of the table, or under tile coding the
list of active rows. Every change is written to the numpy table at once, so ``q_table`` is exact
whenever user code can look at it.

Three rules, picked by :func:`make_learner`:

- one-step Q-learning on a grid, reading rows through a :class:`RowCache` of Python lists (a tenth
  of the cost of numpy for a handful of actions);
- the same on tile-coded states, where ``Q(s, a)`` is the sum of the active rows' entries and each
  active weight moves by ``lr / n_tilings`` times the TD error;
- Watkins's Q(lambda) with replacing traces (either representation): traces are set to 1 on the
  taken pair, decay by ``gamma * lambda`` per step, are cut when the next action is exploratory
  (not greedy), and are cleared at episode ends. Traces are dense numpy arrays, one per env, so a
  step costs time in proportion to the table's size.

The step size is the ``lr`` the loop passes (a constant or a schedule of progress), or with a
:class:`~tabular_sb3.schedules.PerVisitStepSize` ``initial / n ** power`` for each table entry,
``n`` counting that entry's updates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.schedules import PerVisitStepSize

__all__ = ["Learner", "RowCache", "TDStats", "make_learner"]


class TDStats:
    """The Huber loss of the TD errors since the last log dump (DQN logs its Huber loss as
    ``train/loss``; a table has no loss to minimise, so this is the same function of the TD error)."""

    __slots__ = ("count", "loss_sum")

    def __init__(self) -> None:
        self.loss_sum = 0.0
        self.count = 0

    def add(self, delta: float) -> None:
        magnitude = abs(delta)
        self.loss_sum += 0.5 * delta * delta if magnitude < 1.0 else magnitude - 0.5
        self.count += 1

    def mean_loss(self) -> float:
        return self.loss_sum / self.count

    def reset(self) -> None:
        self.loss_sum = 0.0
        self.count = 0


class RowCache(dict):
    """Python-list copies of table rows, made on first use.

    Reading a 3-element Python list costs a tenth of reading a numpy row, so the learn loop reads
    rows from here. It is only valid while every write goes through both the cache and the table,
    which is why it lives for one ``learn`` call.

    :param q_rows: the ``(n_states, n_actions)`` table, or the visit counts of the same shape
    """

    def __init__(self, q_rows: np.ndarray) -> None:
        super().__init__()
        self._q_rows = q_rows

    def __missing__(self, row: int) -> list[float]:
        values: list[float] = self._q_rows[row].tolist()
        self[row] = values
        return values


class Learner:
    """What the learn loop calls: ``values``, ``update``, and for traces the two episode hooks.

    :param values: ``values(state) -> list[float]``, the action values of a state
    :param update: ``update(env, state, action, reward, next_state, lr) -> None``
    :param traces: whether ``after_action`` and ``end_episode`` must be called
    """

    def __init__(
        self, values: Callable[[Any], list[float]], update: Callable[..., None], traces: bool = False
    ):
        self.values = values
        self.update = update
        self.traces = traces

    def after_action(self, env: int, greedy: bool) -> None:
        """Called with whether the action just chosen for ``env`` was greedy."""

    def end_episode(self, env: int) -> None:
        """Called when ``env``'s episode ended (after its last update)."""

    def trace_state(self) -> np.ndarray | None:
        """The eligibility traces, to save with the model (None without traces)."""
        return None


def make_learner(
    q_rows: np.ndarray,
    visits: np.ndarray,
    tiled: bool,
    gamma: float,
    stats: TDStats,
    trace_lambda: float = 0.0,
    n_envs: int = 1,
    step_size: PerVisitStepSize | None = None,
    traces: np.ndarray | None = None,
) -> Learner:
    """The update rule for a table: grid or tiles, one-step or Q(lambda).

    Values are computed in float64 and stored rounded to the table's dtype, so a float32 table
    learns exactly what it holds. A non-finite update raises ``FloatingPointError`` before anything
    is written.

    :param q_rows: the ``(rows, n_actions)`` table, written in place
    :param visits: the visit counts of the same shape, incremented in place
    :param tiled: whether states are lists of active rows (tile coding)
    :param gamma: the discount factor
    :param stats: where the Huber loss of each TD error is added up
    :param trace_lambda: lambda of Watkins's Q(lambda); 0 is one-step Q-learning
    :param n_envs: the number of envs (each has its own traces)
    :param step_size: per-visit step sizes, or None to use the ``lr`` the loop passes
    :param traces: traces saved by a previous ``learn`` call, shape ``(n_envs, q_rows.size)``
    :return: the learner
    """
    if trace_lambda > 0.0:
        return WatkinsQLambda(q_rows, visits, tiled, gamma, stats, trace_lambda, n_envs, step_size, traces)
    cache = RowCache(q_rows)
    # The visit counts as Python ints too: a numpy scalar's read-add-write costs twice as much.
    counts = RowCache(visits.reshape(q_rows.shape))
    if tiled:
        update = _tile_update(q_rows, visits, cache, counts, gamma, stats, step_size)
        return Learner(_summed_values(cache), update)
    return Learner(cache.__getitem__, _grid_update(q_rows, visits, cache, counts, gamma, stats, step_size))


def _store_function(q_rows: np.ndarray) -> Callable[[float], float] | None:
    """How a float64 value is rounded to the table's dtype (None: it is stored as it is)."""
    return None if q_rows.dtype == np.float64 else _round_to_float32


def _round_to_float32(value: float) -> float:
    return float(np.float32(value))


def _summed_values(cache: RowCache) -> Callable[[list[int]], list[float]]:
    def values(rows: list[int]) -> list[float]:
        return [sum(column) for column in zip(*[cache[row] for row in rows], strict=True)]

    return values


def _grid_update(
    q_rows: np.ndarray,
    visits: np.ndarray,
    cache: RowCache,
    counts_of: RowCache,
    gamma: float,
    stats: TDStats,
    step_size: PerVisitStepSize | None,
) -> Callable[..., None]:
    n_actions = q_rows.shape[1]
    flat_q = q_rows.reshape(-1)
    flat_visits = visits.reshape(-1)
    store = _store_function(q_rows)
    isfinite = math.isfinite

    def update(env: int, row: int, action: int, reward: float, next_row: int | None, lr: float) -> None:
        values = cache[row]
        target = reward if next_row is None else reward + gamma * max(cache[next_row])
        delta = target - values[action]
        counts = counts_of[row]
        count = counts[action] + 1
        if step_size is not None:
            lr = step_size.at(count)
        new_value = values[action] + lr * delta
        if store is not None:
            new_value = store(new_value)
        if not isfinite(new_value):
            raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
        cell = row * n_actions + action
        values[action] = new_value
        flat_q[cell] = new_value
        counts[action] = count
        flat_visits[cell] = count
        stats.add(delta)

    return update


def _tile_update(
    q_rows: np.ndarray,
    visits: np.ndarray,
    cache: RowCache,
    counts_of: RowCache,
    gamma: float,
    stats: TDStats,
    step_size: PerVisitStepSize | None,
) -> Callable[..., None]:
    n_actions = q_rows.shape[1]
    flat_q = q_rows.reshape(-1)
    flat_visits = visits.reshape(-1)
    store = _store_function(q_rows)
    values_of = _summed_values(cache)
    isfinite = math.isfinite

    def update(
        env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        current = sum(cache[row][action] for row in rows)
        target = reward if next_rows is None else reward + gamma * max(values_of(next_rows))
        delta = target - current
        if not isfinite(delta):
            raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
        share = 1.0 / len(rows)  # the step size is split across tilings
        new_values, new_counts = [], []
        for row in rows:
            count = counts_of[row][action] + 1
            rate = (step_size.at(count) if step_size is not None else lr) * share
            new_value = cache[row][action] + rate * delta
            if store is not None:
                new_value = store(new_value)
            if not isfinite(new_value):  # before any write: a refused update leaves the table
                raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
            new_values.append(new_value)
            new_counts.append(count)
        for row, new_value, count in zip(rows, new_values, new_counts, strict=True):
            cell = row * n_actions + action
            cache[row][action] = flat_q[cell] = new_value
            counts_of[row][action] = flat_visits[cell] = count
        stats.add(delta)

    return update


class WatkinsQLambda(Learner):
    """Watkins's Q(lambda) with replacing traces, on a grid or on tiles (see the module docstring)."""

    def __init__(
        self,
        q_rows: np.ndarray,
        visits: np.ndarray,
        tiled: bool,
        gamma: float,
        stats: TDStats,
        trace_lambda: float,
        n_envs: int,
        step_size: PerVisitStepSize | None,
        traces: np.ndarray | None,
    ) -> None:
        super().__init__(self._values, self._update, traces=True)
        self._q_rows = q_rows
        self._flat_q = q_rows.reshape(-1)
        self._flat_visits = visits.reshape(-1)
        self._n_actions = q_rows.shape[1]
        self._tiled = tiled
        self._gamma = gamma
        self._decay = gamma * trace_lambda
        self._stats = stats
        self._step_size = step_size
        shape = (n_envs, self._flat_q.size)
        self._traces = np.zeros(shape) if traces is None or traces.shape != shape else traces.copy()
        # Per-visit step sizes of every entry, kept up to date for the entries that are visited.
        self._rates = None if step_size is None else step_size.at_array(self._flat_visits + 1)
        self._change = np.empty(self._flat_q.size)  # reused every step: no allocation per update
        self._float64 = q_rows.dtype == np.float64

    def _values(self, state: Any) -> list[float]:
        values = self._q_rows[state]
        return (values.sum(axis=0) if self._tiled else values).tolist()

    def _update(self, env: int, state: Any, action: int, reward: float, next_state: Any, lr: float) -> None:
        rows = state if self._tiled else (state,)
        n_actions = self._n_actions
        cells = [row * n_actions + action for row in rows]
        flat_q = self._flat_q
        current = float(flat_q[cells].sum())
        target = reward if next_state is None else reward + self._gamma * max(self._values(next_state))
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
            change[cells] = self._rates[cells] * scale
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
            at = self._step_size.at
            self._rates[cells] = [at(count + 1) for count in counts.tolist()]  # for the next update
        trace *= self._decay
        self._stats.add(delta)

    def after_action(self, env: int, greedy: bool) -> None:
        if not greedy:
            self._traces[env].fill(0.0)  # Watkins: an exploratory action ends the backup

    def end_episode(self, env: int) -> None:
        self._traces[env].fill(0.0)

    def trace_state(self) -> np.ndarray | None:
        return self._traces
