"""One step of a Gymnasium vector env as the vector loop reads it (:class:`VectorStep`)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["VectorStep"]


class VectorStep:
    """One step of all envs, as
    :meth:`~tabular_sb3.common.vector_adapter.VectorEnvAdapter.step_batch` returns it.

    :param obs: the observations to act on next: after an autoreset where the mode gives one
    :param rewards: the rewards, float32 (0 for a no-transition step)
    :param terminated: whether each env's episode terminated at this step
    :param truncated: whether it was truncated (by a time limit)
    :param dones: whether each env's episode ended at this step (SB3's ``dones``)
    :param real: which envs made a transition (False for a ``NEXT_STEP`` reset step), or None if all did
    :param n_real: how many did
    :param done_index: the envs whose episode ended at this step
    :param terminal_obs: the last observations of those envs, or None when they are ``obs``'s
        (``NEXT_STEP``)
    :param episodes: their ``{"r", "l", "t"}`` statistics, in ``done_index``'s order
    :param env_infos: the infos the vector env gave, per env (only envs with something to say)
    """

    __slots__ = (
        "done_index",
        "dones",
        "env_infos",
        "episodes",
        "n_real",
        "obs",
        "real",
        "rewards",
        "terminal_obs",
        "terminated",
        "truncated",
    )

    def __init__(
        self,
        obs: Any,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        dones: np.ndarray,
        real: np.ndarray | None,
        n_real: int,
        done_index: np.ndarray,
        terminal_obs: Any,
        episodes: list[dict[str, Any]],
        env_infos: dict[int, dict[str, Any]],
    ) -> None:
        self.obs = obs
        self.rewards = rewards
        self.terminated = terminated
        self.truncated = truncated
        self.dones = dones
        self.real = real
        self.n_real = n_real
        self.done_index = done_index
        self.terminal_obs = terminal_obs
        self.episodes = episodes
        self.env_infos = env_infos

    def infos(self, n_envs: int) -> list[dict[str, Any]]:
        """SB3's per-env info dicts: ``episode``, ``terminal_observation`` and ``TimeLimit.truncated``
        where an episode ended, ``autoreset_step`` where an env only reset, and the env's own infos.

        :param n_envs: the number of envs
        """
        infos: list[dict[str, Any]] = [{} for _ in range(n_envs)]
        for i, info in self.env_infos.items():
            infos[i].update(info)
        if self.real is not None:
            for i in np.flatnonzero(~self.real).tolist():
                infos[i]["autoreset_step"] = True
        if len(self.done_index):
            self.done_infos(infos)
        return infos

    def done_infos(self, infos: list[dict[str, Any]] | None = None) -> list[dict[str, Any]]:
        """The info dicts of the envs whose episode ended, in ``done_index``'s order (filled into
        ``infos`` when given, else new ones)."""
        terminal = self.obs if self.terminal_obs is None else None
        out = []
        for position, i in enumerate(self.done_index.tolist()):
            info = infos[i] if infos is not None else dict(self.env_infos.get(i, {}))
            info["episode"] = self.episodes[position]
            # SB3's rule: truncated and not terminated (a terminal state does not bootstrap).
            info["TimeLimit.truncated"] = bool(self.truncated[i] and not self.terminated[i])
            info["terminal_observation"] = (
                terminal[i] if terminal is not None else self.terminal_obs[position]
            )
            out.append(info)
        return out
