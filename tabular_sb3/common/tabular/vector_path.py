"""The vector path's learn loop: a tabular model on a Gymnasium ``VectorEnv``, whole batches at a time.

Per vector step, with no Python loop over the envs: epsilon-greedy actions for every env at once
(:class:`~tabular_sb3.common.tabular.explorer.BatchedEpsilonGreedy`); one ``step_batch`` of the
:class:`~tabular_sb3.common.vector_adapter.VectorEnvAdapter`, which applies the autoreset rule and
marks the steps that are no transition; the callbacks; one batched update of the real transitions
by the algorithm's rule (its ``learn_batch``). ``num_timesteps`` counts real transitions only.
The callbacks' locals are SB3's plus ``real``, the mask of the envs that made a transition
(None when all did); ``infos`` is built only for callbacks that may read it (:func:`reads_infos`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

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

from tabular_sb3.common.schedules import step_size_parts
from tabular_sb3.common.tabular import masked_vector
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy
from tabular_sb3.common.tabular.learn_run import LearnRun
from tabular_sb3.common.tabular.rule import TDRule
from tabular_sb3.common.vector_adapter import VectorEnvAdapter
from tabular_sb3.common.vector_step import VectorStep
from tabular_sb3.common.vector_wrappers import DiscretizeVectorObservation

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = [
    "LOG_EVERY_VECTOR_STEPS",
    "TimestepProgressBar",
    "check_supported",
    "learn_vector",
    "reads_infos",
    "vector_env_for_table",
    "with_progress_bar",
]

#: The vector path dumps the logs every ``log_interval * LOG_EVERY_VECTOR_STEPS * n_envs``
#: timesteps (and when ``learn`` returns): counting episodes would dump at nearly every step.
LOG_EVERY_VECTOR_STEPS = 1_000


def vector_env_for_table(env: Any) -> Any:
    """Wrap a Gymnasium vector env in a :class:`VectorEnvAdapter`; return other envs unchanged.

    :param env: any env the tabular algorithms accept
    :raises TypeError: if the vector env's observations are a Box (not discretized yet)
    """
    if isinstance(env, VectorEnv):
        env = VectorEnvAdapter(env)
    if isinstance(env, VectorEnvAdapter) and isinstance(env.observation_space, spaces.Box):
        raise TypeError(
            f"the vector env has a Box observation space ({env.observation_space}): discretize it "
            "first, e.g. with tabular_sb3.vector.DiscretizeVectorObservation(envs, bins=10)"
        )
    return env


def check_supported(model: TabularAlgorithm) -> None:
    """Refuse what the vector path does not do: eligibility traces, tile coding, and an algorithm
    without a batched form of its rule (``batched_rule = False``).

    :param model: the model, with a :class:`VectorEnvAdapter` env
    :raises ValueError: naming the unsupported setting
    """
    name = type(model).__name__
    if not model.batched_rule:
        raise ValueError(
            f"{name} has no batched update rule, so it does not run on the vector path (a gymnasium "
            "VectorEnv): use an SB3 VecEnv, e.g. "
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
    """SB3's progress bar, advanced by the timesteps counted (a reset step is no timestep)."""

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._shown = self.model.num_timesteps

    def _on_step(self) -> bool:
        self.pbar.update(self.model.num_timesteps - self._shown)
        self._shown = self.model.num_timesteps
        return True


