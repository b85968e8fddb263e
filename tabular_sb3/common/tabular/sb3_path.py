"""The SB3 path's learn loop: a tabular model on an SB3 ``VecEnv`` of any size.

Each step: choose the actions (the explorer), step the env, run the callbacks, learn the step's
transitions with the algorithm's rule (:class:`~tabular_sb3.common.tabular.rule.TDRule`), and
count the episodes that ended, as DQN's ``collect_rollouts`` does. A callback that stops
``learn`` does so after its step's transitions are learned: a table has no buffer to keep them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common import masks
from tabular_sb3.common.schedules import step_size_parts
from tabular_sb3.common.tabular import learn_run, masked_loop
from tabular_sb3.common.tabular.explorer import EpsilonGreedy
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule
from tabular_sb3.common.tabular.td_write import StepWrite
from tabular_sb3.common.tabular.traces import TraceWrite

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["bootstrap_rows", "learn_vec_env", "make_write"]


def learn_vec_env(
    model: TabularAlgorithm, callback: BaseCallback, total_timesteps: int, log_interval: int | None
) -> None:
    """Learn on the model's VecEnv until ``total_timesteps`` or a callback stops.

    :param model: the model, whose env is an SB3 VecEnv
    :param callback: the callback, already initialised
    :param total_timesteps: stop once ``num_timesteps`` reaches this
    :param log_interval: dump the logs every ``log_interval`` episodes (None: never)
    """
    env: VecEnv = model.env  # type: ignore[assignment]  # learn() checked it is set
    policy = model.policy
    constant_lr = step_size_parts(model.lr_schedule)[1]
    explorer = model._active_explorer = EpsilonGreedy(policy.n_actions, model._rng, model._pending_draws)
    write = make_write(model, env.num_envs, policy.q_rows, policy.visits.reshape(policy.q_rows.shape))
    rule = model._make_rule(explorer, write)
    explorer.track_greedy = rule.reads_greedy
    # Masks are chosen once per call: the unmasked loop below stays as it was without them.
    source = masks.mask_source(env, model._use_masking)
    if source is not None:
        rule.use_masks()
    else:
        model._last_masks = None
    # The write's row caches must see every write: refuse writes from elsewhere meanwhile.
    policy.q_table.flags.writeable = policy.visits.flags.writeable = False
    run = learn_run.LearnRun(model, env, callback, total_timesteps, log_interval, constant_lr)
    try:
        try:
            rule.start()
        except FloatingPointError as error:
            raise run.non_finite(error, 0) from None
        if source is None:
            _steps(model, env, run, rule, explorer)
        else:
            reader = masks.VecEnvMasks(env, source, policy.n_actions)
            _masked_steps(model, env, run, rule, explorer, reader)
    finally:
        policy.q_table.flags.writeable = policy.visits.flags.writeable = True
        model._active_explorer = None
        model._pending_draws = explorer.pending()
        model._traces = write.state()
        model._pending_updates = rule.pending_state()
    run.end()


def make_write(model: TabularAlgorithm, n_envs: int, q_rows: np.ndarray, visits: np.ndarray) -> ScalarWrite:
    """The SB3 path's table write for the model: with eligibility traces when it has them.

    :param model: the model (its step sizes, traces and TD statistics)
    :param n_envs: the number of envs
    :param q_rows: the ``(rows, n_actions)`` table to write
    :param visits: its visit counts, of the same shape
    """
    step_size = step_size_parts(model.lr_schedule)[0]
    if model.trace_lambda > 0.0:
        arguments = (model.gamma, model.trace_lambda, n_envs, model._traces, step_size)
        return TraceWrite(q_rows, visits, model._td_stats, *arguments)
    return StepWrite(q_rows, visits, model._td_stats, step_size, one_row=not model.policy.tiled)


def _steps(
    model: TabularAlgorithm, env: VecEnv, run: learn_run.LearnRun, rule: TDRule, explorer: EpsilonGreedy
) -> None:
    """Step until ``total_timesteps`` or a callback stops."""
    choose, choose_all, values, learn = explorer.choose, explorer.choose_all, rule.values, rule.learn
    hooks_choice, n_envs, policy = rule.hooks_choice, env.num_envs, model.policy
    to_rows = policy.rows.one_env if n_envs == 1 else policy.rows.rows
    action_start = policy.action_start
    rows = to_rows(model._last_obs)

    def final_rows(info: dict[str, Any]) -> list[int] | None:
        return bootstrap_rows(model, info)

    while run.going:
        if not run.in_rollout:
            run.start_rollout()
        if n_envs == 1:  # SB3's usual single env: no per-env lists
            chosen = [choose(rows[0], model.exploration_rate, values)]
            greedy = [explorer.was_greedy] if explorer.track_greedy else None
        else:
            chosen, greedy = choose_all(rows, model.exploration_rate, values)
        if hooks_choice:
            try:
                rule.after_actions(chosen, greedy)
            except FloatingPointError as error:
                raise run.non_finite(error, 0) from None
        actions = np.array(chosen) + action_start if action_start else np.array(chosen)
        new_obs, rewards, dones, infos = env.step(actions)
        lr = run.stepped(n_envs, actions, new_obs, rewards, dones, infos)
        try:
            next_rows = to_rows(new_obs)
            if n_envs == 1 and not dones.item():  # SB3's usual single env, mid-episode: no lists
                reward = rewards.item()
                try:
                    learn(0, rows[0], chosen[0], reward, next_rows[0], lr)
                except FloatingPointError as error:
                    raise run.non_finite(error, 0, reward) from None
                model._n_updates += 1
                n_done = 0
            else:
                n_done = _learn_step(
                    model, run, rule, rows, chosen, rewards, next_rows, dones, infos, lr, final_rows
                )
        except (ValueError, TypeError, AttributeError, IndexError):
            learn_run.check_step(n_envs, rewards, dones, infos)  # names a malformed step's array
            raise
        rows = next_rows
        run.learned(n_done)


def _masked_steps(
    model: TabularAlgorithm,
    env: VecEnv,
    run: learn_run.LearnRun,
    rule: TDRule,
    explorer: EpsilonGreedy,
    reader: masks.VecEnvMasks,
) -> None:
    """:func:`_steps` under action masks: each state's valid actions, read once after the step that
    reached it, serve its bootstrap and the next choice (:mod:`~tabular_sb3.common.tabular.masked_loop`)."""
    choose, values, policy = explorer.choose_valid, rule.values, model.policy
    to_rows, action_start = policy.rows.rows, policy.action_start
    current = masked_loop.first_masks(model, reader)
    rows = masks.masked_rows(to_rows(model._last_obs), current)
    known: dict[tuple[int, ...], list[int] | None] = {}

    def final_rows(info: dict[str, Any]) -> list[int] | None:
        return masked_loop.terminal_rows(model, reader, info, known)

    while run.going:
        if not run.in_rollout:
            run.start_rollout()
        chosen, greedy = [], []
        for state in rows:
            chosen.append(choose(state, model.exploration_rate, values, state.valid))  # type: ignore[arg-type]
            greedy.append(explorer.was_greedy)
            known[tuple(state)] = state.valid
        if rule.hooks_choice:
            try:
                rule.after_actions(chosen, greedy)
            except FloatingPointError as error:
                raise run.non_finite(error, 0) from None
        actions = np.array(chosen) + action_start
        new_obs, rewards, dones, infos = env.step(actions)
        lr = run.stepped(env.num_envs, actions, new_obs, rewards, dones, infos)
        try:
            # Read and checked before anything is learned: a refused mask leaves the table as it was.
            current = reader.after_step(infos, dones)
            next_rows = masks.masked_rows(to_rows(new_obs), current)
            n_done = _learn_step(
                model, run, rule, rows, chosen, rewards, next_rows, dones, infos, lr, final_rows
            )
        except (ValueError, TypeError, AttributeError, IndexError):
            learn_run.check_step(env.num_envs, rewards, dones, infos)
            raise
        model._last_masks = current
        rows = next_rows
        run.learned(n_done)


def _learn_step(
    model: TabularAlgorithm,
    run: learn_run.LearnRun,
    rule: TDRule,
    rows: Sequence[list[int]],
    chosen: list[int],
    rewards: np.ndarray,
    next_rows: Sequence[list[int]],
    dones: np.ndarray,
    infos: list[dict[str, Any]],
    lr: float,
    final_rows: Callable[[dict[str, Any]], list[int] | None],
) -> int:
    """Learn one VecEnv step's transitions; returns how many episodes ended in it.

    :param final_rows: the state an episode's last transition bootstraps from, given its info
    """
    done_list = dones.tolist()
    n_done = done_list.count(True)
    if n_done:
        model._update_info_buffer(infos, dones)
    for i, (state, action, reward, done) in enumerate(
        zip(rows, chosen, rewards.tolist(), done_list, strict=True)
    ):
        try:
            if done:
                rule.learn_final(i, state, action, reward, final_rows(infos[i]), lr)
            else:
                rule.learn(i, state, action, reward, next_rows[i], lr)
        except FloatingPointError as error:
            raise run.non_finite(error, i, reward) from None
    model._n_updates += len(done_list)
    return n_done


def bootstrap_rows(model: TabularAlgorithm, info: dict[str, Any]) -> list[int] | None:
    """The state to bootstrap from at an episode's end: the terminal observation if truncated."""
    if info.get("TimeLimit.truncated", False) and "terminal_observation" in info:
        return model.policy.rows.rows(info["terminal_observation"])[0]
    return None
