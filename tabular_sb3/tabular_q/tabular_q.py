"""TabularQ: Q-learning on a table, as a Stable-Baselines3 algorithm.

Q-learning (Watkins, 1989) moves the value of the pair taken towards the reward plus the
discounted value of the best action in the state reached::

    Q(s, a) += lr * (r + gamma * max_a' Q(s', a') - Q(s, a))

:class:`QLearning` gives that target, for one transition and for a batch; the table write and the
learn loops are the family's (:mod:`tabular_sb3.common.tabular`). :class:`WatkinsQLambda` adds
eligibility traces.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from tabular_sb3.common import kernels
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.common.tabular.batched_write import BatchedWrite, row_max
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy, EpsilonGreedy
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule
from tabular_sb3.common.tabular.traces import TraceWrite

__all__ = ["QLearning", "TabularQ", "WatkinsQLambda"]


class QLearning(TDRule):
    """Q-learning's TD target: the reward plus the discounted greedy value of the next state."""

    def target(self, reward: float, next_rows: list[int]) -> float:
        return reward + self.gamma * max(self.bootstrap_values(next_rows))

    def batched_target(self, rewards: np.ndarray, next_rows: np.ndarray) -> np.ndarray:
        if self.next_masks is not None:  # the valid actions' max (masks.masked_out's -inf elsewhere)
            values = np.where(self.next_masks, self.q_rows.take(next_rows, axis=0), -np.inf)
            return rewards + self.gamma * values.max(axis=1).astype(np.float64, copy=False)
        if not self.batch.compiled:
            next_best = row_max(self.q_rows.take(next_rows, axis=0))
            return rewards + self.gamma * next_best.astype(np.float64, copy=False)
        return kernels.greedy_targets(self.q_rows, next_rows, rewards, self.gamma)  # the same, in one pass


class WatkinsQLambda(QLearning):
    """Watkins's Q(lambda): Q-learning's target, written with replacing eligibility traces
    (:class:`~tabular_sb3.common.tabular.traces.TraceWrite`), each env's traces cut when its next
    action is exploratory, since the backup then no longer follows the greedy policy."""

    hooks_choice = True
    reads_greedy = True
    table: TraceWrite

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None) -> None:
        for env, was_greedy in enumerate(greedy or ()):
            if not was_greedy:
                self.table.cut(env)


class TabularQ(TabularAlgorithm):
    """Tabular Q-learning (Watkins, 1989) with DQN's interface.

    The model keeps one action value per (observation, action) pair in ``q_table`` and updates it
    after every env step with ``Q(s, a) += lr * (r + gamma * max_a' Q(s', a') - Q(s, a))``. There is
    no replay buffer and no network, so DQN's buffer and network arguments are refused.

    ``TabularQ(env)`` and ``TabularQ("TabularPolicy", env)`` are equivalent: the first argument is
    the policy only if it names one. Terminal and truncated episodes, exploration, greedy ties,
    Gymnasium vector envs and when callbacks fire are described on the algorithm's docs page
    (``docs/modules/tabular_q.md``).

    :param policy: the policy class or alias, ``"TabularPolicy"``, or the env when no policy is named
    :param env: the environment to learn from: a ``gym.Env``, a ``VecEnv``, a Gymnasium
        ``VectorEnv`` with discrete observations, or a registered env id. An id with a preset
        (``tabular_sb3.common.presets``) is built by it: ``TabularQ("MountainCar-v0")`` discretizes
        MountainCar and takes the preset's hyperparameters as defaults
    :param learning_rate: the step size, a float or a schedule of the remaining progress (1 to 0):
        SB3's ``ConstantSchedule``, ``LinearSchedule``, ``FloatSchedule`` or a
        ``tabular_sb3.common.schedules`` class (other callables are refused: the model file could
        not store them). None (the default, as for the hyperparameters below): the preset's, else 0.1
    :param gamma: the discount factor, in [0, 1] (default: the preset's, else 0.99)
    :param exploration_fraction: fraction of training over which epsilon decays, in [0, 1]
        (default: the preset's, else 0.1)
    :param exploration_initial_eps: initial probability of a random action, in [0, 1]
        (default: the preset's, else 1.0)
    :param exploration_final_eps: final probability of a random action, in [0, 1]
        (default: the preset's, else 0.05)
    :param q_init: initial action values: a constant, or a ``(low, high)`` pair drawn uniformly
        from the model's generator, as the course lab's ``(-1, 1)`` (default: the preset's, else 0.0)
    :param trace_lambda: lambda of Watkins's Q(lambda) with replacing eligibility traces, in [0, 1];
        0 (the default, unless the preset sets it) is one-step Q-learning
    :param stats_window_size: episodes averaged in ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``
    :param tensorboard_log: the folder for TensorBoard runs (None: no TensorBoard)
    :param policy_kwargs: arguments of :class:`TabularPolicy` (``dtype``, ``max_table_bytes``)
    :param verbose: 0 silent, 1 training logs, 2 debug
    :param seed: seed for the model's generator and SB3's ``set_random_seed``
    :param device: accepted as in SB3 (``"auto"`` included); the table always lives on the CPU
    :param preset: the preset of an env id to use (default ``"default"``), e.g. ``"lab"`` for the
        course lab's exact settings; only with an env id
    :param _init_setup_model: whether to build the table now (``load`` builds it later)

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("FrozenLake-v1", seed=0).learn(2_000)
    >>> model.q_table.shape
    (16, 4)
    """

    algorithm_name: ClassVar[str] = "tabular_q"
    supports_traces: ClassVar[bool] = True

    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        if isinstance(write, TraceWrite):
            return WatkinsQLambda(self, explorer, write)
        return QLearning(self, explorer, write)
