"""``TabularQ.learn`` on a :class:`~tabular_sb3.tabular_q.vector_adapter.VectorEnvAdapter`: the
vector loop, whole batches at a time.

Per vector step, with no Python loop over the envs (only over the episodes that just ended):

1. epsilon-greedy actions for every env at once
   (:class:`~tabular_sb3.tabular_q.batched_rule.BatchedEpsilonGreedy`);
2. one ``step_batch`` of the adapter, which applies the autoreset rule and marks no-transition
   steps;
3. the callbacks, with SB3's locals (and ``real``, the mask of envs that made a transition);
4. one batched update of the real transitions, by the rule the model's ``_make_batched_rule``
   gives (Q-learning's :class:`~tabular_sb3.tabular_q.batched_rule.BatchedQLearning`, or one of the
   family's in :mod:`~tabular_sb3.tabular_q.batched_family`); a rule that waits for the next
   actions (SARSA's) learns its batch when they are chosen, in step 1.
"""

from __future__ import annotations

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
from stable_baselines3.common.type_aliases import MaybeCallback

from tabular_sb3.common.schedules import PerVisitStepSize, step_size_parts
from tabular_sb3.common.vector_wrappers import DiscretizeVectorObservation
from tabular_sb3.tabular_q.batched_rule import BatchedEpsilonGreedy, BatchedQLearning
from tabular_sb3.tabular_q.vector_adapter import VectorEnvAdapter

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
    """Refuse what the vector path does not do: eligibility traces, tile coding, and an algorithm
    that declares no batched form of its update rule (``batched_rule = False``; TabularQ, SARSA,
    Expected SARSA and Double Q all have one).

    :param model: the model, with a :class:`VectorEnvAdapter` env
    :raises ValueError: naming the unsupported setting
    """
    name = type(model).__name__
    if not getattr(model, "batched_rule", True):
        raise ValueError(
            f"{name} has no batched update rule (batched_rule = False), so it does not run on the "
            "vector path (a gymnasium VectorEnv): use an SB3 VecEnv, e.g. "
            "stable_baselines3.common.env_util.make_vec_env(env_id, n_envs=8)"
        )
    if model.trace_lambda > 0.0:
        raise ValueError(
            f"trace_lambda={model.trace_lambda} ({name}'s eligibility traces) is not supported on the "
            "vector path (a gymnasium VectorEnv): use trace_lambda=0, or an SB3 VecEnv such as DummyVecEnv"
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

    def _init_callback(self: Any, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if progress_bar and isinstance(self.env, VectorEnvAdapter):
            # SB3's bar advances n_envs per step; a NEXT_STEP reset step is no timestep here.
            if isinstance(callback, list):
                callback = CallbackList(callback)
            elif not isinstance(callback, BaseCallback):
                callback = ConvertCallback(callback)
            callback = CallbackList([callback, TimestepProgressBar()])
            progress_bar = False
        return super()._init_callback(callback, progress_bar)  # type: ignore[misc]  # BaseAlgorithm's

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
        rule = self._make_batched_rule(step_size, env.num_envs)
        explorer = BatchedEpsilonGreedy(self.policy.q_rows, self._rng, env.num_envs)
        rows_of = _rows_function(self.policy, env)
        # SB3's per-env info dicts are built only for callbacks that may read them.
        build_infos = reads_infos(callback)
        step_locals: dict[str, Any] = {"self": self, "env": env, "callback": callback}
        step_locals.update(total_timesteps=total_timesteps, log_interval=log_interval)
        every, next_dump = _dump_schedule(log_interval, env.num_envs, self.num_timesteps)
        dumped_at, in_rollout, rows = -1, False, rows_of(self._last_obs)
        action_start = self.policy.action_start
        try:
            while self.num_timesteps < total_timesteps:
                if not in_rollout:
                    callback.on_rollout_start()
                    in_rollout = True
                chosen, cells = explorer.select_cells(rows, self.exploration_rate)
                if rule.hooks_choice:
                    self._batched_choice(rule, chosen)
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
            self._end_batched(rule)
        if in_rollout:
            callback.on_rollout_end()
        if log_interval is not None and dumped_at != self.num_timesteps:
            self.dump_logs()

    def _make_batched_rule(self: Any, step_size: PerVisitStepSize | None, n_envs: int) -> BatchedQLearning:
        """The vector path's update rule of one ``learn`` call: the seam where the tabular
        algorithms differ, as ``_make_rule`` is on the SB3 path.

        :param step_size: per-visit step sizes, or None for the loop's ``lr``
        :param n_envs: the number of envs
        """
        return BatchedQLearning(self.policy, self.gamma, self._td_stats, step_size, n_envs)

    def _end_batched(self: Any, rule: Any) -> None:
        """The rule's last losses; a waiting rule learns its episode ends, and the model keeps (and
        saves) what still waits for its next action, even when an exception ends ``learn``."""
        try:
            if rule.hooks_choice:
                self._batched_choice(rule, None)
        finally:
            rule.flush_losses()
            if rule.hooks_choice:
                self._pending_updates = rule.pending_state()

    def _batched_choice(self: Any, rule: Any, chosen: np.ndarray | None) -> None:
        """Learn the batch a waiting rule holds, from the actions just chosen (None: ``learn``
        returns, and the rule keeps what still waits for its next action)."""
        try:
            if chosen is None:
                rule.finish()
            else:
                rule.after_actions(chosen)
        except ValueError as error:
            raise ValueError(f"at timestep {self.num_timesteps}: {error}") from None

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
            rule.update(
                cells, step.rewards, next_rows, step.terminated, lr, step.real, step.n_real, step.dones
            )
        except ValueError as error:
            raise ValueError(f"at timestep {self.num_timesteps}: {error}") from None
        self._n_updates += step.n_real
        self.exploration_rate = self.exploration_schedule(progress)
        return new_rows


def _dump_schedule(log_interval: int | None, n_envs: int, num_timesteps: int) -> tuple[int | None, int]:
    """The timesteps between two log dumps (None: never), and the first dump after ``num_timesteps``."""
    every = None if log_interval is None else log_interval * LOG_EVERY_VECTOR_STEPS * n_envs
    return every, 0 if every is None else (num_timesteps // every + 1) * every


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
