"""Periodic evaluation for the course lab's habits: :class:`PeriodicEvalCallback` and its records.

It works on any SB3 model (TabularQ, DQN), so two algorithms can be compared under one
evaluation protocol.
"""

from __future__ import annotations

import csv
import io
import math
import os
import pathlib
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, sync_envs_normalization

from tabular_sb3.common.checks import check_positive_int
from tabular_sb3.common.env_spec import SuccessCriterion
from tabular_sb3.common.files import write_atomically
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.tile_coding import TileCoding
from tabular_sb3.common.wrappers import DiscretizeObservation

__all__ = ["RECORD_SCALARS", "EvaluationRecord", "PeriodicEvalCallback", "SuccessFn"]


EvaluationRecord = dict[str, Any]
"""One evaluation: ``timestep``, ``episode``, ``train_time`` (wall-clock seconds of training,
evaluation excluded), ``wall_time`` (included), ``mean_reward``, ``std_reward``, ``mean_ep_length``,
``std_ep_length``, ``min_ep_length``, ``max_ep_length``, ``success_rate`` (None when unknown), and
the per-episode ``episode_rewards``, ``episode_lengths`` and ``successes``."""

RECORD_SCALARS = (
    "timestep",
    "episode",
    "train_time",
    "wall_time",
    "mean_reward",
    "std_reward",
    "mean_ep_length",
    "std_ep_length",
    "min_ep_length",
    "max_ep_length",
    "success_rate",
)
"""The scalar fields of an :data:`EvaluationRecord`, in ``evaluations.csv``'s column order."""
SuccessFn = Callable[[float, int, bool, bool], bool]


