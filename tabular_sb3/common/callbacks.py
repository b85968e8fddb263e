"""Callbacks for the course lab's habits, driving TabularQ and SB3's DQN alike.

- :class:`EpsilonScheduleCallback` decays epsilon by episode (as the course lab does) or by timestep.
- :class:`~tabular_sb3.common.eval_callback.PeriodicEvalCallback` (in its own module) is SB3's
  ``EvalCallback`` with a cadence in env steps or training episodes, success rates,
  episode-length extremes and a ``history`` of evaluations.

Both work on any SB3 model that explores with ``exploration_rate`` and ``exploration_schedule``
(TabularQ, DQN), so two algorithms can be compared under one schedule and one evaluation protocol.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import ConstantSchedule

from tabular_sb3.common.checks import check_unit_interval
from tabular_sb3.common.schedules import CountdownSchedule

__all__ = [
    "EpsilonScheduleCallback",
]


class EpsilonScheduleCallback(BaseCallback):
    """Decay the exploration rate by training episode (as the course lab does) or by timestep.

    DQN recomputes ``exploration_rate`` from ``exploration_schedule`` after the callbacks of every
    step, so setting the rate alone would be overwritten. This callback installs a
    :class:`~tabular_sb3.common.schedules.CountdownSchedule` as ``exploration_schedule`` instead, and
    updates its count at every step: episodes finished (``model._episode_num`` plus this step's
    ``dones``), or ``model.num_timesteps``. The model's own call then reads the right epsilon, in
    DQN and TabularQ alike. Counts come from the model, so ``learn(..., reset_num_timesteps=False)``
    continues the decay where it stopped.

    When training ends, SB3's own ``ConstantSchedule`` at the epsilon reached (``final_eps`` once
    the decay is over) replaces the countdown, so the model keeps that epsilon and a DQN saved
    afterwards loads without tabular_sb3. TabularQ saves ``exploration_rate`` and its schedule, so
    a loaded TabularQ keeps its epsilon; DQN rebuilds its ``LinearSchedule`` when loaded, so with
    DQN the decay continues only when this callback is passed to ``learn`` again. Note that DQN acts
    at random, whatever epsilon is, for its first ``learning_starts`` steps.

    :param initial_eps: epsilon at the start of the decay, in [0, 1]
    :param final_eps: epsilon at its end, in [0, 1]; > 0 for the exponential kind, which never
        reaches 0 (a zero ``final_eps`` is refused there)
    :param decay_episodes: decay over this many training episodes (give this or ``decay_timesteps``)
    :param decay_timesteps: decay over this many env steps
    :param start_episode: with ``decay_episodes``, the episode count at which the decay starts
    :param schedule: ``"linear"`` or ``"exponential"``
    :param verbose: verbosity

    The course lab's MountainCar schedule, 0.8 to 0 over 2000 episodes:

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("MountainCar-v0", preset="lab", seed=0)
    >>> callback = EpsilonScheduleCallback(0.8, 0.0, decay_episodes=2000)
    >>> model = model.learn(1_000, callback=callback)
    >>> model.exploration_rate  # 5 episodes of 200 steps: 0.8 * (1 - 5 / 2000)
    0.798
    """

    #: It reads only ``dones``: the vector loop need not build SB3's per-env info dicts for it.
    reads_infos = False

    def __init__(
        self,
        initial_eps: float,
        final_eps: float,
        decay_episodes: int | None = None,
        decay_timesteps: int | None = None,
        start_episode: int = 0,
        schedule: str = "linear",
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if (decay_episodes is None) == (decay_timesteps is None):
            raise ValueError("give exactly one of decay_episodes and decay_timesteps")
        if decay_timesteps is not None and start_episode != 0:
            raise ValueError("start_episode applies to decay_episodes only")
        for name, value in (("initial_eps", initial_eps), ("final_eps", final_eps)):
            check_unit_interval(name, value)
        self.by_episode = decay_episodes is not None
        duration = cast(int, decay_episodes if decay_episodes is not None else decay_timesteps)
        try:
            self.schedule = CountdownSchedule(
                float(initial_eps),
                float(final_eps),
                duration=int(duration),
                start=start_episode,
                kind=schedule,
            )
        except (TypeError, ValueError) as error:
            raise type(error)(f"EpsilonScheduleCallback: {error}") from None

    def _current_count(self) -> int:
        if not self.by_episode:
            return int(self.model.num_timesteps)
        # DQN and TabularQ count this step's finished episodes after the callbacks: add them here.
        dones = self.locals.get("dones")
        finished = int(np.sum(dones)) if dones is not None else 0
        return int(self.model._episode_num) + finished

    def _apply(self) -> None:
        self.schedule.count = self._current_count()
        epsilon = self.schedule(1.0)
        self.model.exploration_rate = epsilon  # type: ignore[attr-defined]
        self.logger.record("rollout/exploration_rate", epsilon)

    def _on_training_start(self) -> None:
        self.model.exploration_schedule = self.schedule  # type: ignore[attr-defined]
        self._apply()

    def _on_step(self) -> bool:
        self._apply()
        return True

    def _on_training_end(self) -> None:
        epsilon = self.schedule(1.0)
        self.model.exploration_schedule = ConstantSchedule(epsilon)  # type: ignore[attr-defined]
        self.model.exploration_rate = epsilon  # type: ignore[attr-defined]
