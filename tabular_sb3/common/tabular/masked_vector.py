"""The vector path's learn loop under action masks, chosen once per ``learn`` call.

As on the SB3 path (:mod:`~tabular_sb3.common.tabular.masked_loop`), each state's mask is read
once, after the step that reached it, and serves both that step's bootstrap (the rule's
``next_masks``) and the next choice (the explorer's ``select_cells_masked``).
Masks come from the vector env's own ``action_masks()`` (one ``(n_envs, n_actions)`` array), from
its sub-envs' ``action_masks()`` (a ``SyncVectorEnv``'s, through ``call``), or
with ``use_masking="info"`` from the batched ``info["action_mask"]``. Under ``NEXT_STEP`` an env
whose next step only resets it acts under no mask (its action is ignored); a truncated episode
bootstraps under its last state's mask (``NEXT_STEP`` reads it before the reset, the others from
the step's ``info["action_mask"]``, else every action).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium.vector import AutoresetMode

from tabular_sb3.common import masks as mask_tools
from tabular_sb3.common.vector_adapter import VectorEnvAdapter

if TYPE_CHECKING:
    pass

__all__ = ["VectorMasks", "vector_mask_source"]


def vector_mask_source(env: VectorEnvAdapter, use_masking: bool | str) -> str | None:
    """Where a Gymnasium vector env's masks come from: ``"vector"`` (its own ``action_masks()``),
    ``"call"`` (its sub-envs'), ``"info"``, or None (no masks).

    :param env: the adapter around the vector env
    :param use_masking: ``learn``'s choice (:func:`~tabular_sb3.common.masks.check_use_masking`)
    """
    if use_masking == "info":
        return "info"
    if not use_masking:
        return None
    try:
        env.get_attr(mask_tools.MASK_METHOD)
        return "vector"
    except AttributeError:
        pass
    base = env.venv.unwrapped
    envs = getattr(base, "envs", None)
    if isinstance(envs, (list, tuple)) and envs and hasattr(base, "call"):  # a SyncVectorEnv
        return "call" if all(sub.has_wrapper_attr(mask_tools.MASK_METHOD) for sub in envs) else None
    return None


class VectorMasks:
    """A vector env's masks, read once per step (the module docstring).

    :param env: the adapter
    :param source: :func:`vector_mask_source`'s answer
    :param n_actions: the number of actions

    >>> import gymnasium as gym
    >>> from tabular_sb3.common.vector_adapter import VectorEnvAdapter
    >>> env = VectorEnvAdapter(gym.make_vec("Taxi-v4", num_envs=2, vectorization_mode="sync"))
    >>> _ = env.reset()
    >>> VectorMasks(env, vector_mask_source(env, "info"), 6).current().shape
    (2, 6)
    """

    def __init__(self, env: VectorEnvAdapter, source: str, n_actions: int) -> None:
        self.env, self.source, self.n_actions, self.n_envs = env, source, n_actions, env.num_envs
        self.next_step = env.autoreset_mode is AutoresetMode.NEXT_STEP

    def _read(self, infos: dict[int, dict[str, Any]], resets: np.ndarray | None) -> np.ndarray:
        """Every env's current mask; ``resets``: the envs reset since the step (their reset info)."""
        if self.source == "vector":
            return mask_tools.check_masks(
                self.env.env_method(mask_tools.MASK_METHOD)[0], self.n_envs, self.n_actions, "action_masks()"
            )
        if self.source == "call":
            found = self.env.venv.unwrapped.call(mask_tools.MASK_METHOD)  # type: ignore[attr-defined]
            return mask_tools.check_masks(np.stack(found), self.n_envs, self.n_actions, "action_masks()")
        rows = []
        for i in range(self.n_envs):
            info = self.env.reset_infos[i] if resets is not None and resets[i] else infos.get(i, {})
            if mask_tools.INFO_KEY not in info:
                raise ValueError(
                    f"use_masking='info' needs info['{mask_tools.INFO_KEY}'] for every env, but env {i}'s "
                    "has none; use an env that reports it (Taxi-v4), or action_masks()"
                )
            rows.append(np.asarray(info[mask_tools.INFO_KEY]))
        return mask_tools.check_masks(np.stack(rows), self.n_envs, self.n_actions, "info['action_mask']")

    def current(self) -> np.ndarray:
        """The masks after a reset, refused if one is empty."""
        masks = self._read(dict(enumerate(self.env.reset_infos)), None)
        mask_tools.refuse_empty(masks, None, "the masks of the states learn starts from")
        return masks

    def start(self, continues: bool, kept: np.ndarray | None) -> np.ndarray:
        """The masks ``learn`` starts acting under: after a reset, :meth:`current`; when the call
        continues the last one's episodes, read again and refused if they changed since the last
        step read them (as on the SB3 path), or those kept for ``info`` masks."""
        if not continues:
            return self.current()
        if self.source == "info":
            return mask_tools.kept_info_masks(kept, self.n_envs, self.n_actions)
        masks = self._read({}, None)
        resetting = self.env.resetting
        masks[resetting] = True  # their next step only resets them
        if kept is not None and kept.shape == masks.shape:
            mask_tools.refuse_changed(kept, masks, resetting)
        mask_tools.refuse_empty(masks, ~resetting, "the masks of the states learn goes on from")
        return masks

    def after_step(self, step: Any) -> tuple[np.ndarray, np.ndarray]:
        """The masks to act under next (all-true where the next step only resets the env) and
        the masks to bootstrap under (the last state's where an episode was truncated)."""
        done = step.dones
        resets = None if self.next_step or not len(step.done_index) else done
        masks = self._read(step.env_infos, resets)
        acting = ~done if self.next_step else None
        mask_tools.refuse_empty(masks, acting, "the next states' action masks")
        bootstrap = masks
        if len(step.done_index):
            bootstrap = masks.copy()
            truncated = step.truncated & ~step.terminated
            if step.real is not None:
                truncated &= step.real
            for i in np.flatnonzero(done).tolist():
                bootstrap[i] = self._last_mask(step, i, bool(truncated[i]), masks[i])
        acting_masks = masks
        if self.next_step and done.any():
            acting_masks = masks.copy()
            acting_masks[done] = True  # the next step only resets these envs
        return acting_masks, bootstrap

    def _last_mask(self, step: Any, i: int, truncated: bool, read: np.ndarray) -> np.ndarray:
        """The mask of env ``i``'s last state (every action for one that terminated)."""
        if not truncated:
            return np.ones(self.n_actions, dtype=np.bool_)
        if self.next_step:
            mask = read
        elif mask_tools.INFO_KEY in step.env_infos.get(i, {}):
            where = "info['action_mask'] of a truncated state"
            mask = mask_tools.check_masks(step.env_infos[i][mask_tools.INFO_KEY], 1, self.n_actions, where)[0]
        else:
            return np.ones(self.n_actions, dtype=np.bool_)
        mask_tools.refuse_empty(mask[None], None, "the mask of a truncated state, bootstrapped from,")
        return mask
