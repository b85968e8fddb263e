"""The bookkeeping of one ``learn`` call, shared by the SB3 path and the vector path.

:class:`LearnRun` keeps what both loops do around the algorithm's update, as DQN's
``collect_rollouts`` does it: the callbacks' locals and calls, ``num_timesteps``, the progress
and the step size, epsilon, rollouts and the episode count. Its order: the callbacks see a step
before its transitions are learned; one that stops ``learn`` stops it after them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common.tabular.td_write import LOSS_BLOCK

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["LearnRun", "check_step", "step_callbacks"]


def step_callbacks(callback: BaseCallback, step_locals: dict[str, Any]) -> Callable[..., bool] | None:
    """What the loop calls after each env step: the callbacks get the step's locals (``actions``,
    ``new_obs``, ``rewards``, ``dones``, ``infos``) and their ``on_step`` says whether to go on.
    None when nothing listens (SB3's stand-in for no callback, an empty ``ConvertCallback``).

    :param callback: the callback ``learn`` runs
    :param step_locals: the locals dict the callbacks read, updated in place at every step
    """
    if type(callback) is ConvertCallback and callback.callback is None:
        return None
    update_locals, on_step = callback.update_locals, callback.on_step

    def call_back(actions: Any, new_obs: Any, rewards: Any, dones: Any, infos: Any) -> bool:
        step_locals["actions"], step_locals["new_obs"], step_locals["rewards"] = actions, new_obs, rewards
        step_locals["dones"] = dones
        if infos is not None:  # the vector path builds them only for callbacks that read them
            step_locals["infos"] = infos
        update_locals(step_locals)
        return on_step()

    return call_back


class LearnRun:
    """One ``learn`` call's loop state, around the algorithm's update.

    :param model: the model learning
    :param env: its env
    :param callback: the callback, already initialised
    :param total_timesteps: stop once ``num_timesteps`` reaches this
    :param log_interval: the SB3 path dumps the logs every ``log_interval`` episodes (None: never)
    :param constant_lr: the step size when the schedule is constant (None: read it each step)
    """

    def __init__(
        self,
        model: TabularAlgorithm,
        env: VecEnv,
        callback: BaseCallback,
        total_timesteps: int,
        log_interval: int | None,
        constant_lr: float | None,
    ) -> None:
        self.model = model
        self.callback = callback
        self.total_timesteps = total_timesteps
        self.log_interval = log_interval
        self._constant_lr = constant_lr
        #: The callbacks' locals (not ``locals()``: the loop's are not SB3's).
        self.step_locals: dict[str, Any] = {"self": model, "env": env, "callback": callback}
        self.step_locals.update(total_timesteps=total_timesteps, log_interval=log_interval)
        self._call_back = step_callbacks(callback, self.step_locals)
        self.in_rollout = False
        #: Whether a callback asked to stop (the step it saw is still learned).
        self.stopped = False
        #: Whether to take another step: no callback stopped ``learn`` and timesteps are left.
        self.going = model.num_timesteps < total_timesteps
        # An exception out of a callback, raised again once its step is learned: as a stop.
        self._raised: BaseException | None = None
        self._progress = model._current_progress_remaining

    def start_rollout(self) -> None:
        """Open a rollout: the loops call it before a step when none is open."""
        self.callback.on_rollout_start()
        self.in_rollout = True

    def stepped(
        self, n_steps: int, actions: Any, new_obs: Any, rewards: Any, dones: Any, infos: Any
    ) -> float:
        """Count a step's timesteps, run the callbacks, and return the step size to learn it with.

        :param n_steps: the timesteps it made (transitions)
        """
        model = self.model
        model.num_timesteps += n_steps
        model._last_obs = new_obs
        if self._call_back is not None:
            try:
                self.stopped = not self._call_back(actions, new_obs, rewards, dones, infos)
            except BaseException as error:  # Ctrl-C included: the step is learned first, as a stop
                self.stopped, self._raised = True, error
        self.going = not self.stopped and model.num_timesteps < self.total_timesteps
        self._progress = model._current_progress_remaining = 1.0 - model.num_timesteps / self.total_timesteps
        if self._constant_lr is not None:
            return self._constant_lr
        return float(model.lr_schedule(self._progress))

    def learned(self, n_done: int, dump_per_episode: bool = True) -> None:
        """A step's transitions are learned: epsilon moves on, a full block of TD errors is summed
        for the loss log, and the step's ended episodes are counted.

        :param n_done: how many episodes ended in the step
        :param dump_per_episode: dump the logs every ``log_interval`` episodes and record DQN's
            ``train/*`` keys at each rollout's end (the SB3 path; the vector path dumps by timesteps)
        """
        model = self.model
        model.exploration_rate = model.exploration_schedule(self._progress)
        if len(model._td_stats.pending) >= LOSS_BLOCK:  # their Huber losses are summed a block at a time
            model._td_stats.flush()
        if n_done:
            self._episodes_ended(n_done, dump_per_episode)
        if self._raised is not None:
            raised, self._raised = self._raised, None
            raise raised

    def _episodes_ended(self, n_done: int, dump_per_episode: bool) -> None:
        model = self.model
        if dump_per_episode:
            for _ in range(n_done):
                model._episode_num += 1
                if self.log_interval is not None and model._episode_num % self.log_interval == 0:
                    model.dump_logs()
            model._record_train(exact=False)
        else:
            model._episode_num += n_done
        self.callback.on_rollout_end()
        self.in_rollout = False

    def end(self) -> None:
        """``learn``'s loop is over: close the open rollout."""
        if self.in_rollout:
            self.callback.on_rollout_end()
            self.in_rollout = False

    def non_finite(
        self, error: FloatingPointError, env_index: int, reward: float | None = None
    ) -> ValueError:
        """The error for an update that would have made the table non-finite (nothing was written)."""
        where = f"timestep {self.model.num_timesteps} (env {env_index})"
        given = "" if reward is None else f"reward={reward}, "
        return ValueError(
            f"non-finite TD update at {where}: {given}{error}; "
            "the table was left as it was before this transition"
        )


def check_step(n_envs: int, rewards: Any, dones: Any, infos: Any) -> None:
    """Refuse a VecEnv step whose arrays do not hold one entry per env, naming the array.

    :param n_envs: the number of envs
    :raises ValueError: for a wrong shape, length or type
    """
    for name, array, kinds in (("rewards", rewards, "fiub"), ("dones", dones, "biu")):
        if not isinstance(array, np.ndarray) or array.shape != (n_envs,) or array.dtype.kind not in kinds:
            shape = getattr(array, "shape", None)
            dtype = getattr(array, "dtype", type(array).__name__)
            raise ValueError(
                f"the VecEnv's step returned {name} of shape {shape} and dtype {dtype}; "
                f"expected a numeric array of shape ({n_envs},)"
            )
    if (
        not isinstance(infos, (list, tuple))
        or len(infos) != n_envs
        or not all(isinstance(i, dict) for i in infos)
    ):
        raise ValueError(
            f"the VecEnv's step returned infos that are not {n_envs} dicts: {type(infos).__name__}"
        )
