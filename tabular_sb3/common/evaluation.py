"""SB3's ``evaluate_policy`` with action masks, as sb3-contrib's
``sb3_contrib.common.maskable.evaluation.evaluate_policy`` (this one needs no sb3-contrib).

Each step passes the current states' masks to ``model.predict(..., action_masks=...)``: read from
the env's ``action_masks()`` (sb3-contrib's convention) or, with ``use_masking="info"``, from
``info["action_mask"]`` (Gymnasium's, Taxi-v4's), as a tabular model's ``learn`` reads them. The
episodes, their returns (Monitor's when the env is wrapped in one) and the result are SB3's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

from tabular_sb3.common import masks

__all__ = ["evaluate_policy"]


def evaluate_policy(
    model: Any,
    env: gym.Env | VecEnv,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    render: bool = False,
    callback: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
    reward_threshold: float | None = None,
    return_episode_rewards: bool = False,
    use_masking: bool | str = True,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """Run ``n_eval_episodes`` episodes of the model's policy under the env's action masks.

    :param model: a model whose ``predict`` takes ``action_masks`` (the tabular family, MaskablePPO)
    :param env: a Gymnasium env or an SB3 VecEnv
    :param n_eval_episodes: the episodes, shared between the VecEnv's envs as SB3 shares them
    :param deterministic: greedy actions (False: the model's exploration)
    :param render: render the env at each step
    :param callback: ``callback(locals(), globals())`` after each env's step, as SB3's
    :param reward_threshold: raise ``AssertionError`` if the mean return is below it (SB3's check)
    :param return_episode_rewards: return the lists of returns and lengths instead of mean and std
    :param use_masking: as ``learn``'s: True, ``"info"`` or False (the module docstring)
    :return: the mean and standard deviation of the returns, or the returns and lengths

    >>> from tabular_sb3 import TabularQ
    >>> from tabular_sb3.common.masks import ActionMasker
    >>> env = ActionMasker(gym.make("Taxi-v4"))
    >>> model = TabularQ(env, seed=0).learn(1_000)
    >>> len(evaluate_policy(model, env, n_eval_episodes=2, return_episode_rewards=True)[0])
    2
    """
    use_masking = masks.check_use_masking(use_masking)
    if not isinstance(env, VecEnv):
        env = DummyVecEnv([lambda: env])  # type: ignore[list-item, return-value]
    reader = _mask_reader(env, use_masking)
    episodes = _Episodes(env, n_eval_episodes)
    observations, current = env.reset(), None if reader is None else reader.current()
    states, episode_starts = None, np.ones(env.num_envs, dtype=bool)
    while episodes.going():
        extra = {} if current is None else {"action_masks": current}
        actions, states = model.predict(
            observations, state=states, episode_start=episode_starts, deterministic=deterministic, **extra
        )
        observations, rewards, dones, infos = env.step(actions)
        episodes.stepped(rewards)
        for i in range(env.num_envs):
            if episodes.counts[i] < episodes.targets[i]:
                episode_starts[i] = dones[i]
                if callback is not None:
                    callback(locals(), globals())
                if dones[i]:
                    episodes.ended(i, infos[i])
        if reader is not None:
            current = reader.after_step(infos, dones)
        if render:
            env.render()
    mean, std = float(np.mean(episodes.rewards)), float(np.std(episodes.rewards))
    if reward_threshold is not None and not mean > reward_threshold:  # SB3's check, SB3's error
        raise AssertionError(f"Mean reward below threshold: {mean:.2f} < {reward_threshold:.2f}")
    return (episodes.rewards, episodes.lengths) if return_episode_rewards else (mean, std)


def _mask_reader(env: VecEnv, use_masking: bool | str) -> masks.VecEnvMasks | None:
    source = masks.mask_source(env, use_masking)
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    return None if source is None else masks.VecEnvMasks(env, source, n_actions)


class _Episodes:
    """SB3's episode bookkeeping: each env's share of the episodes, and their returns."""

    def __init__(self, env: VecEnv, n_eval_episodes: int) -> None:
        n_envs = env.num_envs
        self.monitored = isinstance(env, VecMonitor) or env.env_is_wrapped(Monitor)[0]
        self.counts = np.zeros(n_envs, dtype=int)
        self.targets = np.array([(n_eval_episodes + i) // n_envs for i in range(n_envs)])
        self.current_rewards, self.current_lengths = np.zeros(n_envs), np.zeros(n_envs, dtype=int)
        self.rewards: list[float] = []
        self.lengths: list[int] = []

    def going(self) -> bool:
        return bool((self.counts < self.targets).any())

    def stepped(self, rewards: np.ndarray) -> None:
        self.current_rewards += rewards
        self.current_lengths += 1

    def ended(self, i: int, info: dict[str, Any]) -> None:
        if not self.monitored:
            self.rewards.append(float(self.current_rewards[i]))
            self.lengths.append(int(self.current_lengths[i]))
            self.counts[i] += 1
        elif "episode" in info:  # Monitor's record: the whole episode, past other wrappers
            self.rewards.append(float(info["episode"]["r"]))
            self.lengths.append(int(info["episode"]["l"]))
            self.counts[i] += 1
        self.current_rewards[i], self.current_lengths[i] = 0.0, 0
