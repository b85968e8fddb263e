"""The vector path's batched rules of the family: Expected SARSA, SARSA and Double Q-learning.

Each is :class:`~tabular_sb3.tabular_q.batched_rule.BatchedQLearning` with another bootstrap (the
value each transition's target bootstraps from), so the duplicate rule, the per-visit step sizes,
the losses, the refusal of non-finite updates and the ``real`` masks are Q-learning's, written once.
They run on numpy only: the numba kernels are Q-learning's.

- :class:`BatchedExpectedSARSA`: the epsilon-greedy expectation of the next row.
- :class:`BatchedSARSA`: the value of the action each env takes next; the batch waits for it.
- :class:`BatchedDoubleQ`: two tables, one picked per transition by a draw of the model's stream.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.batched_rule import BatchedQLearning
from tabular_sb3.tabular_q.td_stats import TDStats

__all__ = ["BatchedDoubleQ", "BatchedExpectedSARSA", "BatchedSARSA", "expected_values"]


def expected_values(values: np.ndarray, epsilon: float) -> np.ndarray:
    """Each row's value under the epsilon-greedy policy, ``(1 - epsilon) * max + epsilon * mean``,
    as a new float64 array (ties need no counting: the greedy ones share ``1 - epsilon`` and all
    have the best value). The sum runs over the actions in order, as
    :func:`~tabular_sb3.tabular_q.updates.expected_value` adds them, so the two agree bit for bit.

    :param values: the ``(batch, n_actions)`` action values
    :param epsilon: the probability of a random action
    """
    values = np.asarray(values, dtype=np.float64)
    best = values.max(axis=1)
    total = values[:, 0].copy()
    for action in range(1, values.shape[1]):
        total += values[:, action]
    total /= values.shape[1]
    total *= epsilon
    best *= 1.0 - epsilon
    best += total
    return best


class BatchedExpectedSARSA(BatchedQLearning):
    """Expected SARSA's batched rule: ``Q(s, a) += lr * mean_i(r_i + gamma * E[Q(s'_i, A)] - Q(s, a))``,
    the expectation under the epsilon-greedy policy at the current epsilon (:func:`expected_values`).

    :param policy: the policy whose ``q_table`` and ``visits`` are updated in place
    :param gamma: the discount factor
    :param stats: where the Huber loss of the TD errors is added up
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`update`
    :param n_envs: the number of envs
    :param epsilon: the current probability of a random action
    """

    def __init__(
        self,
        policy: Any,
        gamma: float,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        n_envs: int = 1,
        *,
        epsilon: Callable[[], float],
    ) -> None:
        super().__init__(policy, gamma, stats, step_size, n_envs, compiled=False)
        self._epsilon = epsilon

    def _bootstrap(self, next_rows: np.ndarray) -> np.ndarray:
        return expected_values(self._q_rows.take(next_rows, axis=0), self._epsilon())


class _Batch:
    """A batch of transitions waiting for the next actions (:class:`BatchedSARSA`)."""

    def __init__(self, cells: np.ndarray, rewards: np.ndarray, next_rows: np.ndarray, lr: float) -> None:
        self.cells, self.rewards, self.next_rows, self.lr = cells, rewards, next_rows, lr
        self.terminated = np.zeros(len(cells), dtype=np.bool_)
        self.next_values = np.zeros(len(cells), dtype=np.float64)  # known ones: episode ends
        self.real: np.ndarray | None = None
        self.waits = np.zeros(len(cells), dtype=np.bool_)  # the ones bootstrapping from Q(s', a')


class BatchedSARSA(BatchedQLearning):
    """SARSA's batched rule: ``Q(s, a) += lr * mean_i(r_i + gamma * Q(s'_i, a'_i) - Q(s, a))``, with
    ``a'_i`` the action env ``i`` takes next.

    :meth:`update` keeps the batch waiting; the loop's next choice of actions, given to
    :meth:`after_actions`, learns it, from the table before that update (the actions were chosen
    from it too), as one-env SARSA does. An episode's last transition needs no next action: no
    bootstrap when it terminated, the epsilon-greedy expectation at its last observation (at the
    epsilon of its step) when a time limit truncated it. When ``learn`` returns, :meth:`finish`
    learns those, and :meth:`pending_state` gives the transitions still waiting, which the model
    keeps (and saves) for the first actions of a next ``learn(reset_num_timesteps=False)``; any
    other next call learns them with the expectation first.

    :param policy: the policy whose ``q_table`` and ``visits`` are updated in place
    :param gamma: the discount factor
    :param stats: where the Huber loss of the TD errors is added up
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`update`
    :param n_envs: the number of envs
    :param epsilon: the current probability of a random action
    :param pending: the transitions the last ``learn`` call left waiting, one entry per env (None
        or ``(rows, action, reward, next_rows, lr)``, as one-env SARSA keeps them)
    :param resumed: whether this call continues their episodes (else they take the expectation)
    """

    hooks_choice = True

    def __init__(
        self,
        policy: Any,
        gamma: float,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        n_envs: int = 1,
        *,
        epsilon: Callable[[], float],
        pending: list[Any] | None = None,
        resumed: bool = False,
    ) -> None:
        super().__init__(policy, gamma, stats, step_size, n_envs, compiled=False)
        self._epsilon = epsilon
        self._n_actions = self._q_rows.shape[1]
        self._batch = self._restore(pending, n_envs)
        if not resumed:
            self.after_actions(None)

    def update(
        self,
        cells: np.ndarray,
        rewards: np.ndarray,
        next_rows: np.ndarray,
        terminated: np.ndarray,
        lr: float,
        real: np.ndarray | None = None,
        n_real: int | None = None,
        dones: np.ndarray | None = None,
    ) -> None:
        """Keep a batch waiting for the next actions (:meth:`BatchedQLearning.update`'s arguments).

        ``dones`` tells the episodes' last transitions (default: the terminated ones).
        """
        # Copies: the env may write its next observations into the arrays these view.
        batch = _Batch(cells.copy(), rewards.copy(), np.array(next_rows), lr)
        ended = terminated if dones is None else dones
        batch.terminated[...] = terminated
        batch.real = None if real is None else real.copy()
        batch.waits = ~ended if real is None else real & ~ended
        truncated = ended & ~terminated
        if real is not None:
            truncated &= real
        if truncated.any():
            rows = batch.next_rows[truncated]
            batch.next_values[truncated] = expected_values(self._q_rows.take(rows, axis=0), self._epsilon())
        self._batch = batch

    def after_actions(self, chosen: np.ndarray | None) -> None:
        """Learn the waiting batch, bootstrapping from the actions just chosen (one per env, from 0;
        None: the epsilon-greedy expectation)."""
        batch, self._batch = self._batch, None  # a refused batch is dropped, not retried
        if batch is None:
            return
        self._learn_batch(batch, batch.real, chosen)

    def _learn_batch(self, batch: _Batch, real: np.ndarray | None, chosen: np.ndarray | None) -> None:
        waits = batch.waits if real is None else batch.waits & real
        next_values = batch.next_values.copy()
        if waits.any():
            following = batch.next_rows[waits]
            if chosen is None:
                next_values[waits] = expected_values(self._q_rows.take(following, axis=0), self._epsilon())
            else:
                next_values[waits] = self._flat_q.take(following * self._n_actions + chosen[waits])
        n_real = len(batch.cells) if real is None else int(np.count_nonzero(real))
        if n_real:
            self._learn_targets(
                batch.cells, batch.rewards, next_values, batch.terminated, batch.lr, real, n_real
            )

    def finish(self) -> None:
        """``learn`` returns: learn the waiting episodes' last transitions, keep the others waiting."""
        batch, self._batch = self._batch, None
        if batch is None:
            return
        now = ~batch.waits if batch.real is None else batch.real & ~batch.waits
        self._learn_batch(batch, now, None)
        if batch.waits.any():
            batch.real = batch.waits
            self._batch = batch

    def pending_state(self) -> list[Any] | None:
        """The transitions waiting for their next action, one entry per env (None: none wait)."""
        batch = self._batch
        if batch is None or not batch.waits.any():
            return None
        waiting: list[Any] = [None] * len(batch.cells)
        for env in np.flatnonzero(batch.waits).tolist():
            row, action = divmod(int(batch.cells[env]), self._n_actions)
            reward, following = float(batch.rewards[env]), int(batch.next_rows[env])
            waiting[env] = ([row], action, reward, [following], float(batch.lr))
        return waiting

    def _restore(self, pending: list[Any] | None, n_envs: int) -> _Batch | None:
        """The batch of the transitions a previous call left waiting (in one-env SARSA's form)."""
        if not pending or len(pending) != n_envs or all(entry is None for entry in pending):
            return None
        batch = _Batch(
            np.zeros(n_envs, dtype=np.int64), np.zeros(n_envs), np.zeros(n_envs, dtype=np.int64), 0.0
        )
        for env, entry in enumerate(pending):
            if entry is not None:
                rows, action, reward, following, batch.lr = entry  # the entries of one step share lr
                batch.cells[env] = rows[0] * self._n_actions + action
                batch.rewards[env], batch.next_rows[env], batch.waits[env] = reward, following[0], True
        batch.real = batch.waits.copy()
        return batch


class BatchedDoubleQ(BatchedQLearning):
    """Double Q-learning's batched rule on the stacked tables A and B.

    Each transition picks A or B with a uniform draw ``u`` of the model's generator (A when
    ``u < 0.5``, as the one-env rule), all of a batch's in one ``rng.random(n_envs)`` call made after
    the batch's actions were chosen (a non-transition's draw is drawn too, and unused). The picked
    table's entry moves towards ``r + gamma * Q_other(s', argmax_a Q_picked(s', a))`` (ties to the
    lowest action), with the duplicate rule per (table, entry); ``q_table``, which the explorer
    acts on, is rewritten to the tables' mean for the entries updated. Visits count the pair's,
    whichever table moved, and per-visit step sizes read them.

    :param policy: the policy whose ``q_table`` (the mean) and ``visits`` are updated in place
    :param gamma: the discount factor
    :param stats: where the Huber loss of the TD errors is added up
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`update`
    :param n_envs: the number of envs
    :param tables: the ``(2, rows, n_actions)`` tables A and B, written in place
    :param rng: the model's generator
    """

    def __init__(
        self,
        policy: Any,
        gamma: float,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        n_envs: int = 1,
        *,
        tables: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        super().__init__(policy, gamma, stats, step_size, n_envs, compiled=False)
        self._tables, self._rng = tables, rng
        self._pair_cells = self._n_cells
        self._flat_mean, self._flat_a, self._flat_b = (
            self._flat_q,
            tables[0].reshape(-1),
            tables[1].reshape(-1),
        )
        # The entries written are the stacked tables', A's then B's, grouped per entry.
        self._flat_q = tables.reshape(-1)
        self._n_cells = self._flat_q.size
        self._dense = False

    def update(
        self,
        cells: np.ndarray,
        rewards: np.ndarray,
        next_rows: np.ndarray,
        terminated: np.ndarray,
        lr: float,
        real: np.ndarray | None = None,
        n_real: int | None = None,
        dones: np.ndarray | None = None,
    ) -> None:
        """Learn from a batch of transitions (:meth:`BatchedQLearning.update`'s arguments)."""
        if len(cells) == 0:
            return
        if n_real is None:
            n_real = len(cells) if real is None else int(np.count_nonzero(real))
        picked = np.greater_equal(self._rng.random(len(cells)), 0.5).astype(np.intp)  # 0: A, 1: B
        best = self._tables[picked, next_rows].argmax(axis=1)  # the lowest index among ties
        next_values = self._tables[1 - picked, next_rows, best].astype(np.float64)
        self._learn_targets(
            cells + picked * self._pair_cells, rewards, next_values, terminated, lr, real, n_real
        )
        written = cells if real is None else cells[real]
        mean = np.add(self._flat_a.take(written), self._flat_b.take(written), dtype=np.float64)
        mean *= 0.5
        self._flat_mean[written] = mean

    def _visits_before(self, cells: np.ndarray) -> np.ndarray:
        return self._flat_visits.take(cells % self._pair_cells)

    def _count_visits(self, entries: np.ndarray, counts: np.ndarray) -> None:
        # A's and B's entries of one pair may both move in a batch: unbuffered adds.
        np.add.at(self._flat_visits, entries % self._pair_cells, counts)

    def _refuse(
        self, cells: np.ndarray, new_values: np.ndarray, delta: np.ndarray, rewards: np.ndarray
    ) -> None:
        bad = np.flatnonzero(~np.isfinite(new_values))
        if len(bad):  # else finite tables whose sum overflowed
            first = int(bad[0])
            table, entry = divmod(int(cells[first]), self._pair_cells)
            raise ValueError(
                f"non-finite TD update of q_table_{'ab'[table]} entry {entry}: "
                f"reward={float(rewards[first])}, TD error={float(delta[first])}; "
                "the tables were left as they were before this batch"
            )