class PeriodicEvalCallback(EvalCallback):
    """SB3's ``EvalCallback``, with the course lab's evaluation habits added.

    It keeps ``EvalCallback``'s arguments, behaviour (best model saving, ``callback_on_new_best``,
    ``evaluations.npz``) and keys (``eval/mean_reward``, ``eval/mean_ep_length``,
    ``eval/success_rate``), and adds:

    - a cadence in env steps (``eval_freq`` counts timesteps, whatever ``n_envs`` is, unlike
      ``EvalCallback``'s calls) or in training episodes (``eval_every_episodes``); exactly one;
    - a success rate for envs without ``info["is_success"]``: from ``success_fn`` or
      ``success_threshold`` when given, else from the preset's criterion (MountainCar: the goal was
      reached; CartPole: it survived to the time limit; FrozenLake: a return of 1);
    - ``eval/min_ep_length`` and ``eval/max_ep_length``;
    - ``history``: one :data:`EvaluationRecord` per evaluation, with training time excluding and
      including evaluation; ``solved_at``: the first record whose mean return reaches
      ``reward_threshold`` (optionally stopping training there); and ``evaluations.csv`` in
      ``log_path``.

    :param eval_env: the env to evaluate on: a ``gym.Env``, a ``VecEnv``, or an env id, which is
        built as the model's training env was (a TabularQ preset's discretizer included)
    :param callback_on_new_best: as in ``EvalCallback``
    :param callback_after_eval: as in ``EvalCallback``
    :param n_eval_episodes: episodes per evaluation
    :param eval_freq: evaluate every this many env steps (summed over the training envs)
    :param log_path: folder for ``evaluations.npz`` and ``evaluations.csv``
    :param best_model_save_path: as in ``EvalCallback``
    :param deterministic: greedy actions during evaluation
    :param render: as in ``EvalCallback``
    :param verbose: as in ``EvalCallback``
    :param warn: as in ``EvalCallback``
    :param eval_every_episodes: evaluate every this many training episodes instead
    :param success_threshold: an episode of at least this many steps is a success
    :param success_fn: ``success_fn(episode_return, episode_length, terminated, truncated) -> bool``
    :param reward_threshold: the mean return that counts as solved, for ``solved_at``
    :param stop_on_solve: stop training at the first evaluation that solves

    >>> from tabular_sb3 import TabularQ
    >>> evaluation = PeriodicEvalCallback("CartPole-v1", eval_freq=10_000, n_eval_episodes=5, verbose=0)
    >>> model = TabularQ("CartPole-v1", seed=0).learn(40_000, callback=evaluation)
    >>> [record["timestep"] for record in evaluation.history]
    [10000, 20000, 30000, 40000]
    """

    #: It reads only ``dones``: the vector loop need not build SB3's per-env info dicts for it.
    reads_infos = False

    def __init__(
        self,
        eval_env: gym.Env | VecEnv | str,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        n_eval_episodes: int = 5,
        eval_freq: int | None = None,
        log_path: str | None = None,
        best_model_save_path: str | None = None,
        deterministic: bool = True,
        render: bool = False,
        verbose: int = 1,
        warn: bool = True,
        *,
        eval_every_episodes: int | None = None,
        success_threshold: int | None = None,
        success_fn: SuccessFn | None = None,
        reward_threshold: float | None = None,
        stop_on_solve: bool = False,
    ) -> None:
        _check_arguments(
            eval_freq, eval_every_episodes, n_eval_episodes, success_threshold, success_fn, reward_threshold
        )
        self._eval_env_id = eval_env if isinstance(eval_env, str) else None
        super().__init__(
            _as_vec_env(eval_env),
            callback_on_new_best=callback_on_new_best,
            callback_after_eval=callback_after_eval,
            n_eval_episodes=n_eval_episodes,
            eval_freq=1,
            log_path=log_path,
            best_model_save_path=best_model_save_path,
            deterministic=deterministic,
            render=render,
            verbose=verbose,
            warn=warn,
        )
        self.eval_freq = eval_freq  # type: ignore[assignment]
        self.eval_every_episodes = eval_every_episodes
        self.success_threshold = success_threshold
        self.success_fn = success_fn
        self.reward_threshold = reward_threshold
        self.stop_on_solve = stop_on_solve
        self.csv_path = None if log_path is None else os.path.join(log_path, "evaluations.csv")
        self.history: list[EvaluationRecord] = []
        self.solved_at: EvaluationRecord | None = None
        self._criterion: SuccessCriterion | None = None
        self._episodes: list[tuple[float, int]] = []
        self._next_due = 0
        self._start_time = 0.0
        self._eval_seconds = 0.0
        self._log_episode_lengths = True

    # ------------------------------------------------------------------ set-up
    def _init_callback(self) -> None:
        if self._eval_env_id is not None:
            self.eval_env = _as_vec_env(_make_like_training(self.model, self._eval_env_id))
        self._criterion = _success_criterion(self.model, self.eval_env)
        super()._init_callback()

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._start_time = time.perf_counter()
        self._eval_seconds = 0.0
        # Both cadences follow the model's own counters, so they carry over between learn calls.
        step = self.eval_freq if self.eval_freq is not None else self.eval_every_episodes
        start = self.num_timesteps if self.eval_freq is not None else int(self.model._episode_num)
        self._next_due = (start // step + 1) * step

    # --------------------------------------------------------------- each step
    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        finished = int(np.sum(dones)) if dones is not None else 0
        # The model counts this step's episodes after the callbacks: add them here.
        episodes = int(self.model._episode_num) + finished
        progress = self.num_timesteps if self.eval_freq is not None else episodes
        if progress < self._next_due:
            return True
        step = self.eval_freq if self.eval_freq is not None else self.eval_every_episodes
        self._next_due = (progress // step + 1) * step
        return self._evaluate(episode=episodes)

    def _evaluate(self, episode: int) -> bool:
        self._episodes = []
        cadence = self.eval_freq
        self.eval_freq = 1  # EvalCallback evaluates when n_calls % eval_freq == 0: make it due now
        # EvalCallback saves evaluations.npz with np.savez(self.log_path, ...), which follows a link
        # there: it saves into a buffer instead, written atomically (a link is replaced).
        npz_path, buffer = self.log_path, io.BytesIO()
        if npz_path is not None:
            self.log_path = buffer  # type: ignore[assignment]
        started = time.perf_counter()
        try:
            continue_training = super()._on_step()
        finally:
            self.eval_freq = cadence
            self.log_path = npz_path
        finished = time.perf_counter()
        self._eval_seconds += finished - started
        record = self._record(episode, finished)
        self.history.append(record)
        if npz_path is not None:
            write_atomically(pathlib.Path(f"{npz_path}.npz"), lambda file: file.write(buffer.getvalue()))
        if self.csv_path is not None:
            self._write_csv()
        # Writing the files is the evaluation's cost, not the next evaluation's training time.
        self._eval_seconds += time.perf_counter() - finished
        solved = self.reward_threshold is not None and record["mean_reward"] >= self.reward_threshold
        if solved and self.solved_at is None:
            self.solved_at = record
            if self.stop_on_solve:
                return False
        return continue_training

    def evaluate_once(self, n_eval_episodes: int | None = None) -> EvaluationRecord:
        """Evaluate now, off the cadence, by the periodic evaluations' rule.

        The same eval env, ``deterministic`` and success rule as every periodic evaluation, so a
        final evaluation after ``learn`` is measured as the learning curve was. The record is
        returned only: it is not added to ``history`` or ``solved_at``, and nothing is logged or
        saved. Its ``train_time`` and ``wall_time`` still count from the start of training.

        :param n_eval_episodes: episodes to run (default: the callback's ``n_eval_episodes``)
        :return: the evaluation's record
        """
        if getattr(self, "model", None) is None:
            raise RuntimeError("evaluate_once needs a model: pass the callback to learn() first")
        episodes = self.n_eval_episodes if n_eval_episodes is None else n_eval_episodes
        check_positive_int("n_eval_episodes", episodes)
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        self._episodes = []
        self._is_success_buffer = []
        self._log_episode_lengths = False  # training is over: leave nothing for a later dump
        try:
            evaluate_policy(
                self.model,
                self.eval_env,
                n_eval_episodes=episodes,
                render=self.render,
                deterministic=self.deterministic,
                warn=self.warn,
                callback=self._log_success_callback,
            )
        finally:
            self._log_episode_lengths = True
        return self._record(int(self.model._episode_num), time.perf_counter())

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        """Called by ``evaluate_policy`` at every eval step: note each finished episode."""
        if not locals_["done"]:
            return
        info, index = locals_["info"], locals_["i"]
        episode_return = float(locals_["current_rewards"][index])
        length = int(locals_["current_lengths"][index])
        truncated = bool(info.get("TimeLimit.truncated", False))
        success = self._success(info, episode_return, length, terminated=not truncated, truncated=truncated)
        self._episodes.append((episode_return, length))
        if success is not None:
            self._is_success_buffer.append(success)
        if not self._log_episode_lengths:
            return
        lengths = [entry[1] for entry in self._episodes]
        # Recorded now, because EvalCallback dumps the logger right after evaluate_policy returns.
        self.logger.record("eval/min_ep_length", min(lengths))
        self.logger.record("eval/max_ep_length", max(lengths))

    def _success(
        self, info: dict[str, Any], episode_return: float, length: int, terminated: bool, truncated: bool
    ) -> bool | None:
        if info.get("is_success") is not None:
            return bool(info["is_success"])
        if self.success_fn is not None:
            return bool(self.success_fn(episode_return, length, terminated, truncated))
        if self.success_threshold is not None:
            return length >= self.success_threshold
        if self._criterion is not None:
            return self._criterion(episode_return, terminated, truncated)
        return None

    # ----------------------------------------------------------------- records
    def _record(self, episode: int, now: float) -> EvaluationRecord:
        rewards = np.array([entry[0] for entry in self._episodes], dtype=np.float64)
        lengths = np.array([entry[1] for entry in self._episodes], dtype=np.int64)
        successes = list(self._is_success_buffer)
        return {
            "timestep": int(self.num_timesteps),
            "episode": episode,
            "train_time": now - self._start_time - self._eval_seconds,
            "wall_time": now - self._start_time,
            "mean_reward": float(rewards.mean()),
            "std_reward": float(rewards.std()),
            "mean_ep_length": float(lengths.mean()),
            "std_ep_length": float(lengths.std()),
            "min_ep_length": int(lengths.min()),
            "max_ep_length": int(lengths.max()),
            "success_rate": float(np.mean(successes)) if successes else None,
            "episode_rewards": rewards.tolist(),
            "episode_lengths": lengths.tolist(),
            "successes": [bool(s) for s in successes],
        }

    def _write_csv(self) -> None:
        """Write ``evaluations.csv`` again, with every record of ``history``: atomically, so that a
        link there is replaced rather than written through, and a reader never sees half a row."""
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=RECORD_SCALARS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(self.history)
        write_atomically(pathlib.Path(str(self.csv_path)), lambda file: file.write(text.getvalue().encode()))


def _check_arguments(
    eval_freq: int | None,
    eval_every_episodes: int | None,
    n_eval_episodes: int,
    success_threshold: int | None,
    success_fn: SuccessFn | None,
    reward_threshold: float | None,
) -> None:
    """Refuse a bad :class:`PeriodicEvalCallback` argument before anything is built."""
    if (eval_freq is None) == (eval_every_episodes is None):
        raise ValueError("give exactly one of eval_freq (env steps) and eval_every_episodes")
    for name, value in (("eval_freq", eval_freq), ("eval_every_episodes", eval_every_episodes)):
        if value is not None:
            check_positive_int(name, value)
    check_positive_int("n_eval_episodes", n_eval_episodes)
    if success_threshold is not None and success_fn is not None:
        raise ValueError("give at most one of success_threshold and success_fn")
    if success_fn is not None and not callable(success_fn):
        raise TypeError(f"success_fn must be callable, got {success_fn!r}")
    if reward_threshold is not None and not math.isfinite(reward_threshold):
        raise ValueError(f"reward_threshold must be finite, got {reward_threshold}")


def _as_vec_env(env: gym.Env | VecEnv | str) -> VecEnv:
    """A VecEnv of a Monitor-wrapped env, as ``evaluate_policy`` wants; an env id is made raw here
    and rebuilt like the training env once the model is known."""
    if isinstance(env, VecEnv):
        return env
    made = gym.make(env) if isinstance(env, str) else env
    monitored = made if is_wrapped(made, Monitor) else Monitor(made)
    return DummyVecEnv([lambda: monitored])


def _make_like_training(model: Any, env_id: str) -> gym.Env:
    """An eval env for an id, built as the model's training env was.

    A TabularQ built from that id rebuilds it (preset and all); a TabularQ built from an env object
    gets its tile coder or discretizer around ``gym.make``; other models (DQN) get ``gym.make``, as SB3 builds
    their training env from an id.
    """
    spec = getattr(model, "env_spec", None)
    if spec is not None and spec.env_id == env_id:
        return model.make_env()
    env = gym.make(env_id)
    tile_coder = getattr(model, "tile_coder", None)
    if tile_coder is not None:
        return TileCoding.from_config(env, tile_coder.config())
    discretizer = getattr(model, "discretizer", None)
    if discretizer is not None:
        output = (
            "multidiscrete" if isinstance(model.observation_space, gym.spaces.MultiDiscrete) else "discrete"
        )
        env = DiscretizeObservation.from_config(env, {**discretizer.config(), "output": output})
    return env


def _success_criterion(model: Any, eval_env: VecEnv) -> SuccessCriterion | None:
    """The model's preset criterion, or else the preset criterion of the eval env's id."""
    criterion = getattr(model, "success_criterion", None)
    if criterion is not None:
        return criterion
    specs = eval_env.get_attr("spec", indices=[0])
    env_id = getattr(specs[0], "id", None) if specs else None
    preset = get_preset(env_id) if env_id else None
    return preset.success if preset is not None else None
