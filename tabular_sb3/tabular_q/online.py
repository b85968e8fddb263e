"""The SB3-path learn loop of the tabular algorithms, a part of the model (TabularQ inherits it).

One loop for a VecEnv of any size: act, step, run the callbacks, learn the step's transitions with
the algorithm's update rule (:mod:`~tabular_sb3.tabular_q.updates`, built by ``_make_rule``, the
seam where the family differs), and log DQN's keys.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from operator import itemgetter
from typing import Any, cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common.schedules import PerVisitStepSize, step_size_parts
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.q_lambda import make_rule
from tabular_sb3.tabular_q.updates import QLearning

__all__ = ["OnlineLearning", "buffer_mean", "step_callbacks"]


def buffer_mean(buffer: Iterable[dict[str, Any]], key: str) -> float:
    """SB3's ``safe_mean`` of one key of the episode infos, bit for bit (the same float64 sum
    over the same values), without ``np.mean``'s Python-level steps: inside the loop, they were
    most of a log dump (see the performance page).

    :param buffer: the episode infos (``ep_info_buffer``), not empty
    :param key: ``"r"`` or ``"l"``
    """
    values = np.fromiter(map(itemgetter(key), buffer), np.float64)
    return float(np.add.reduce(values)) / len(values)


def step_callbacks(callback: BaseCallback, step_locals: dict[str, Any]) -> Callable[..., bool] | None:
    """What the loop calls after each env step, as DQN's ``collect_rollouts`` does: the callbacks
    get the step's locals (``actions``, ``new_obs``, ``rewards``, ``dones``, ``infos``) and their
    ``on_step`` says whether to go on. None when nothing listens: ``learn`` was given no callback,
    and SB3's stand-in (an empty ``ConvertCallback``) would return True at every step.

    :param callback: the callback ``learn`` runs
    :param step_locals: the locals dict the callbacks read, updated in place at every step
    """
    if type(callback) is ConvertCallback and callback.callback is None:
        return None
    update_locals, on_step = callback.update_locals, callback.on_step

    def call_back(actions: Any, new_obs: Any, rewards: Any, dones: Any, infos: Any) -> bool:
        step_locals["actions"], step_locals["new_obs"], step_locals["rewards"] = actions, new_obs, rewards
        step_locals["dones"], step_locals["infos"] = dones, infos
        update_locals(step_locals)
        return on_step()

    return call_back


class OnlineLearning:
    """``learn`` on an SB3 VecEnv: the loop, the rule it builds, and DQN's logs."""

    _last_obs: Any  # as BaseAlgorithm's
    _active_explorer: EpsilonGreedy | None  # learn's explorer, while it runs

    def _learn_online(
        self: Any, callback: BaseCallback, total_timesteps: int, log_interval: int | None
    ) -> None:
        """The SB3-path loop, for a VecEnv of any size: act, step, run the callbacks, learn.

        Like DQN, each step's callbacks run before its transition is learned, and the model's
        state is that of a stopped training (``on_step`` returning False) whatever ends the loop:
        ``_last_obs`` is the env's current observation from the moment it is stepped.
        """
        env = cast(VecEnv, self.env)  # learn() checked it is set
        policy = self.policy
        step_size, constant_lr = step_size_parts(self.lr_schedule)
        explorer = self._active_explorer = EpsilonGreedy(policy.n_actions, self._rng, self._pending_draws)
        rule = self._make_rule(env.num_envs, step_size, explorer)
        explorer.track_greedy = rule.reads_greedy
        # The rule's row caches must see every write: refuse writes from elsewhere meanwhile.
        policy.q_table.flags.writeable = policy.visits.flags.writeable = False
        try:
            in_rollout = self._steps(
                env, callback, total_timesteps, log_interval, rule, explorer, constant_lr
            )
        finally:
            policy.q_table.flags.writeable = policy.visits.flags.writeable = True
            self._active_explorer = None
            self._pending_draws = explorer.pending()
            self._traces = rule.trace_state()
            self._pending_updates = rule.pending_state()
        if in_rollout:
            callback.on_rollout_end()

    def _make_rule(
        self: Any, n_envs: int, step_size: PerVisitStepSize | None, explorer: EpsilonGreedy
    ) -> QLearning:
        """The update rule of one ``learn`` call: the seam where the tabular algorithms differ.

        :param n_envs: the number of envs
        :param step_size: per-visit step sizes, or None for the loop's ``lr``
        :param explorer: the call's explorer (its draws are the model's random stream)
        """
        return make_rule(
            **self._rule_arguments(step_size),
            trace_lambda=self.trace_lambda,
            n_envs=n_envs,
            traces=self._traces,
        )

    def _rule_arguments(self: Any, step_size: PerVisitStepSize | None) -> dict[str, Any]:
        """The arguments every rule of the family takes: the table, its counts and the loss record."""
        policy = self.policy
        return {
            "q_rows": policy.q_rows,
            "visits": policy.visits,
            "gamma": self.gamma,
            "stats": self._td_stats,
            "step_size": step_size,
            "one_row": not policy.tiled,
        }

    def _steps(
        self: Any,
        env: VecEnv,
        callback: BaseCallback,
        total_timesteps: int,
        log_interval: int | None,
        rule: QLearning,
        explorer: EpsilonGreedy,
        constant_lr: float | None,
    ) -> bool:
        """Step until ``total_timesteps`` or a callback stops; returns whether a rollout is open."""
        choose, choose_all, values, update = explorer.choose, explorer.choose_all, rule.values, rule.update
        hooks_choice, n_envs, policy = rule.hooks_choice, env.num_envs, self.policy
        to_rows = policy.row_lists.rows_one_env if n_envs == 1 else policy.row_lists.rows
        step_locals: dict[str, Any] = {"self": self, "env": env, "callback": callback}  # not locals()
        step_locals.update(total_timesteps=total_timesteps, log_interval=log_interval)
        call_back, action_start = step_callbacks(callback, step_locals), policy.action_start
        rows = to_rows(self._last_obs)
        in_rollout = False
        while self.num_timesteps < total_timesteps:
            if not in_rollout:
                callback.on_rollout_start()
                in_rollout = True
            if n_envs == 1:  # SB3's usual single env: no per-env lists
                chosen = [choose(rows[0], self.exploration_rate, values)]
                greedy = [explorer.was_greedy] if explorer.track_greedy else None
            else:
                chosen, greedy = choose_all(rows, self.exploration_rate, values)
            if hooks_choice:
                self._after_choice(rule, chosen, greedy)
            actions = np.array(chosen) + action_start if action_start else np.array(chosen)
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += n_envs
            self._last_obs = new_obs
            if call_back is not None and not call_back(actions, new_obs, rewards, dones, infos):
                return in_rollout

            progress = 1.0 - self.num_timesteps / total_timesteps
            self._current_progress_remaining = progress
            lr = constant_lr if constant_lr is not None else self.lr_schedule(progress)
            next_rows = to_rows(new_obs)
            if n_envs == 1 and not dones.item():  # SB3's usual single env, mid-episode: no lists
                try:
                    update(0, rows[0], chosen[0], rewards.item(), next_rows[0], lr)
                except FloatingPointError as error:
                    raise self._non_finite_update(error, 0) from None
                self._n_updates += 1
                n_done = 0
            else:
                n_done = self._learn_step(rule, rows, chosen, rewards, next_rows, dones, infos, lr)
            rows = next_rows
            self.exploration_rate = self.exploration_schedule(progress)
            if n_done:
                self._episodes_ended(n_done, log_interval)
                callback.on_rollout_end()
                in_rollout = False
        return in_rollout

    def _learn_step(
        self: Any,
        rule: QLearning,
        rows: list[list[int]],
        chosen: list[int],
        rewards: np.ndarray,
        next_rows: list[list[int]],
        dones: np.ndarray,
        infos: list[dict[str, Any]],
        lr: float,
    ) -> int:
        """Learn one VecEnv step's transitions; returns how many episodes ended in it."""
        done_list = dones.tolist()
        n_done = done_list.count(True)
        if n_done:
            self._update_info_buffer(infos, dones)
        update = rule.update
        for i, (state, action, reward, done) in enumerate(
            zip(rows, chosen, rewards.tolist(), done_list, strict=True)
        ):
            try:
                if done:
                    rule.update_final(i, state, action, reward, self._bootstrap_rows(infos[i]), lr)
                else:
                    update(i, state, action, reward, next_rows[i], lr)
            except FloatingPointError as error:
                raise self._non_finite_update(error, i) from None
            if done and rule.traces:
                rule.end_episode(i)
        self._n_updates += len(done_list)
        return n_done

    def _after_choice(self: Any, rule: QLearning, chosen: list[int], greedy: list[bool]) -> None:
        """The rule's hook once the next actions are chosen (a waiting update may fail there)."""
        try:
            rule.after_actions(chosen, greedy)
        except FloatingPointError as error:
            raise self._non_finite_update(error, 0) from None

    def _episodes_ended(self: Any, n_done: int, log_interval: int | None) -> None:
        """Count the episodes that ended in a step, dumping the logs every ``log_interval`` of them,
        and record DQN's ``train/*`` keys, as DQN's ``train()`` at a rollout's end."""
        for _ in range(n_done):
            self._episode_num += 1
            if log_interval is not None and self._episode_num % log_interval == 0:
                self.dump_logs()
        self._record_train(exact=False)

    def _non_finite_update(self: Any, error: FloatingPointError, env_index: int) -> ValueError:
        return ValueError(
            f"non-finite TD update at timestep {self.num_timesteps} (env {env_index}): {error}; "
            "the table was left as it was before this transition"
        )

    def _bootstrap_rows(self: Any, info: dict[str, Any]) -> list[int] | None:
        """The state to bootstrap from at an episode's end: the terminal observation if truncated."""
        if info.get("TimeLimit.truncated", False) and "terminal_observation" in info:
            return self.policy.feature_rows(info["terminal_observation"])[0]
        return None

    # -------------------------------------------------------------------- logging
    def dump_logs(self: Any) -> None:
        """Write the logs, with DQN's keys and DQN's choice of what goes to TensorBoard."""
        logger = self.logger
        ep_info_buffer = self.ep_info_buffer if self.ep_info_buffer is not None else deque()
        ep_success_buffer = self.ep_success_buffer if self.ep_success_buffer is not None else deque()
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(ep_info_buffer) > 0 and len(ep_info_buffer[0]) > 0:
            logger.record("rollout/ep_rew_mean", buffer_mean(ep_info_buffer, "r"))
            logger.record("rollout/ep_len_mean", buffer_mean(ep_info_buffer, "l"))
        logger.record("rollout/exploration_rate", self.exploration_rate)
        logger.record("time/fps", fps)
        logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if len(ep_success_buffer) > 0:
            logger.record("rollout/success_rate", safe_mean(list(ep_success_buffer)))
        self._record_train()
        self._td_stats.reset()
        logger.record(
            "tabular/visited_fraction", float(np.count_nonzero(self.policy.visits)) / self.policy.visits.size
        )
        logger.dump(step=self.num_timesteps)

    def _record_train(self: Any, exact: bool = True) -> None:
        """Record DQN's ``train/*`` keys, as DQN's ``train()`` does: at rollout ends, when
        ``learn`` returns and in :meth:`dump_logs`. ``train/n_updates`` counts TD updates, one a
        transition (DQN's counts gradient steps); ``train/loss`` is the mean Huber loss of the TD
        errors since the last dump (at rollout ends, of those summed so far, in blocks:
        ``exact=False``); ``train/learning_rate`` is the schedule's value, or with per-visit step
        sizes the mean step size applied since the last record."""
        self.logger.record("train/learning_rate", self._applied_learning_rate())
        loss = self._td_stats.mean_loss(exact)
        if loss is not None:
            self.logger.record("train/loss", loss)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _applied_learning_rate(self: Any) -> float:
        """The schedule's current value, or the mean per-visit step size applied since the last call."""
        scheduled = float(self.lr_schedule(self._current_progress_remaining))
        stats, updates = self._td_stats, self._n_updates - self._updates_at_rate_record
        self._updates_at_rate_record = self._n_updates
        rate_sum, stats.rate_sum = stats.rate_sum, 0.0
        if step_size_parts(self.lr_schedule)[0] is None:
            return scheduled
        if updates > 0:
            # Each update applies one step size per active row: n_tilings of them under tile coding.
            self._applied_rate = rate_sum / (
                updates * (self.policy.observation_sizes[0] if self.policy.tiled else 1)
            )
        return scheduled if self._applied_rate is None else self._applied_rate
