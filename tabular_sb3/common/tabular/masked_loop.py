"""The SB3 path's parts under action masks.

The SB3 path (:mod:`~tabular_sb3.common.tabular.sb3_path`) runs its masked loop when the env has
masks (chosen once per ``learn`` call); it runs the same rule and explorer, with each state's
valid actions, and takes these parts from here:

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

from tabular_sb3.common import masks as mask_tools
from tabular_sb3.common.masks import MaskedRows, VecEnvMasks

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["first_masks", "predict_masked", "terminal_rows"]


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


def terminal_rows(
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
    valid = [np.flatnonzero(mask).tolist() for mask in checked]
    return model._explore(rows.reshape(len(rows), -1).tolist(), valid)
