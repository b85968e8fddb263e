"""TabularSARSA: on-policy TD control, whose target is the value of the next action taken.

SARSA (Rummery & Niranjan, 1994) moves ``Q(s, a)`` towards ``r + gamma * Q(s', a')``, ``a'`` the
action the agent takes next. So a transition waits until ``a'`` is chosen (from the table before
the update, as in Sutton & Barto's pseudocode). An episode's last transition needs no ``a'``: no
bootstrap when it terminated, and at a time-limit truncation the epsilon-greedy expectation at
``s'``, since no next action of that episode will be taken. :class:`SARSA` is the rule of the SB3
path (SARSA(lambda) with traces), :class:`BatchedSARSA` the vector path's.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from tabular_sb3.common.masks import masked_expected_values
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import (
    BatchedEpsilonGreedy,
    EpsilonGreedy,
    expected_value,
    expected_values,
)
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule

__all__ = ["SARSA", "BatchedSARSA", "TabularSARSA"]

#: A transition waiting for its next action: ``(rows, action, reward, next_rows, lr)``.
Waiting = tuple[list[int], int, float, list[int], float]


class SARSA(TDRule):
    """SARSA's rule on the SB3 path: each env's last transition waits for its next action.

    With a trace write (``trace_lambda > 0``) it is SARSA(lambda) with replacing traces, which are
    not cut after exploratory actions: SARSA follows its own policy.
    """

    hooks_choice = True

    def __init__(self, model: TabularAlgorithm, explorer: EpsilonGreedy, write: ScalarWrite) -> None:
        super().__init__(model, explorer, write)
        self._next_action: int | None = None
        self.waiting: list[Waiting | None] = [None] * model.n_envs

    def target(self, reward: float, next_rows: list[int]) -> float:
        if self._next_action is None:  # no next action of this episode: the expectation
            return reward + self.gamma * expected_value(self.bootstrap_values(next_rows), self.epsilon())
        return reward + self.gamma * self.values(next_rows)[self._next_action]

    def start(self) -> None:
        """Keep waiting what a previous call left if this one continues its episodes; else learn
        it with the expectation (its episodes will not go on)."""
        saved = self.model._pending_updates or []
        if self.model._continues_episode and len(saved) == len(self.waiting):
            self.waiting[:] = saved
            return
        self._next_action = None
        for env, transition in enumerate(saved):
            if transition is not None:
                self.learn_final(env if env < len(self.waiting) else 0, *transition)

    def learn(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        self.waiting[env] = (rows, action, reward, next_rows, lr)  # type: ignore[assignment]

    def learn_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        self._next_action = None
        super().learn_final(env, rows, action, reward, next_rows, lr)

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None) -> None:
        """Learn the waiting transitions, from the actions just chosen."""
        waiting = self.waiting
        for env, transition in enumerate(waiting):
            if transition is not None:
                self._next_action = None if chosen is None else chosen[env]
                TDRule.learn(self, env, *transition)  # at once, as the base rule learns
                waiting[env] = None

    def pending_state(self) -> list[Any] | None:
        return self.waiting if any(transition is not None for transition in self.waiting) else None


class _Batch:
    """A batch of transitions waiting for the next actions (:class:`BatchedSARSA`)."""

    def __init__(self, cells: np.ndarray, rewards: np.ndarray, next_rows: np.ndarray, lr: float) -> None:
        self.cells, self.rewards, self.next_rows, self.lr = cells, rewards, next_rows, lr
        self.terminated = np.zeros(len(cells), dtype=np.bool_)
        self.next_values = np.zeros(len(cells), dtype=np.float64)  # known ones: episode ends
        self.real: np.ndarray | None = None
        self.waits = np.zeros(len(cells), dtype=np.bool_)  # the ones bootstrapping from Q(s', a')
        self.masks: np.ndarray | None = None  # the next states' valid actions, when masked


class BatchedSARSA(TDRule):
    """SARSA's rule on the vector path: ``Q(s, a) += lr * mean_i(r_i + gamma * Q(s'_i, a'_i) - Q(s, a))``.

    A batch waits for the loop's next choice of actions (:meth:`after_actions`), which learns it
    from the table before that update, as one-env SARSA does. When ``learn`` returns,
    :meth:`finish` learns the episodes' last transitions, and the others stay waiting (kept and
    saved in one-env SARSA's form, for the first actions of a next ``learn(reset_num_timesteps=False)``).
    """

    hooks_choice = True
    batch: BatchedWrite

    def __init__(self, model: TabularAlgorithm, explorer: BatchedEpsilonGreedy, write: BatchedWrite) -> None:
        super().__init__(model, explorer, write)
        self._n_actions = self.q_rows.shape[1]
        self._batch: _Batch | None = None

    def start(self) -> None:
        """Restore the transitions a previous call left waiting; learn them with the expectation
        unless this call continues their episodes."""
        self._batch = self._restore(self.model._pending_updates)
        if self._batch is not None and not (
            self.model._continues_episode and len(self._batch.cells) == self.model.n_envs
        ):
            self.after_actions(None, None)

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
        # Copies: the env may write its next observations into the arrays these view.
        batch = _Batch(cells.copy(), rewards.copy(), np.array(next_rows), lr)
        batch.terminated[...] = terminated
        batch.real = None if real is None else real.copy()
        batch.waits = ~dones if real is None else real & ~dones
        batch.masks = None if self.next_masks is None else self.next_masks.copy()
        truncated = dones & ~terminated
        if real is not None:
            truncated &= real
        if truncated.any():
            rows = batch.next_rows[truncated]
            batch.next_values[truncated] = self._expected(rows, batch.masks, truncated)
        self._batch = batch

    def after_actions(self, chosen: Any, greedy: list[bool] | None) -> None:
        """Learn the waiting batch from the actions just chosen (None: the expectation)."""
        batch, self._batch = self._batch, None  # a refused batch is dropped, not retried
        if batch is not None:
            self._learn(batch, batch.real, chosen)

    def _learn(self, batch: _Batch, real: np.ndarray | None, chosen: np.ndarray | None) -> None:
        waits = batch.waits if real is None else batch.waits & real
        next_values = batch.next_values.copy()
        if waits.any():
            following = batch.next_rows[waits]
            if chosen is None:
                next_values[waits] = self._expected(following, batch.masks, waits)
            else:
                next_values[waits] = self.q_rows.reshape(-1).take(following * self._n_actions + chosen[waits])
        n_real = len(batch.cells) if real is None else int(np.count_nonzero(real))
        if n_real:
            targets = batch.rewards + self.gamma * next_values
            self.batch.write(batch.cells, targets, batch.rewards, batch.terminated, batch.lr, real, n_real)

    def _expected(self, rows: np.ndarray, masks: np.ndarray | None, which: np.ndarray) -> np.ndarray:
        """The epsilon-greedy expectation at ``rows`` (over the valid actions of ``masks[which]``)."""
        values = self.q_rows.take(rows, axis=0)
        if masks is None:
            return expected_values(values, self.epsilon())
        return masked_expected_values(values, self.epsilon(), masks[which])

    def finish(self) -> None:
        """``learn`` returns: learn the waiting episodes' last transitions, keep the others waiting."""
        batch, self._batch = self._batch, None
        if batch is None:
            return
        now = ~batch.waits if batch.real is None else batch.real & ~batch.waits
        self._learn(batch, now, None)
        if batch.waits.any():
            batch.real = batch.waits
            self._batch = batch

    def pending_state(self) -> list[Any] | None:
        """The transitions waiting for their next action, one entry per env, in one-env SARSA's form."""
        batch = self._batch
        if batch is None or not batch.waits.any():
            return None
        waiting: list[Any] = [None] * len(batch.cells)
        for env in np.flatnonzero(batch.waits).tolist():
            row, action = divmod(int(batch.cells[env]), self._n_actions)
            reward, following = float(batch.rewards[env]), int(batch.next_rows[env])
            waiting[env] = ([row], action, reward, [following], float(batch.lr))
        return waiting

    def _restore(self, pending: list[Any] | None) -> _Batch | None:
        """The batch of the transitions a previous call left waiting (in one-env SARSA's form)."""
        if not pending or all(entry is None for entry in pending):
            return None
        n = len(pending)
        batch = _Batch(np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=np.int64), 0.0)
        for env, entry in enumerate(pending):
            if entry is not None:
                rows, action, reward, following, batch.lr = entry  # the entries of one step share lr
                batch.cells[env] = rows[0] * self._n_actions + action
                batch.rewards[env], batch.next_rows[env], batch.waits[env] = reward, following[0], True
        batch.real = batch.waits.copy()
        return batch


class TabularSARSA(TabularAlgorithm):
    """SARSA (Rummery & Niranjan, 1994) on a table, as a Stable-Baselines3 algorithm.

    TabularQ's interface with an on-policy target, the value of the next action actually taken:
    the same arguments, presets, callbacks, logger keys, ``predict`` and save format. With
    ``trace_lambda > 0`` it is SARSA(lambda) with replacing traces.

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import TabularSARSA
    >>> model = TabularSARSA("CliffWalking-v1", seed=0).learn(2_000)
    """

    algorithm_name: ClassVar[str] = "sarsa"
    supports_traces: ClassVar[bool] = True

    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        if isinstance(write, BatchedWrite):
            return BatchedSARSA(self, explorer, write)  # type: ignore[arg-type]
        return SARSA(self, explorer, write)  # type: ignore[arg-type]
