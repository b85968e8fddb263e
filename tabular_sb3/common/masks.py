"""Action masks: where they come from, how they are checked, and the valid actions' values.

The conventions are sb3-contrib's (``MaskablePPO``) and Gymnasium's:

- an env with an ``action_masks()`` method (for example one wrapped in
  ``sb3_contrib.common.wrappers.ActionMasker``, or :class:`ActionMasker` here) gives the mask of
  the state it is in; on an SB3 ``VecEnv`` it is read with ``env_method("action_masks")``;
- an env that reports ``info["action_mask"]`` at reset and at each step (Gymnasium's Taxi-v4)
  gives the mask of the state it returns with it.

A mask is one flag per action, ``True`` (or 1) where the action is valid. This module checks
masks (:func:`check_masks`), reads them from an env (:func:`mask_source`, :class:`VecEnvMasks`)
and restricts a state's values to its valid actions (:class:`MaskedRows`,
:func:`valid_values`, :func:`masked_out`, :func:`masked_expected_values`). It knows no algorithm.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from tabular_sb3.common.checks import shown

__all__ = [
    "INFO_KEY",
    "MASK_METHOD",
    "ActionMasker",
    "MaskedRows",
    "VecEnvMasks",
    "check_masks",
    "check_use_masking",
    "kept_info_masks",
    "mask_source",
    "masked_expected_values",
    "masked_out",
    "masked_rows",
    "random_share",
    "refuse_changed",
    "refuse_empty",
    "refuse_invalid_actions",
    "row_best_and_mean",
    "state_masks",
    "valid_values",
]

#: The method an env exposes its current mask with (sb3-contrib's name).
MASK_METHOD = "action_masks"
#: The info key Gymnasium's toy-text envs report the mask of the returned state under.
INFO_KEY = "action_mask"


def check_masks(masks: Any, n_rows: int, n_actions: int, where: str) -> np.ndarray:
    """``masks`` as a ``(n_rows, n_actions)`` bool array, or a ``TypeError``/``ValueError`` naming
    what is wrong. Booleans, or integers that are all 0 or 1 (Taxi's ``int8``), are accepted; one
    mask of ``n_actions`` flags stands for a batch of one.

    :param masks: the masks given
    :param n_rows: how many states they are for
    :param n_actions: the number of actions
    :param where: what gave them, for the message (``"action_masks()"``, ``"action_masks"``)

    >>> check_masks([1, 0, 1], 1, 3, "action_masks").tolist()
    [[True, False, True]]
    """
    try:
        array = np.asarray(masks)
    except (TypeError, ValueError):
        raise TypeError(f"{where} must be an array of booleans, got {shown(masks)}") from None
    if array.dtype.kind in "iu":
        if array.size and (array.min() < 0 or array.max() > 1):
            raise ValueError(f"{where} must hold booleans or 0/1 integers, got values outside 0/1")
    elif array.dtype.kind != "b":
        raise TypeError(f"{where} must hold booleans (or 0/1 integers), got dtype {array.dtype}")
    if array.ndim == 1 and n_rows == 1:
        array = array[None]
    if array.shape != (n_rows, n_actions):
        raise ValueError(
            f"{where} must have shape ({n_rows}, {n_actions}), one flag per action of "
            f"{'each state' if n_rows > 1 else 'the state'}; got shape {array.shape}"
        )
    return array.astype(np.bool_, copy=False)


def refuse_empty(masks: np.ndarray, acting: np.ndarray | None, where: str) -> None:
    """Refuse (``ValueError``) an all-false mask for a state that is acted from.

    :param masks: ``(n, n_actions)`` bool masks
    :param acting: which of them are acted from (None: all)
    :param where: what gave them, for the message
    """
    empty = ~masks.any(axis=1)
    if acting is not None:
        empty &= acting
    if empty.any():
        raise ValueError(
            f"{where} has no valid action for env {int(np.flatnonzero(empty)[0])}'s state, which "
            "is acted from: a mask must allow at least one action where an action is chosen"
        )


def refuse_changed(kept: np.ndarray, current: np.ndarray, ignored: np.ndarray | None = None) -> None:
    """Refuse (``ValueError``) masks of the current states that differ from those read when the
    last step reached them (``kept``): a transition already taken bootstrapped under those.

    :param kept: the masks read after the last step
    :param current: the masks read now
    :param ignored: envs not compared (their next step only resets them)
    """
    changed = (kept != current).any(axis=1)
    if ignored is not None:
        changed &= ~ignored
    if changed.any():
        env = int(np.flatnonzero(changed)[0])
        raise ValueError(
            f"env {env}'s action mask changed between learn calls, inside a transition already "
            f"taken: {kept[env].astype(int).tolist()} when the last step reached the state, "
            f"{current[env].astype(int).tolist()} now; a state's mask must stay as it was read "
            "until an action is taken from it (or reset the episodes: reset_num_timesteps=True)"
        )


def kept_info_masks(kept: np.ndarray | None, n_envs: int, n_actions: int) -> np.ndarray:
    """The masks an ``info`` source continues from (read after the last step), or a ``ValueError``
    when they are not known (a loaded model): infos are not read again."""
    if kept is None or kept.shape != (n_envs, n_actions):
        raise ValueError(
            "use_masking='info' cannot continue the last episodes (reset_num_timesteps=False): "
            "the masks of their current states are not known; start new ones with "
            "reset_num_timesteps=True, or give the env an action_masks() method"
        )
    return kept


def check_use_masking(use_masking: Any) -> bool | str:
    """``use_masking`` checked: True, False or ``"info"`` (a ``TypeError``/``ValueError`` otherwise)."""
    if isinstance(use_masking, (bool, np.bool_)):
        return bool(use_masking)
    if use_masking == "info":
        return "info"
    raise (ValueError if isinstance(use_masking, str) else TypeError)(
        f"use_masking must be True (the env's action_masks() when it has one), False or 'info' "
        f"(info['action_mask']), got {shown(use_masking)}"
    )


def mask_source(env: Any, use_masking: bool | str) -> str | None:
    """Where a VecEnv's masks come from: ``"method"``, ``"info"`` or None (no masks).

    :param env: an SB3 ``VecEnv``
    :param use_masking: :func:`check_use_masking`'s value
    """
    if use_masking == "info":
        return "info"
    if use_masking and env.has_attr(MASK_METHOD):
        return "method"
    return None


class MaskedRows(list):
    """A state's active rows (a list, as the SB3 path passes them) with its valid actions.

    :param rows: the state's active rows
    :param valid: the valid action indices, in order; None: every action

    >>> state = MaskedRows([4], [0, 2])
    >>> state, state.valid, valid_values(lambda rows: [1.0, 5.0, 2.0])(state)
    ([4], [0, 2], [1.0, 2.0])
    """

    __slots__ = ("valid",)

    def __init__(self, rows: list[int], valid: list[int] | None) -> None:
        super().__init__(rows)
        self.valid = valid


def masked_rows(rows: list[list[int]], masks: np.ndarray) -> list[MaskedRows]:
    """Each state's rows with the valid actions of its mask (a row of ``masks``)."""
    return [MaskedRows(state, np.flatnonzero(mask).tolist()) for state, mask in zip(rows, masks, strict=True)]


def valid_values(values_of: Callable[[list[int]], list[float]]) -> Callable[[list[int]], list[float]]:
    """``values_of`` restricted to a state's valid actions, in action order: what a masked
    bootstrap (a max, an expectation) reads. Rows without a mask give all their values."""

    def values(rows: list[int]) -> list[float]:
        found = values_of(rows)
        valid = getattr(rows, "valid", None)
        return found if valid is None else [found[action] for action in valid]

    return values


def masked_out(values_of: Callable[[list[int]], list[float]]) -> Callable[[list[int]], list[float]]:
    """``values_of`` with a state's invalid actions at ``-inf``, in place: an argmax of it is a
    valid action's index (Double Q-learning's choice of the next action)."""

    def values(rows: list[int]) -> list[float]:
        found = values_of(rows)
        valid = getattr(rows, "valid", None)
        if valid is None:
            return found
        out = [-np.inf] * len(found)
        for action in valid:
            out[action] = found[action]
        return out

    return values


def masked_expected_values(values: np.ndarray, epsilon: float, masks: np.ndarray) -> np.ndarray:
    """Each row's value under the masked epsilon-greedy policy: ``(1 - epsilon)`` times its best
    valid value plus ``epsilon`` times the mean of its valid values (0 for a row with none).

    :param values: the ``(batch, n_actions)`` action values
    :param epsilon: the probability of a random (valid) action
    :param masks: the ``(batch, n_actions)`` valid actions
    """
    best, mean = row_best_and_mean(np.asarray(values, dtype=np.float64), masks)
    return (1.0 - epsilon) * best + epsilon * mean  # a row with no valid action: 0, as both are


def state_masks(env: Any, given: Any, n_states: int, n_actions: int) -> np.ndarray | None:
    """Every state's valid actions for value iteration: ``given`` checked as a ``(n_states,
    n_actions)`` array, or with True read from the toy-text env's ``action_mask(s)`` (Taxi-v4's).

    :param env: the env (for True)
    :param given: None, True, or the masks
    :param n_states: the number of states
    :param n_actions: the number of actions
    """
    if given is None or given is False:
        return None
    if given is True:
        method = getattr(getattr(env, "unwrapped", env), "action_mask", None)
        if not callable(method):
            raise TypeError(
                "action_masks=True needs an env with action_mask(state), as Taxi-v4; pass the masks"
            )
        given = np.stack([np.asarray(method(state)) for state in range(n_states)])
    return check_masks(given, n_states, n_actions, "action_masks")


def row_best_and_mean(q: np.ndarray, masks: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Each row's best and mean value (over its valid actions; 0 for a row with none)."""
    if masks is None:
        return q.max(axis=1), q.mean(axis=1)
    count = masks.sum(axis=1)
    best = np.where(count > 0, np.where(masks, q, -np.inf).max(axis=1), 0.0)
    return best, np.where(masks, q, 0.0).sum(axis=1) / np.maximum(count, 1)


def random_share(masks: np.ndarray | None, transitions: Any, epsilon: float) -> Any:
    """The probability ``epsilon`` gives each transition's action: uniform over its state's
    valid actions (all of them without masks)."""
    if masks is None:
        return epsilon / transitions.n_actions
    state, action = transitions.pair // transitions.n_actions, transitions.pair % transitions.n_actions
    count = np.maximum(masks.sum(axis=1), 1)
    return np.where(masks[state, action], epsilon / count[state], 0.0)


def refuse_invalid_actions(masks: np.ndarray | None, actions: np.ndarray) -> None:
    """Refuse (``ValueError``) a policy that takes an invalid action where a valid one exists."""
    if masks is None:
        return
    bad = ~masks[np.arange(len(actions)), actions] & masks.any(axis=1)
    if bad.any():
        state = int(np.flatnonzero(bad)[0])
        raise ValueError(f"actions[{state}] = {int(actions[state])} is not a valid action of state {state}")


class VecEnvMasks:
    """The masks of an SB3 VecEnv's states as the SB3 path's loop reads them, once per state.

    :param env: the VecEnv
    :param source: ``"method"`` (``env_method("action_masks")``) or ``"info"``
        (``info["action_mask"]``, ``reset_infos`` for an episode's first state)
    :param n_actions: the number of actions

    >>> from stable_baselines3.common.env_util import make_vec_env
    >>> env = make_vec_env("Taxi-v4", n_envs=2, seed=0)
    >>> _ = env.reset()
    >>> VecEnvMasks(env, "info", 6).current().shape
    (2, 6)
    """

    def __init__(self, env: Any, source: str, n_actions: int) -> None:
        self.env, self.source, self.n_actions = env, source, n_actions
        self.n_envs = env.num_envs

    def _info_masks(self, infos: list[dict[str, Any]], envs: range | list[int], what: str) -> list[Any]:
        found = []
        for i in envs:
            info = infos[i] if i < len(infos) else {}
            if INFO_KEY not in info:
                raise ValueError(
                    f"use_masking='info' needs info['{INFO_KEY}'] with every {what}, but env {i}'s "
                    "has none; use an env that reports it (Taxi-v4), or action_masks()"
                )
            found.append(info[INFO_KEY])
        return found

    def current(self) -> np.ndarray:
        """The masks of the states the envs are in after a reset (not refused when empty)."""
        if self.source == "method":
            found: Any = self.env.env_method(MASK_METHOD)
            where = "action_masks()"
        else:
            found = self._info_masks(list(getattr(self.env, "reset_infos", [])), range(self.n_envs), "reset")
            where = "info['action_mask'] at reset"
        return check_masks(np.stack([np.asarray(m) for m in found]), self.n_envs, self.n_actions, where)

    def after_step(self, infos: list[dict[str, Any]], dones: np.ndarray) -> np.ndarray:
        """The masks of the states to act from next (an ended episode's: its next first state's),
        checked, and refused if one has no valid action."""
        if self.source == "method":
            return self._refused_empty(self.current(), "action_masks()")
        done = dones.tolist()
        found = self._info_masks(infos, [i for i in range(self.n_envs) if not done[i]], "step")
        if any(done):
            resets = list(getattr(self.env, "reset_infos", []))
            first = iter(self._info_masks(resets, [i for i in range(self.n_envs) if done[i]], "reset"))
            steps = iter(found)
            found = [next(first) if done[i] else next(steps) for i in range(self.n_envs)]
        where = "info['action_mask']"
        masks = check_masks(np.stack([np.asarray(m) for m in found]), self.n_envs, self.n_actions, where)
        return self._refused_empty(masks, where)

    def _refused_empty(self, masks: np.ndarray, where: str) -> np.ndarray:
        refuse_empty(masks, None, where)
        return masks

    def terminal(
        self, info: dict[str, Any], rows: list[int], known: dict[tuple[int, ...], list[int] | None]
    ) -> MaskedRows:
        """The truncated state an episode bootstraps from, with its valid actions: the step's
        ``info["action_mask"]`` if it has one, else the mask last read for that state in this
        ``learn`` call, else every action (the VecEnv has reset the env: ``action_masks()``
        tells the next episode's state)."""
        if INFO_KEY in info:
            mask = check_masks(info[INFO_KEY], 1, self.n_actions, "info['action_mask'] of a truncated state")
            refuse_empty(mask, None, "info['action_mask'] of a truncated state, bootstrapped from,")
            return MaskedRows(rows, np.flatnonzero(mask[0]).tolist())
        return MaskedRows(rows, known.get(tuple(rows)))


class ActionMasker(gym.Wrapper):
    """Give an env an ``action_masks()`` method from a function of the env, as sb3-contrib's
    ``ActionMasker`` does (this one needs no sb3-contrib); with ``mask_fn=None``, the mask the env
    last reported in ``info["action_mask"]`` (Gymnasium's Taxi-v4). At a truncated step it also
    reports the state's mask in ``info["action_mask"]``, which the truncated bootstrap reads.

    :param env: the env
    :param mask_fn: ``mask_fn(env) -> mask``, or None for the last ``info["action_mask"]``

    >>> env = ActionMasker(gym.make("Taxi-v4"))
    >>> _ = env.reset(seed=0)
    >>> env.action_masks().tolist()
    [1, 1, 0, 0, 0, 0]
    """

    def __init__(self, env: gym.Env, mask_fn: Callable[[gym.Env], Any] | None = None) -> None:
        super().__init__(env)
        if mask_fn is not None and not callable(mask_fn):
            raise TypeError(f"mask_fn must be callable or None, got {shown(mask_fn)}")
        self._mask_fn = mask_fn
        self._last: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last = info.get(INFO_KEY)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last = info.get(INFO_KEY)
        if truncated and self._last is None and self._mask_fn is not None:
            # A VecEnv resets the env at once: the truncated state's mask, to bootstrap under, goes in info.
            info = {**info, INFO_KEY: self._mask_fn(self.env)}
        return obs, reward, terminated, truncated, info

    def action_masks(self) -> Any:
        """The mask of the state the env is in."""
        if self._mask_fn is not None:
            return self._mask_fn(self.env)
        if self._last is None:
            raise ValueError(f"the env has reported no info['{INFO_KEY}'] yet: reset it, or give a mask_fn")
        return self._last
