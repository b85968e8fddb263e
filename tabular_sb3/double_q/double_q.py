"""DoubleQ: Double Q-learning on two tables, acting on their mean."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np
from stable_baselines3.common.type_aliases import MaybeCallback

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.batched_family import BatchedDoubleQ
from tabular_sb3.tabular_q.batched_rule import BatchedQLearning
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.updates import LOSS_BLOCK, QLearning, RowCache, round_to_float32

__all__ = ["DoubleQ", "DoubleQLearning"]

SelfDoubleQ = TypeVar("SelfDoubleQ", bound="DoubleQ")


class DoubleQLearning(QLearning):
    """Double Q-learning's rule (van Hasselt, 2010). Each update picks table A or B with one draw
    of the model's stream; the picked table moves towards ``r + gamma * Q_other(s', argmax_a
    Q_picked(s', a))`` (ties to the lowest action), so one table chooses the next action and the
    other values it. The acting table, ``q_rows``, holds their mean, written with every update.

    :param args: :class:`QLearning`'s arguments
    :param tables: the ``(2, rows, n_actions)`` tables A and B, written in place
    :param draw: a uniform draw in [0, 1) from the model's stream
    :param kwargs: :class:`QLearning`'s keyword arguments
    """

    def __init__(self, *args: Any, tables: np.ndarray, draw: Callable[[], float], **kwargs: Any) -> None:
        self._tables = tables
        self._draw = draw
        super().__init__(*args, **kwargs)

    def _make_update(self, cache: RowCache, counts_of: RowCache) -> Callable[..., None]:
        flat_q, flat_visits, n_actions, gamma = self._flat_q, self._flat_visits, self._n_actions, self._gamma
        rates = None if self._step_size is None else self._step_size.rates()
        rounding = None if self._q_rows.dtype == np.float64 else round_to_float32
        halves = [RowCache(table) for table in self._tables]
        flats = [table.reshape(-1) for table in self._tables]
        draw, stats, isfinite, one_row = self._draw, self._stats, math.isfinite, self._one_row
        pending = stats.pending

        def update(
            env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
        ) -> None:
            picked = 0 if draw() < 0.5 else 1
            own, other, own_flat = halves[picked], halves[1 - picked], flats[picked]
            if next_rows is None:
                target = reward
            elif one_row:  # a grid's row is its values
                own_next = own[next_rows[0]]
                target = reward + gamma * other[next_rows[0]][own_next.index(max(own_next))]
            else:
                own_next = [sum(column) for column in zip(*[own[row] for row in next_rows], strict=True)]
                best = own_next.index(max(own_next))
                target = reward + gamma * sum(other[row][best] for row in next_rows)
            delta = target - (own[rows[0]][action] if one_row else sum(own[row][action] for row in rows))
            share = 1.0 / len(rows)  # the step size is split across tilings
            written = []
            for row in rows:  # checked before any write: a refused update leaves the tables as they were
                count = counts_of[row][action] + 1
                if rates is None:
                    value = own[row][action] + lr * share * delta
                else:
                    rate = rates[count]
                    stats.rate_sum += rate
                    value = own[row][action] + rate * share * delta
                value = value if rounding is None else rounding(value)
                if not isfinite(value):
                    raise FloatingPointError(f"reward={reward}, TD target={target}, TD error={delta}")
                written.append((row, value, count))
            for row, value, count in written:
                cell = row * n_actions + action
                own[row][action] = own_flat[cell] = value
                mean = (halves[0][row][action] + halves[1][row][action]) * 0.5
                cache[row][action] = flat_q[cell] = mean if rounding is None else rounding(mean)
                counts_of[row][action] = flat_visits[cell] = count
            pending.append(delta)
            if len(pending) >= LOSS_BLOCK:
                stats.flush()

        return update


class DoubleQ(TabularQ):
    """Double Q-learning on a table, as a Stable-Baselines3 algorithm.

    Two tables, ``q_table_a`` and ``q_table_b``, learn from alternate halves of the transitions
    (picked at random), which removes Q-learning's maximization bias. ``q_table``, which
    ``predict`` and the explorer act on, is their mean. It takes TabularQ's arguments, presets,
    callbacks, logger keys, ``predict`` and save format (both tables are saved), except
    eligibility traces: an explicit ``trace_lambda > 0`` is refused, and a preset's is not applied.
    The per-visit step size counts the visits of a pair, whichever table they updated.

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import DoubleQ
    >>> model = DoubleQ("CliffWalking-v1", seed=0).learn(2_000)
    """

    algorithm_name: ClassVar[str] = "double_q"
    batched_rule: ClassVar[bool] = True
    supports_traces: ClassVar[bool] = False
    extra_tables: ClassVar[tuple[str, ...]] = ("q_table_a", "q_table_b")
    q_table_a: np.ndarray
    q_table_b: np.ndarray

    def _setup_model(self) -> None:
        super()._setup_model()
        self.q_table_a = self.policy.q_table.copy()
        self.q_table_b = self.policy.q_table.copy()

    def _make_rule(
        self, n_envs: int, step_size: PerVisitStepSize | None, explorer: EpsilonGreedy
    ) -> QLearning:
        shape = self.policy.q_rows.shape
        tables = np.stack([self.q_table_a.reshape(shape), self.q_table_b.reshape(shape)])
        rule = DoubleQLearning(**self._rule_arguments(step_size), tables=tables, draw=explorer.draw)
        # The rule writes the stacked copy; these views make the model's attributes that copy.
        self.q_table_a = tables[0].reshape(self.q_table_a.shape)
        self.q_table_b = tables[1].reshape(self.q_table_b.shape)
        return rule

    def learn(
        self: SelfDoubleQ,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DoubleQ",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDoubleQ:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )

    def _make_batched_rule(self, step_size: PerVisitStepSize | None, n_envs: int) -> BatchedQLearning:
        """The vector path's Double Q (:class:`BatchedDoubleQ`), its picks drawn from the model's
        generator after each batch's actions."""
        tables = np.stack([self.q_table_a, self.q_table_b]).reshape(2, *self.policy.q_rows.shape)
        # The rule writes the stacked copy; the model's attributes become views of it.
        self.q_table_a, self.q_table_b = (table.reshape(self.q_table.shape) for table in tables)
        arguments = (self.policy, self.gamma, self._td_stats, step_size, n_envs)
        return BatchedDoubleQ(*arguments, tables=tables, rng=self._rng)
