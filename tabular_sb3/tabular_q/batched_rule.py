"""The vector loop's batched Q-learning rule and explorer: a batch of envs in a few numpy calls
(or the :mod:`~tabular_sb3.kernels` with numba, the same rule bit for bit).

**The duplicate rule.** Several envs can take the same action in the same state in one batch.
Applying ``lr * TD error`` once per env would move that entry by up to ``n_envs`` times the step
size, and diverges. Instead every TD error of a batch is computed from the table as it was before
the batch, and each distinct (state, action) entry moves once, by the step size times the **mean**
of its TD errors: ``Q(s, a) += lr * mean_i(delta_i)``. Its visit count grows by the number of envs
that took it. With a :class:`~tabular_sb3.schedules.PerVisitStepSize` the step size is that of the
entry's next visit, ``initial / (n + 1) ** power``, ``n`` counting its visits before the batch.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tabular_sb3.common import kernels
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.updates import TDStats

__all__ = ["BatchedEpsilonGreedy", "BatchedQLearning"]

# Up to this many table entries, a batch is learned with a few operations on the whole table (see
# BatchedQLearning); above it, by sorting the batch's entries, whose cost does not grow with the table.
_DENSE_CELLS = 4_096
# TD errors are buffered for this many vector steps before their Huber losses are added up.
_LOSS_BLOCK_STEPS = 64
# No exploration draws, when epsilon is 0.
_NO_DRAWS = np.zeros(0, dtype=np.float64)


class BatchedEpsilonGreedy:
    """Epsilon-greedy actions for a batch of states, ties broken at random, from ``rng``.

    Each env first draws one uniform number ``u``: it explores when ``u < epsilon``, and then takes
    action ``floor(u / epsilon * n_actions)``, which given ``u < epsilon`` is uniform. The others
    act greedily; their ties (common in a zero-initialised table, rare later) take more draws: one
    per tied env with two actions, one per (env, action) of the batch with more.

    :param q_rows: the ``(n_states, n_actions)`` table
    :param rng: the model's generator
    :param n_envs: the batch size
    :param compiled: use :mod:`~tabular_sb3.kernels` (default: when numba is installed)
    """

    def __init__(
        self, q_rows: np.ndarray, rng: np.random.Generator, n_envs: int, compiled: bool | None = None
    ) -> None:
        self._q_rows = q_rows
        self._rng = rng
        self._n_actions = q_rows.shape[1]
        # Each row's first entry in the flattened batch of values (the numpy code, above 2 actions).
        self._offsets = np.arange(n_envs, dtype=np.intp) * self._n_actions
        self.compiled = kernels.AVAILABLE if compiled is None else compiled

    def select(self, rows: np.ndarray, epsilon: float) -> np.ndarray:
        """The action indices (from 0), one per row.

        :param rows: the rows of the table, one per env
        :param epsilon: the probability of a random action
        """
        return self.select_cells(rows, epsilon)[0]

    def select_cells(self, rows: np.ndarray, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`select`, and the table entries taken, ``rows * n_actions + actions``, computed
        at once (the env may write its next observations into the array ``rows`` views).

        :param rows: the rows of the table, one per env
        :param epsilon: the probability of a random action
        :return: the action indices and the flat table entries
        """
        # One uniform u per env, scaled to v = u * n_actions / epsilon: the env explores when
        # v < n_actions (u < epsilon, up to a rounding of v), and then takes action floor(v).
        draws, scale = _NO_DRAWS, 0.0
        if epsilon > 0.0:
            draws, scale = self._rng.random(len(rows)), self._n_actions / epsilon
        if self.compiled:
            return self._select_compiled(rows, draws, scale)
        chosen = self._select_numpy(rows, draws * scale)
        return chosen, rows * self._n_actions + chosen

    def _select_numpy(self, rows: np.ndarray, scaled: np.ndarray) -> np.ndarray:
        n_actions, rng = self._n_actions, self._rng
        values = self._q_rows.take(rows, axis=0)
        explore = np.less(scaled, n_actions) if len(scaled) else None
        if n_actions == 2:
            # Two columns: one comparison each for the greedy action and the ties.
            first, second = values[:, 0], values[:, 1]
            greedy = np.greater(second, first, out=np.empty(len(rows), dtype=np.intp))
            ties = np.equal(second, first)
            if explore is not None:
                ties &= ~explore
            n_tied = np.count_nonzero(ties)
            if n_tied:
                greedy[ties] = rng.random(n_tied) < 0.5  # either action, with probability 1/2
        else:
            greedy = values.argmax(axis=1)  # the lowest index among ties
            best = values.reshape(-1).take(greedy + self._offsets)
            ties = values == best[:, None]
            tied = ties.sum(axis=1) > 1
            if explore is not None:
                tied &= ~explore
            if tied.any():
                # A random key per best action, and -1 for the others: the largest key is a
                # uniform choice among a row's best actions (the only one where there is no tie).
                greedy = np.where(ties, rng.random(values.shape), -1.0).argmax(axis=1)
        if explore is not None:
            np.copyto(greedy, scaled, where=explore, casting="unsafe")  # unsafe: floors
        return greedy

    def _select_compiled(
        self, rows: np.ndarray, draws: np.ndarray, scale: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`select_cells` through the kernels: the same draws, taken in the same order."""
        q_rows = self._q_rows
        chosen = np.empty(len(rows), dtype=np.intp)
        cells = np.empty(len(rows), dtype=np.int64)
        n_tied = kernels.epsilon_greedy(q_rows, rows, draws, scale, chosen, cells)
        if n_tied < 0:
            raise ValueError(f"a row of {rows} is out of range for a table of {len(q_rows)} rows")
        if n_tied:
            shape = (n_tied, 1) if self._n_actions == 2 else (len(rows), self._n_actions)
            kernels.break_ties(q_rows, rows, draws, scale, self._rng.random(shape), chosen, cells)
        return chosen, cells


class BatchedQLearning:
    """One-step Q-learning on a batch of transitions, with the duplicate rule (module docstring).

    Values are computed in float64 and stored in the table's dtype. A non-finite update raises
    ``ValueError`` before anything is written. The Huber losses of the TD errors are added to
    ``stats`` in blocks: call :meth:`flush_losses` before reading it.

    :param policy: the policy whose ``q_table`` and ``visits`` are updated in place
    :param gamma: the discount factor
    :param stats: where the Huber loss of the TD errors is added up (DQN's ``train/loss``)
    :param step_size: per-visit step sizes, or None to use the ``lr`` given to :meth:`update`
    :param n_envs: the largest batch (sizes the loss buffer)
    :param compiled: use :mod:`~tabular_sb3.kernels` (default: when numba is installed;
        never with per-visit step sizes)
    """

    #: Whether the loop must call ``after_actions(chosen)`` once the next actions are chosen
    #: (a rule whose update waits for them, as SARSA's).
    hooks_choice = False

    def __init__(
        self,
        policy: Any,
        gamma: float,
        stats: TDStats,
        step_size: PerVisitStepSize | None = None,
        n_envs: int = 1,
        compiled: bool | None = None,
    ) -> None:
        self._q_rows = policy.q_rows
        self._flat_q = self._q_rows.reshape(-1)
        self._flat_visits = policy.visits.reshape(-1)
        self._n_cells = self._flat_q.size
        self._widen = self._flat_q.dtype != np.float64
        self._gamma = gamma
        self._stats = stats
        self._step_size = step_size
        # A small table is updated whole (a few operations on all its entries cost less than
        # gathering and scattering the batch's); a large one, or per-visit step sizes, per entry.
        self._dense = step_size is None and self._n_cells <= _DENSE_CELLS
        self._scratch = np.empty(self._n_cells if self._dense else 0, dtype=np.float64)
        self._losses = np.empty(max(_LOSS_BLOCK_STEPS * n_envs, 1), dtype=np.float64)
        self._n_losses = 0
        self._loss_count = 0
        # The kernel takes a constant step size (per-visit step sizes are computed in Python).
        self.compiled = (kernels.AVAILABLE if compiled is None else compiled) and step_size is None
        if self.compiled:
            self._sums = np.zeros(self._n_cells, dtype=np.float64)
            self._counts = np.zeros(self._n_cells, dtype=np.int64)
            self._all_real = np.ones(n_envs, dtype=np.bool_)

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
        """Learn from a batch of transitions.

        :param cells: the flat table entries taken, ``row * n_actions + action``
        :param rewards: their rewards
        :param next_rows: the rows reached (bootstrapped from unless terminated)
        :param terminated: which transitions ended in a terminal state (no bootstrap)
        :param lr: the step size (ignored with per-visit step sizes)
        :param real: which of them are transitions (the others are left out), or None for all
        :param n_real: how many are (default: counted from ``real``)
        :param dones: which episodes ended (for SARSA's time-limit rule; Q-learning's ignores it)
        :raises ValueError: if an updated value would be NaN or infinite
        """
        if len(cells) == 0:
            return
        if real is None:
            n_real = len(cells)
        elif n_real is None:
            n_real = int(np.count_nonzero(real))
        if self.compiled:
            self._update_compiled(cells, rewards, next_rows, terminated, lr, real, n_real)
            return
        self._learn_targets(cells, rewards, self._bootstrap(next_rows), terminated, lr, real, n_real)

    def _bootstrap(self, next_rows: np.ndarray) -> np.ndarray:
        """The value each transition bootstraps from, a new float64 array: the seam where the
        family's batched rules differ (:mod:`~tabular_sb3.tabular_q.batched_family`). Q-learning's
        is the greedy value of the next row."""
        next_best = _row_max(self._q_rows.take(next_rows, axis=0))
        return next_best.astype(np.float64) if self._widen else next_best

    def _learn_targets(
        self,
        cells: np.ndarray,
        rewards: np.ndarray,
        next_values: np.ndarray,
        terminated: np.ndarray,
        lr: float,
        real: np.ndarray | None,
        n_real: int,
    ) -> None:
        """The duplicate rule towards ``rewards + gamma * next_values`` (``next_values`` is written
        in place; the terminated transitions' are taken as 0)."""
        q_before = self._flat_q.take(cells)
        next_best = next_values
        if np.count_nonzero(terminated):
            np.copyto(next_best, 0.0, where=terminated)
        delta = next_best
        delta *= self._gamma
        delta += rewards
        delta -= q_before  # float64 even for a float32 table: delta is float64
        if self._dense:
            self._update_table(cells, delta, lr, real, rewards)
            self._add_losses(delta, real, n_real)
        else:
            if real is not None:
                cells, delta, q_before, rewards = cells[real], delta[real], q_before[real], rewards[real]
            self._update_entries(cells, delta, q_before, lr, rewards)
            self._add_losses(delta, None, n_real)

    def _update_compiled(
        self,
        cells: np.ndarray,
        rewards: np.ndarray,
        next_rows: np.ndarray,
        terminated: np.ndarray,
        lr: float,
        real: np.ndarray | None,
        n_real: int,
    ) -> None:
        """:meth:`update` through :func:`~tabular_sb3.kernels.td_update`, the same rule bit for bit."""
        # The kernel writes the TD errors straight into the loss buffer.
        delta = self._loss_block(len(cells))
        bad = kernels.td_update(
            self._flat_q,
            self._flat_visits,
            self._q_rows.shape[1],
            cells,
            rewards,
            next_rows,
            terminated,
            self._all_real[: len(cells)] if real is None else real,
            self._gamma,
            lr,
            self._sums,
            self._counts,
            delta,
        )
        if bad >= 0:
            raise _refusal(cells, bad, delta, rewards)
        self._n_losses += len(cells)
        self._loss_count += n_real

    def _update_table(
        self, cells: np.ndarray, delta: np.ndarray, lr: float, real: np.ndarray | None, rewards: np.ndarray
    ) -> None:
        """The dense rule: per-entry sums and counts over the whole table, then one add."""
        n_cells = self._n_cells
        # Non-transitions are counted in an extra bin past the table's end, which is dropped.
        binned = cells if real is None else np.where(real, cells, n_cells)
        sums: np.ndarray = np.bincount(binned, weights=delta, minlength=n_cells + 1)[:n_cells]
        counts = np.bincount(binned, minlength=n_cells + 1)[:n_cells]
        sums /= np.maximum(counts, 1)  # entries nobody took have a sum of 0
        sums *= lr
        candidate = np.add(self._flat_q, sums, out=self._scratch)
        if not math.isfinite(float(candidate.sum())):
            self._refuse(cells, candidate.take(cells), delta, rewards)
        self._flat_q[...] = candidate
        self._flat_visits += counts

    def _update_entries(
        self, cells: np.ndarray, delta: np.ndarray, q_before: np.ndarray, lr: float, rewards: np.ndarray
    ) -> None:
        """The sparse rule: group the batch's entries by sorting them, then write each one."""
        if len(cells) == 0:
            return
        order = np.argsort(cells, kind="stable")
        ordered = cells[order]
        starts = np.empty(len(cells), dtype=np.bool_)
        starts[0] = True
        np.not_equal(ordered[1:], ordered[:-1], out=starts[1:])
        group = np.empty(len(cells), dtype=np.intp)
        group[order] = np.cumsum(starts) - 1
        # Like the dense rule, this sums each entry's TD errors in batch order: the same means.
        sums = np.bincount(group, weights=delta)
        counts = np.bincount(group)
        mean = sums.take(group) / counts.take(group)
        rate: Any = lr
        if self._step_size is not None:
            rate = self._step_size.at_array(self._visits_before(cells) + 1)
            self._stats.rate_sum += float(rate.sum())
        mean *= rate
        new_values = np.add(mean, q_before, dtype=np.float64)
        if not math.isfinite(float(new_values.sum())):
            self._refuse(cells, new_values, delta, rewards)
        self._flat_q[cells] = new_values  # duplicates write the same value
        self._count_visits(ordered[starts], counts)

    def _visits_before(self, cells: np.ndarray) -> np.ndarray:
        """The visit counts of the written entries ``cells`` (Double Q's two tables share one)."""
        return self._flat_visits.take(cells)

    def _count_visits(self, entries: np.ndarray, counts: np.ndarray) -> None:
        """Add ``counts`` visits to the distinct written ``entries``."""
        self._flat_visits[entries] += counts

    def _refuse(
        self, cells: np.ndarray, new_values: np.ndarray, delta: np.ndarray, rewards: np.ndarray
    ) -> None:
        bad = np.flatnonzero(~np.isfinite(new_values))
        if len(bad):  # else a finite table whose sum overflowed
            raise _refusal(cells, int(bad[0]), delta, rewards)

    def _loss_block(self, n: int) -> np.ndarray:
        """The next ``n`` free places of the loss buffer (flushed first if it is full)."""
        if self._n_losses + n > len(self._losses):
            self.flush_losses()
            if n > len(self._losses):
                self._losses = np.empty(n, dtype=np.float64)
        return self._losses[self._n_losses : self._n_losses + n]

    def _add_losses(self, delta: np.ndarray, real: np.ndarray | None, n_real: int) -> None:
        """Buffer the TD errors of ``n_real`` transitions (a left-out one is stored as 0: no loss)."""
        n = len(delta)
        block = self._loss_block(n)
        if real is None:
            block[...] = delta
        else:
            np.multiply(delta, real, out=block)
        self._n_losses += n
        self._loss_count += n_real

    def flush_losses(self) -> None:
        """Add the Huber losses of the buffered TD errors to ``stats`` (left-out ones are zeros)."""
        if self._loss_count:
            self._stats.add_array(self._losses[: self._n_losses], self._loss_count)
        self._n_losses = 0
        self._loss_count = 0


def _refusal(cells: np.ndarray, first: int, delta: np.ndarray, rewards: np.ndarray) -> ValueError:
    """The error for a batch whose transition ``first`` would make the table non-finite."""
    return ValueError(
        f"non-finite TD update of table entry {int(cells[first])}: reward={float(rewards[first])}, "
        f"TD error={float(delta[first])}; the table was left as it was before this batch"
    )


def _row_max(values: np.ndarray) -> np.ndarray:
    """The maximum of each row of a ``(batch, n_actions)`` array, as a new array.

    numpy's ``max(axis=1)`` costs several times more than a few column-wise ``maximum`` calls when
    the rows are this short.
    """
    n_actions = values.shape[1]
    if n_actions == 1 or n_actions > 8:
        return values.max(axis=1)
    best = np.maximum(values[:, 0], values[:, 1])
    for action in range(2, n_actions):
        np.maximum(best, values[:, action], out=best)
    return best
