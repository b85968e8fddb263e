"""DoubleQ: Double Q-learning on two tables, acting on their mean.

Double Q-learning (van Hasselt, 2010) keeps two tables, A and B. Each transition teaches one of
them, picked at random; the picked table chooses the next action and the other one values it::

    Q_A(s, a) += lr * (r + gamma * Q_B(s', argmax_a' Q_A(s', a')) - Q_A(s, a))

which removes Q-learning's maximization bias. ``q_table``, which the explorer and ``predict`` act
on, holds the tables' mean. Both tables share the visit counts (a pair's, whichever table moved).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from tabular_sb3.common import masks
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy, EpsilonGreedy
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule
from tabular_sb3.common.tabular.td_write import StepWrite

__all__ = ["BatchedDoubleQLearning", "DoubleQ", "DoubleQLearning"]


class DoubleQLearning(TDRule):
    """Double Q-learning's rule on the SB3 path: one draw of the model's stream picks the table a
    transition teaches (A when it is below 0.5)."""

    table: StepWrite

    def __init__(self, model: DoubleQ, explorer: EpsilonGreedy, write: StepWrite) -> None:
        super().__init__(model, explorer, write)
        shape = self.q_rows.shape
        self.a, self.b = write.on(model.q_table_a.reshape(shape)), write.on(model.q_table_b.reshape(shape))
        self.draw = explorer.draw
        #: How each table's values of a next state are read for its argmax (masked: valid only).
        self.a_values: Callable[[list[int]], list[float]] = self.a.values
        self.b_values: Callable[[list[int]], list[float]] = self.b.values

    def use_masks(self) -> None:
        super().use_masks()
        self.a_values, self.b_values = masks.masked_out(self.a.values), masks.masked_out(self.b.values)

    def learn(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        """Teach the picked table the transition (``next_rows`` None: it terminated), then set the
        acting table's entries to the two tables' mean."""
        if self.draw() < 0.5:
            own, other, own_values = self.a, self.b, self.a_values
        else:
            own, other, own_values = self.b, self.a, self.b_values
        if next_rows is None:
            target = reward
        else:
            next_values = own_values(next_rows)
            target = reward + self.gamma * other.values(next_rows)[next_values.index(max(next_values))]
        own.write(env, rows, action, target, lr, next_rows)
        for row in rows:  # the acting table holds the mean, halved first where the sum overflows
            mine, theirs = own.rows[row][action], other.rows[row][action]
            mean = (mine + theirs) * 0.5
            self.table.put(row, action, mean if math.isfinite(mean) else mine * 0.5 + theirs * 0.5)

    def learn_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        self.learn(env, rows, action, reward, next_rows, lr)  # None: no bootstrap; no traces to end


class BatchedDoubleQLearning(TDRule):
    """Double Q-learning's rule on the vector path, on the stacked tables A and B.

    Each transition picks A or B with a uniform draw of the model's generator (A below 0.5, as
    the SB3 path's rule), all of a batch's in one ``rng.random(n_envs)`` call made after its actions
    were chosen; the duplicate rule applies per (table, entry).
    """

    batch: BatchedWrite

    def __init__(self, model: DoubleQ, explorer: BatchedEpsilonGreedy, write: BatchedWrite) -> None:
        super().__init__(model, explorer, write)
        shape = self.q_rows.shape
        # The rule writes a stacked copy; the model's attributes become views of it.
        self.tables = np.stack([model.q_table_a.reshape(shape), model.q_table_b.reshape(shape)])
        model.q_table_a, model.q_table_b = (table.reshape(model.q_table.shape) for table in self.tables)
        # The write of the two stacked tables is the rule's batch write (the loop flushes its losses).
        self.batch = write.on(self.tables, ("q_table_a", "q_table_b"))
        self._rng = model._rng
        self._pair_cells = self.q_rows.size

    def learn_batch(
        self,
        cells: np.ndarray,
        rewards: np.ndarray,
        next_rows: np.ndarray,
        terminated: np.ndarray,
        dones: np.ndarray,
        real: np.ndarray | None,
        n_real: int,
        lr: float,
    ) -> None:
        picked = np.greater_equal(self._rng.random(len(cells)), 0.5).astype(np.intp)  # 0: A, 1: B
        next_values = self.tables[picked, next_rows]
        if self.next_masks is not None:  # the argmax over the valid actions
            next_values = np.where(self.next_masks, next_values, -np.inf)
        best = next_values.argmax(axis=1)  # the lowest index among ties
        targets = rewards + self.gamma * self.tables[1 - picked, next_rows, best].astype(np.float64)
        self.batch.write(cells + picked * self._pair_cells, targets, rewards, terminated, lr, real, n_real)
        written = cells if real is None else cells[real]
        a, b = self.tables[0].reshape(-1).take(written), self.tables[1].reshape(-1).take(written)
        means = np.add(a, b, dtype=np.float64)
        means *= 0.5
        if not np.isfinite(means).all():
            means = np.add(a * 0.5, b * 0.5, dtype=np.float64)
        self.q_rows.reshape(-1)[written] = means


class DoubleQ(TabularAlgorithm):
    """Double Q-learning on a table, as a Stable-Baselines3 algorithm.

    Two tables, ``q_table_a`` and ``q_table_b``, learn from alternate halves of the transitions
    (picked at random); ``q_table``, which ``predict`` and the explorer act on, is their mean. It
    takes TabularQ's arguments, presets, callbacks, logger keys, ``predict`` and save format (both
    tables are saved), except eligibility traces (an explicit ``trace_lambda > 0`` is refused, a
    preset's is dropped).

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import DoubleQ
    >>> model = DoubleQ("CliffWalking-v1", seed=0).learn(2_000)
    """

    algorithm_name: ClassVar[str] = "double_q"
    extra_tables: ClassVar[tuple[str, ...]] = ("q_table_a", "q_table_b")
    q_table_a: np.ndarray
    q_table_b: np.ndarray

    def _setup_model(self) -> None:
        super()._setup_model()
        self.q_table_a = self.policy.q_table.copy()
        self.q_table_b = self.policy.q_table.copy()

    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        if isinstance(write, BatchedWrite):
            return BatchedDoubleQLearning(self, explorer, write)  # type: ignore[arg-type]
        return DoubleQLearning(self, explorer, write)  # type: ignore[arg-type]

    @classmethod
    def _check_extra_tables(cls, tables: dict[str, Any]) -> None:
        """Refuse a file whose ``q_table`` is not the mean of its two tables (as learning writes it)."""
        a, b = tables["q_table_a"].astype(np.float64), tables["q_table_b"].astype(np.float64)
        expected = np.where(np.isfinite(a + b), (a + b) * 0.5, a * 0.5 + b * 0.5)
        found = tables["q_table"].astype(np.float64)
        if not np.allclose(found, expected, rtol=1e-6, atol=1e-12):
            worst = np.unravel_index(int(np.argmax(np.abs(found - expected))), found.shape)
            raise ValueError(
                "q_table must be the mean of q_table_a and q_table_b, but at "
                f"{tuple(int(i) for i in worst)} it "
                f"holds {found[worst]} where their mean is {expected[worst]}"
            )