def with_progress_bar(callback: MaybeCallback) -> BaseCallback:
    """``callback`` and a :class:`TimestepProgressBar`, instead of SB3's bar (n_envs per step)."""
    if isinstance(callback, list):
        callback = CallbackList(callback)
    elif not isinstance(callback, BaseCallback):
        callback = ConvertCallback(callback)
    return CallbackList([callback, TimestepProgressBar()])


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
    """Whether a callback may read the step's ``infos``, which the loop then builds at every step.

    A class declares it with ``reads_infos = False`` on its own class (a subclass may read more);
    SB3's own callbacks, progress bars and the empty default read at most ``dones``; anything else
    is assumed to read them. A list asks each of its callbacks, a callback its children.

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


def learn_vector(
    model: TabularAlgorithm, callback: BaseCallback, total_timesteps: int, log_interval: int | None
) -> None:
    """Learn on the model's :class:`VectorEnvAdapter` (see the module docstring).

    :param model: the model
    :param callback: the callback, already initialised
    :param total_timesteps: stop once ``num_timesteps`` reaches this
    :param log_interval: dump the logs every ``log_interval * LOG_EVERY_VECTOR_STEPS * n_envs``
        timesteps, and at the end (None: never)
    """
    env = model.env
    if not isinstance(env, VectorEnvAdapter):
        raise TypeError(f"the vector loop needs a VectorEnvAdapter env, got {type(env).__name__}")
    policy = model.policy
    step_size, constant_lr = step_size_parts(model.lr_schedule)
    explorer = BatchedEpsilonGreedy(policy.q_rows, model._rng, env.num_envs)
    write = BatchedWrite(
        policy.q_rows, policy.visits.reshape(policy.q_rows.shape), model._td_stats, step_size, env.num_envs
    )
    rule = model._make_rule(explorer, write)
    # Masks are chosen once per call.
    source = masked_vector.vector_mask_source(env, model._use_masking)
    reader = None if source is None else masked_vector.VectorMasks(env, source, policy.n_actions)
    if source is not None:
        rule.use_masks()
    else:
        model._last_masks = None
    run = LearnRun(model, env, callback, total_timesteps, log_interval, constant_lr)
    every = None if log_interval is None else log_interval * LOG_EVERY_VECTOR_STEPS * env.num_envs
    dumped_at = -1
    try:
        _at_timestep(model, rule.start)
        dumped_at = _steps(model, env, run, rule, explorer, every, reader)
    finally:
        try:
            if rule.hooks_choice:
                _at_timestep(model, rule.finish)
        finally:
            rule.batch.flush_losses()
            model._pending_updates = rule.pending_state()
    run.end()
    if log_interval is not None and dumped_at != model.num_timesteps:
        model.dump_logs()


def _steps(
    model: TabularAlgorithm,
    env: VectorEnvAdapter,
    run: LearnRun,
    rule: TDRule,
    explorer: BatchedEpsilonGreedy,
    every: int | None,
    reader: masked_vector.VectorMasks | None,
) -> int:
    """Step until ``total_timesteps`` or a callback stops; returns the timestep of the last dump.

    With a mask ``reader``, each batch's actions are chosen among the valid ones, and its next
    states' masks, read after the step, serve the bootstraps
    (:mod:`~tabular_sb3.common.tabular.masked_vector`).
    """
    rows_of = _rows_function(model, env)
    build_infos = reads_infos(run.callback)
    next_dump = 0 if every is None else (model.num_timesteps // every + 1) * every
    dumped_at, rows = -1, rows_of(model._last_obs)
    action_start = model.policy.action_start
    masks = None if reader is None else reader.start(model._continues_episode, model._last_masks)
    while run.going:
        if not run.in_rollout:
            run.start_rollout()
        if masks is None:
            chosen, cells = explorer.select_cells(rows, model.exploration_rate)
        else:
            chosen, cells = explorer.select_cells_masked(rows, model.exploration_rate, masks)
        if rule.hooks_choice:
            _at_timestep(model, rule.after_actions, chosen, None)
        actions = chosen + action_start if action_start else chosen
        step = env.step_batch(actions)
        run.step_locals["real"] = step.real
        infos = step.infos(env.num_envs) if build_infos else None
        lr = run.stepped(step.n_real, actions, step.obs, step.rewards, step.dones, infos)
        if reader is not None:
            masks, rule.next_masks = reader.after_step(step)  # checked before anything is learned
        rows = _learn_batch(model, rule, rows_of, cells, step, infos, lr)
        if reader is not None:
            model._last_masks = masks
        run.learned(len(step.done_index), dump_per_episode=False)
        if every is not None and model.num_timesteps >= next_dump:
            rule.batch.flush_losses()
            model.dump_logs()
            dumped_at, next_dump = model.num_timesteps, (model.num_timesteps // every + 1) * every
    return dumped_at


def _at_timestep(model: TabularAlgorithm, call: Callable[..., None], *arguments: Any) -> None:
    """``call(*arguments)``, its refusal of a non-finite update naming the timestep."""
    try:
        call(*arguments)
    except ValueError as error:
        raise _timestep_error(model, error) from None


def _timestep_error(model: TabularAlgorithm, error: ValueError) -> ValueError:
    """A rule's refusal of a non-finite update, naming the timestep."""
    return ValueError(f"at timestep {model.num_timesteps}: {error}")


def _learn_batch(
    model: TabularAlgorithm,
    rule: TDRule,
    rows_of: Callable[[Any], np.ndarray],
    cells: np.ndarray,
    step: VectorStep,
    infos: list[dict[str, Any]] | None,
    lr: float,
) -> np.ndarray:
    """Learn one vector step's real transitions; returns the rows of the new observations."""
    done_index = step.done_index
    n_done = len(done_index)
    if n_done:
        if infos is None and not step.env_infos:
            # What _update_info_buffer takes from Monitor-style infos, without building them.
            model.ep_info_buffer.extend(step.episodes)  # type: ignore[union-attr]
        else:
            done_infos = [infos[i] for i in done_index.tolist()] if infos else step.done_infos()
            model._update_info_buffer(done_infos, np.ones(n_done, dtype=np.bool_))
    new_rows = next_rows = rows_of(step.obs)
    if step.terminal_obs is not None:  # SAME_STEP or DISABLED: bootstrap from the last observation
        next_rows = new_rows.copy()
        next_rows[done_index] = rows_of(step.terminal_obs)
    try:
        rule.learn_batch(
            cells, step.rewards, next_rows, step.terminated, step.dones, step.real, step.n_real, lr
        )
    except ValueError as error:
        raise _timestep_error(model, error) from None
    model._n_updates += step.n_real
    return new_rows


def _rows_function(model: TabularAlgorithm, env: VectorEnvAdapter) -> Callable[[Any], np.ndarray]:
    """``rows_of(observations)``: the rows of a batch. When the env's own discretizer made the
    observations, its flat indices are rows of this very grid: nothing is left to convert or check.
    """
    policy, outer = model.policy, env.venv
    if (
        policy.rows.is_identity
        and isinstance(outer, DiscretizeVectorObservation)
        and outer.single_observation_space == policy.observation_space
    ):
        return lambda observations: observations
    return lambda observations: policy.obs_to_index(observations)[0]
