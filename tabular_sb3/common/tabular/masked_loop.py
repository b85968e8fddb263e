"""The SB3 path's learn loop under action masks, chosen once per ``learn`` call.

The unmasked loop (:mod:`~tabular_sb3.common.tabular.sb3_path`) runs unchanged when the env has
no masks; this one runs the same rule and explorer, with each state's valid actions:

- each state's mask is read once, after the step that reached it
  (:class:`~tabular_sb3.common.masks.VecEnvMasks`), and serves both that step's bootstrap and the
  next choice from the state, so the two cannot disagree;
- a state's rows are a :class:`~tabular_sb3.common.masks.MaskedRows` carrying its valid actions,
  which the explorer chooses among and the rule's bootstrap reads (``TDRule.use_masks``); SARSA's
  waiting transition keeps them with its next state;
- a terminated transition bootstraps nothing; a truncated one from the last observation, with
  :meth:`~tabular_sb3.common.masks.VecEnvMasks.terminal`'s mask.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common import masks as mask_tools
from tabular_sb3.common.masks import MaskedRows, VecEnvMasks
from tabular_sb3.common.tabular import learn_run
from tabular_sb3.common.tabular.explorer import EpsilonGreedy
from tabular_sb3.common.tabular.rule import TDRule

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["first_masks", "masked_steps", "predict_masked"]


def first_masks(model: TabularAlgorithm, reader: VecEnvMasks) -> np.ndarray:
    """The masks of the states ``learn`` starts from, refused (``ValueError``) before anything
    changes if one is empty, or if this call continues the last one's episodes and a mask differs
    from the one its last transitions bootstrapped from (SARSA's would take its next action under
    another mask than its target was meant for)."""
    kept = model._last_masks
    if model._continues_episode and reader.source == "info":
        current = mask_tools.kept_info_masks(kept, reader.n_envs, reader.n_actions)
    else:
        current = reader.current()
    mask_tools.refuse_empty(current, None, "the masks of the states learn starts from")
    if model._continues_episode and kept is not None and kept.shape == current.shape:
        mask_tools.refuse_changed(kept, current)
    return current


def masked_steps(
    model: TabularAlgorithm,
    env: VecEnv,
    run: learn_run.LearnRun,
    rule: TDRule,
    explorer: EpsilonGreedy,
    reader: VecEnvMasks,
) -> None:
    """Step until ``total_timesteps`` or a callback stops, under masks (the module docstring)."""
    choose, values, policy = explorer.choose_valid, rule.values, model.policy
    to_rows, action_start = policy.rows.rows, policy.action_start
    current = first_masks(model, reader)
    rows = mask_tools.masked_rows(to_rows(model._last_obs), current)
    known: dict[tuple[int, ...], list[int] | None] = {}
    while run.going():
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
            next_rows = mask_tools.masked_rows(to_rows(new_obs), current)
            n_done = _learn_step(
                model, run, rule, reader, rows, chosen, rewards, next_rows, dones, infos, lr, known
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
    reader: VecEnvMasks,
    rows: list[MaskedRows],
    chosen: list[int],
    rewards: np.ndarray,
    next_rows: list[MaskedRows],
    dones: np.ndarray,
    infos: list[dict[str, Any]],
    lr: float,
    known: dict[tuple[int, ...], list[int] | None],
) -> int:
    """Learn one VecEnv step's transitions; returns how many episodes ended in it."""
    done_list = dones.tolist()
    n_done = done_list.count(True)
    if n_done:
        model._update_info_buffer(infos, dones)
    for i, (state, action, reward, done) in enumerate(
        zip(rows, chosen, rewards.tolist(), done_list, strict=True)
    ):
        try:
            if done:
                rule.learn_final(i, state, action, reward, _terminal_rows(model, reader, infos[i], known), lr)
            else:
                rule.learn(i, state, action, reward, next_rows[i], lr)
        except FloatingPointError as error:
            raise run.non_finite(error, i, reward) from None
    model._n_updates += len(done_list)
    return n_done


def _terminal_rows(
    model: TabularAlgorithm,
    reader: VecEnvMasks,
    info: dict[str, Any],
    known: dict[tuple[int, ...], list[int] | None],
) -> MaskedRows | None:
    """The truncated state to bootstrap from, with its valid actions (None: it terminated)."""
    if info.get("TimeLimit.truncated", False) and "terminal_observation" in info:
        rows = model.policy.rows.rows(info["terminal_observation"])[0]
        return reader.terminal(info, rows, known)
    return None


def predict_masked(
    model: TabularAlgorithm, rows: np.ndarray, deterministic: bool, action_masks: Any
) -> np.ndarray:
    """``predict``'s actions among the valid ones: greedy (ties to the lowest valid action), or
    epsilon-greedy from the model's draws; the masks are checked before any draw is taken.

    :param model: the model
    :param rows: the observations' rows (``obs_to_index``'s)
    :param deterministic: greedy actions if True
    :param action_masks: one mask per observation (or one for a single observation)
    :raises ValueError: for masks of the wrong shape, or one without a valid action
    :raises TypeError: for masks that are not booleans (or 0/1 integers)
    """
    policy = model.policy
    checked = mask_tools.check_masks(action_masks, len(rows), policy.n_actions, "action_masks")
    mask_tools.refuse_empty(checked, None, "action_masks")
    if deterministic:
        values = np.where(checked, policy.values(rows), -np.inf)
        return values.argmax(axis=1) + policy.action_start
    explorer = model._active_explorer or EpsilonGreedy(policy.n_actions, model._rng, model._pending_draws)
    states = rows.reshape(len(rows), -1).tolist()
    valid = [np.flatnonzero(mask).tolist() for mask in checked]
    chosen = [
        explorer.choose_valid(state, model.exploration_rate, policy.state_values, actions)
        for state, actions in zip(states, valid, strict=True)
    ]
    if explorer is not model._active_explorer:
        model._pending_draws = explorer.pending()
    return np.array(chosen, dtype=np.int64) + policy.action_start
