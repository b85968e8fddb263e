"""DQN's logs for the tabular algorithms: the same keys, on the same steps, to the same outputs.

``train/n_updates`` counts TD updates, one a transition (DQN's counts gradient steps);
``train/loss`` is the mean Huber loss of the TD errors; ``tabular/visited_fraction`` is the share
of table entries visited at least once.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Iterable
from operator import itemgetter
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.utils import safe_mean

from tabular_sb3.common.schedules import step_size_parts

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["buffer_mean", "dump_logs", "record_train"]


def buffer_mean(buffer: Iterable[dict[str, Any]], key: str) -> float:
    """SB3's ``safe_mean`` of one key of the episode infos, bit for bit (the same float64 sum
    over the same values), without ``np.mean``'s Python-level steps (they were most of a dump).

    :param buffer: the episode infos (``ep_info_buffer``), not empty
    :param key: ``"r"`` or ``"l"``
    """
    values = np.fromiter(map(itemgetter(key), buffer), np.float64)
    return float(np.add.reduce(values)) / len(values)


def dump_logs(model: TabularAlgorithm) -> None:
    """Write the logs, with DQN's keys and DQN's choice of what goes to TensorBoard.

    :param model: the model learning
    """
    logger = model.logger
    ep_info_buffer = model.ep_info_buffer if model.ep_info_buffer is not None else deque()
    ep_success_buffer = model.ep_success_buffer if model.ep_success_buffer is not None else deque()
    time_elapsed = max((time.time_ns() - model.start_time) / 1e9, sys.float_info.epsilon)
    fps = int((model.num_timesteps - model._num_timesteps_at_start) / time_elapsed)
    logger.record("time/episodes", model._episode_num, exclude="tensorboard")
    if len(ep_info_buffer) > 0 and len(ep_info_buffer[0]) > 0:
        logger.record("rollout/ep_rew_mean", buffer_mean(ep_info_buffer, "r"))
        logger.record("rollout/ep_len_mean", buffer_mean(ep_info_buffer, "l"))
    logger.record("rollout/exploration_rate", model.exploration_rate)
    logger.record("time/fps", fps)
    logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
    logger.record("time/total_timesteps", model.num_timesteps, exclude="tensorboard")
    if len(ep_success_buffer) > 0:
        logger.record("rollout/success_rate", safe_mean(list(ep_success_buffer)))
    record_train(model)
    model._td_stats.reset()
    visits = model.policy.visits
    logger.record("tabular/visited_fraction", float(np.count_nonzero(visits)) / visits.size)
    logger.dump(step=model.num_timesteps)


def record_train(model: TabularAlgorithm, exact: bool = True) -> None:
    """Record DQN's ``train/*`` keys, as DQN's ``train()`` does: at rollout ends, when ``learn``
    returns and in :func:`dump_logs`.

    :param model: the model learning
    :param exact: include the TD errors not summed yet in the loss (at rollout ends only the
        blocks already summed are, which costs nothing)
    """
    model.logger.record("train/learning_rate", _applied_learning_rate(model))
    loss = model._td_stats.mean_loss(exact)
    if loss is not None:
        model.logger.record("train/loss", loss)
    model.logger.record("train/n_updates", model._n_updates, exclude="tensorboard")


def _applied_learning_rate(model: TabularAlgorithm) -> float:
    """The schedule's current value, or the mean per-visit step size applied since the last call."""
    scheduled = float(model.lr_schedule(model._current_progress_remaining))
    stats, updates = model._td_stats, model._n_updates - model._updates_at_rate_record
    model._updates_at_rate_record = model._n_updates
    rate_sum, stats.rate_sum = stats.rate_sum, 0.0
    if step_size_parts(model.lr_schedule)[0] is None:
        return scheduled
    if updates > 0:
        # Each update applies one step size per active row: n_tilings of them under tile coding.
        policy = model.policy
        model._applied_rate = rate_sum / (updates * (policy.observation_sizes[0] if policy.tiled else 1))
    return scheduled if model._applied_rate is None else model._applied_rate
