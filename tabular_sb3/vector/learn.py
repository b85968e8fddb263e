"""``TabularQ.learn`` on a :class:`~tabular_sb3.vector.VectorEnvAdapter`: whole batches in numpy.

Per vector step, with no Python loop over the envs (only over the episodes that just ended):

1. epsilon-greedy actions for every env at once (:class:`BatchedEpsilonGreedy`);
2. one ``step_batch`` of the adapter, which applies the autoreset rule and marks no-transition
   steps;
3. the callbacks, with SB3's locals (and ``real``, the mask of envs that made a transition);
4. one batched Q-learning update (:class:`BatchedQLearning`) of the real transitions.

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
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ConvertCallback,
    EvalCallback,
    EveryNTimesteps,
    ProgressBarCallback,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnNoModelImprovement,
    StopTrainingOnRewardThreshold,
)

from tabular_sb3 import kernels
from tabular_sb3.schedules import PerVisitStepSize, step_size_parts
from tabular_sb3.tabular_q.updates import TDStats
from tabular_sb3.vector.adapter import VectorEnvAdapter
from tabular_sb3.vector.discretize import DiscretizeVectorObservation

__all__ = [
    "LOG_EVERY_VECTOR_STEPS",
    "BatchedEpsilonGreedy",
    "BatchedLearning",
    "BatchedQLearning",
    "TimestepProgressBar",
    "check_supported",
    "learn_vector",
    "reads_infos",
    "vector_env_for_table",
]

#: On the vector path the logs are dumped every ``log_interval * LOG_EVERY_VECTOR_STEPS * n_envs``
#: timesteps (and when ``learn`` returns): counting episodes, as the one-env loop does, would dump at
#: nearly every step with hundreds of envs.
LOG_EVERY_VECTOR_STEPS = 1_000
# Up to this many table entries, a batch is learned with a few operations on the whole table (see
# BatchedQLearning); above it, by sorting the batch's entries, whose cost does not grow with the table.
_DENSE_CELLS = 4_096
# TD errors are buffered for this many vector steps before their Huber losses are added up.
_LOSS_BLOCK_STEPS = 64
# No exploration draws, when epsilon is 0.
_NO_DRAWS = np.zeros(0, dtype=np.float64)


def vector_env_for_table(env: Any) -> Any:
    """Wrap a Gymnasium vector env in a :class:`VectorEnvAdapter`; return other envs unchanged.

    :param env: any env ``TabularQ`` accepts
    :raises TypeError: if the vector env's observations are a Box (not discretized yet)
    """
    if isinstance(env, VectorEnv):
        env = VectorEnvAdapter(env)
    if isinstance(env, VectorEnvAdapter) and isinstance(env.observation_space, spaces.Box):
        raise TypeError(
            f"the vector env has a Box observation space ({env.observation_space}): discretize it "
            "first, e.g. TabularQ(tabular_sb3.vector.DiscretizeVectorObservation(envs, bins=10))"
        )
    return env


def check_supported(model: Any) -> None:
    """Refuse what the vector path does not do: eligibility traces and tile coding.

    :param model: the model, with a :class:`VectorEnvAdapter` env
    :raises ValueError: naming the unsupported setting
    """
    if not getattr(model, "batched_rule", True):
        raise ValueError(
            f"{type(model).__name__} does not run on the vector path (a gymnasium VectorEnv), which "
            "batches Q-learning's rule only: use an SB3 VecEnv, e.g. "
            "stable_baselines3.common.env_util.make_vec_env(env_id, n_envs=8)"
        )
    if model.trace_lambda > 0.0:
        raise ValueError(
            f"trace_lambda={model.trace_lambda} (Watkins's Q(lambda)) is not supported on the vector "
            "path (a gymnasium VectorEnv): use trace_lambda=0, or an SB3 VecEnv such as DummyVecEnv"
        )
    policy = getattr(model, "policy", None)
    if (policy is not None and policy.tiled) or model.tile_coder is not None:
        raise ValueError(
            "tile coding (a TileSpace observation space) is not supported on the vector path (a "
            "gymnasium VectorEnv): discretize with DiscretizeVectorObservation, or use an SB3 VecEnv"
        )


class TimestepProgressBar(ProgressBarCallback):
    """SB3's progress bar, advanced by the timesteps counted, not by ``n_envs`` per step.

    On the vector path a ``NEXT_STEP`` reset step is no timestep, so SB3's bar would run ahead.
    """

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._shown = self.model.num_timesteps

    def _on_step(self) -> bool:
        self.pbar.update(self.model.num_timesteps - self._shown)
        self._shown = self.model.num_timesteps
        return True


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
    ) -> None:
        """Learn from a batch of transitions.

        :param cells: the flat table entries taken, ``row * n_actions + action``
        :param rewards: their rewards
        :param next_rows: the rows reached (bootstrapped from unless terminated)
        :param terminated: which transitions ended in a terminal state (no bootstrap)
        :param lr: the step size (ignored with per-visit step sizes)
        :param real: which of them are transitions (the others are left out), or None for all
        :param n_real: how many are (default: counted from ``real``)
        :raises ValueError: if an updated value would be NaN or infinite
        """
        if len(cells) == 0:
            return
        if real is None:
            n_real = len(cells)
        elif n_real is None:
            n_real = int(np.count_nonzero(real))
        if self.compiled:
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
            return
        q_before = self._flat_q.take(cells)
        next_best = _row_max(self._q_rows.take(next_rows, axis=0))
        if self._widen:
            next_best = next_best.astype(np.float64)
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
            rate = self._step_size.at_array(self._flat_visits.take(cells) + 1)
        mean *= rate
        new_values = np.add(mean, q_before, dtype=np.float64)
        if not math.isfinite(float(new_values.sum())):
            self._refuse(cells, new_values, delta, rewards)
        self._flat_q[cells] = new_values  # duplicates write the same value
        self._flat_visits[ordered[starts]] += counts

    @staticmethod
    def _refuse(cells: np.ndarray, new_values: np.ndarray, delta: np.ndarray, rewards: np.ndarray) -> None:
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


# SB3's callbacks that read at most the step's ``dones``; SB3's classes cannot declare it.
_SB3_INFOS_UNREAD = (
    CheckpointCallback,
    EvalCallback,
    EveryNTimesteps,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnNoModelImprovement,
    StopTrainingOnRewardThreshold,
)


def reads_infos(callback: BaseCallback) -> bool:
    """Whether a callback may read the step's ``infos``, SB3's per-env info dicts, which the vector
    loop then builds at every step.

    A callback class declares it with a class attribute ``reads_infos = False`` (this package's
    callbacks do), on its own class: a subclass may read more, so it declares for itself. SB3's own
    callbacks, progress bars and the empty default read at most ``dones``. Anything else,
    a callback function included, is assumed to read them. A list asks each of its callbacks,
    and a callback its children.

    :param callback: the callback ``learn`` runs
    """
    if isinstance(callback, CallbackList):
        return any(reads_infos(child) for child in callback.callbacks)
    if isinstance(callback, ProgressBarCallback):
        return False
    if type(callback) is ConvertCallback:
        return callback.callback is not None
    declared = vars(type(callback)).get("reads_infos")
    if declared is None and type(callback) not in _SB3_INFOS_UNREAD:
        return True
    if declared:
        return True
    children = [getattr(callback, name, None) for name in ("callback", "callback_on_new_best")]
    return any(reads_infos(child) for child in children if isinstance(child, BaseCallback))


class BatchedLearning:
    """``TabularQ``'s vector loop, as a method of the model (TabularQ inherits this class).

    ``num_timesteps`` counts real transitions only: a ``NEXT_STEP`` reset step adds nothing. The
    callbacks run after every vector step, before its transitions are learned, so ``q_table`` is
    exact in them; their locals are SB3's (``actions``, ``new_obs``, ``rewards``, ``dones``,
    ``infos``) plus ``real``, the mask of the envs that made a transition (None when all did).
    ``infos``, SB3's per-env info dicts, is in them only for callbacks that may read it
    (:func:`reads_infos`).
    """

    def _learn_batched(
        self: Any, callback: BaseCallback, total_timesteps: int, log_interval: int | None
    ) -> None:
        """Learn on the model's :class:`VectorEnvAdapter` (see the class docstring).

        :param callback: the callback, already initialised
        :param total_timesteps: stop once ``num_timesteps`` reaches this
        :param log_interval: dump the logs every ``log_interval * LOG_EVERY_VECTOR_STEPS * n_envs``
            timesteps, and at the end (None: never)
        """
        env = self.env
        if not isinstance(env, VectorEnvAdapter):
            raise TypeError(f"the vector loop needs a VectorEnvAdapter env, got {type(env).__name__}")
        step_size, constant_lr = step_size_parts(self.lr_schedule)
        rule = BatchedQLearning(self.policy, self.gamma, self._td_stats, step_size, env.num_envs)
        explorer = BatchedEpsilonGreedy(self.policy.q_rows, self._rng, env.num_envs)
        rows_of = _rows_function(self.policy, env)
        # SB3's per-env info dicts are built only for callbacks that may read them.
        build_infos = reads_infos(callback)
        step_locals: dict[str, Any] = {"self": self, "env": env, "callback": callback}
        step_locals.update(total_timesteps=total_timesteps, log_interval=log_interval)
        every = None if log_interval is None else log_interval * LOG_EVERY_VECTOR_STEPS * env.num_envs
        next_dump = 0 if every is None else (self.num_timesteps // every + 1) * every
        dumped_at, in_rollout, rows = -1, False, rows_of(self._last_obs)
        action_start = self.policy.action_start
        try:
            while self.num_timesteps < total_timesteps:
                if not in_rollout:
                    callback.on_rollout_start()
                    in_rollout = True
                chosen, cells = explorer.select_cells(rows, self.exploration_rate)
                actions = chosen + action_start if action_start else chosen
                step = env.step_batch(actions)
                self.num_timesteps += step.n_real
                self._last_obs = step.obs
                step_locals.update(actions=actions, new_obs=step.obs, rewards=step.rewards)
                step_locals.update(dones=step.dones, real=step.real)
                infos = None
                if build_infos:
                    infos = step_locals["infos"] = step.infos(env.num_envs)
                callback.update_locals(step_locals)
                if not callback.on_step():
                    break
                rows = self._learn_batch(rule, rows_of, cells, step, infos, total_timesteps, constant_lr)
                if len(step.done_index):
                    self._episode_num += len(step.done_index)
                    callback.on_rollout_end()
                    in_rollout = False
                if every is not None and self.num_timesteps >= next_dump:
                    rule.flush_losses()
                    self.dump_logs()
                    dumped_at, next_dump = self.num_timesteps, (self.num_timesteps // every + 1) * every
        finally:
            rule.flush_losses()
        if in_rollout:
            callback.on_rollout_end()
        if log_interval is not None and dumped_at != self.num_timesteps:
            self.dump_logs()

    def _learn_batch(
        self: Any,
        rule: BatchedQLearning,
        rows_of: Callable[[Any], np.ndarray],
        cells: np.ndarray,
        step: Any,
        infos: list[dict[str, Any]] | None,
        total_timesteps: int,
        constant_lr: float | None,
    ) -> np.ndarray:
        """Learn one vector step's real transitions; returns the rows of the new observations."""
        done_index = step.done_index
        n_done = len(done_index)
        if n_done:
            if infos is None and not step.env_infos:
                # What _update_info_buffer takes from Monitor-style infos, without building them.
                self.ep_info_buffer.extend(step.episodes)
            else:
                done_infos = [infos[i] for i in done_index.tolist()] if infos else step.done_infos()
                self._update_info_buffer(done_infos, np.ones(n_done, dtype=np.bool_))
        progress = 1.0 - self.num_timesteps / total_timesteps
        self._current_progress_remaining = progress
        lr = constant_lr if constant_lr is not None else float(self.lr_schedule(progress))
        new_rows = next_rows = rows_of(step.obs)
        if step.terminal_obs is not None:  # SAME_STEP or DISABLED: bootstrap from the last observation
            next_rows = new_rows.copy()
            next_rows[done_index] = rows_of(step.terminal_obs)
        try:
            rule.update(cells, step.rewards, next_rows, step.terminated, lr, step.real, step.n_real)
        except ValueError as error:
            raise ValueError(f"at timestep {self.num_timesteps}: {error}") from None
        self._n_updates += step.n_real
        self.exploration_rate = self.exploration_schedule(progress)
        return new_rows


def _rows_function(policy: Any, env: VectorEnvAdapter) -> Callable[[Any], np.ndarray]:
    """``rows_of(observations)``: the policy's rows of a batch (:meth:`TabularPolicy.obs_to_index`).

    When the env's own discretizer made the observations, its flat indices are rows of this very
    grid: nothing is left to convert or check.
    """
    outer = env.venv
    if (
        policy.rows_are_observations
        and isinstance(outer, DiscretizeVectorObservation)
        and outer.single_observation_space == policy.observation_space
    ):
        return lambda observations: observations
    return lambda observations: policy.obs_to_index(observations)[0]


def learn_vector(model: Any, callback: BaseCallback, total_timesteps: int, log_interval: int | None) -> None:
    """``model._learn_batched(...)``: kept for code written against the first release.

    :param model: the model, whose env is a :class:`VectorEnvAdapter`
    :param callback: the callback, already initialised
    :param total_timesteps: stop once ``num_timesteps`` reaches this
    :param log_interval: as in :meth:`BatchedLearning._learn_batched`
    """
    model._learn_batched(callback, total_timesteps, log_interval)
