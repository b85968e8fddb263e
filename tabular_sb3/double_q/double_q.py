"""DoubleQ: Double Q-learning on two tables, acting on their mean."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np
from stable_baselines3.common.type_aliases import MaybeCallback

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.batched_family import BatchedDoubleQ
from tabular_sb3.tabular_q.batched_rule import BatchedQLearning
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.updates import QLearning, RowCache

__all__ = ["DoubleQ", "DoubleQLearning"]

SelfDoubleQ = TypeVar("SelfDoubleQ", bound="DoubleQ")


class DoubleQLearning(QLearning):
    """Double Q-learning's rule (van Hasselt, 2010). Each update picks table A or B with one draw
    of the model's stream, and the picked table learns the transition by Q-learning's update with
    the target ``r + gamma * Q_other(s', argmax_a Q_picked(s', a))`` (ties to the lowest action):
    one table chooses the next action and the other values it. The two share the visit counts.
    The acting table, ``q_rows``, holds their mean, written with every update.

    :param args: :class:`QLearning`'s arguments
    :param tables: the ``(2, rows, n_actions)`` tables A and B, written in place
    :param draw: a uniform draw in [0, 1) from the model's stream
    :param kwargs: :class:`QLearning`'s keyword arguments
    """

    def __init__(self, *args: Any, tables: np.ndarray, draw: Callable[[], float], **kwargs: Any) -> None:
        self._tables = tables
        self._draw = draw
        super().__init__(*args, **kwargs)

    def _two_tables(self) -> tuple[tuple[Any, ...], Callable[[], float]]:
        a, b = (RowCache(table) for table in self._tables)
        flat_a, flat_b = (table.reshape(-1) for table in self._tables)
        sides = ((a, flat_a, b, self._valued_by(a, b)), (b, flat_b, a, self._valued_by(b, a)))
        return sides, self._draw

    def _valued_by(self, own: RowCache, other: RowCache) -> Callable[[list[int]], float]:
        """The target's bootstrap when ``own`` learns: ``other``'s value of ``own``'s greedy next
        action (inlined by Q-learning's update on a grid, called under tile coding)."""
        own_values = self._make_values(own)

        def bootstrap(next_rows: list[int]) -> float:
            own_next = own_values(next_rows)
            best = own_next.index(max(own_next))
            return sum(other[row][best] for row in next_rows)

        return bootstrap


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
