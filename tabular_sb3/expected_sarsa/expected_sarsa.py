"""ExpectedSARSA: TabularQ whose target is the next state's value under the epsilon-greedy policy."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

from stable_baselines3.common.type_aliases import MaybeCallback

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.batched_family import BatchedExpectedSARSA
from tabular_sb3.tabular_q.batched_rule import BatchedQLearning
from tabular_sb3.tabular_q.exploration import EpsilonGreedy, current_epsilon, expected_value
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.updates import QLearning, RowCache

__all__ = ["ExpectedSARSA", "ExpectedSARSARule"]

SelfExpectedSARSA = TypeVar("SelfExpectedSARSA", bound="ExpectedSARSA")


class ExpectedSARSARule(QLearning):
    """Expected SARSA's rule: ``Q(s, a) += step * (r + gamma * E[Q(s', A')] - Q(s, a))``, the
    expectation under the epsilon-greedy policy at the current epsilon, ties shared as the
    explorer shares them (:func:`~tabular_sb3.tabular_q.updates.expected_value`).

    :param args: :class:`QLearning`'s arguments
    :param epsilon: the current probability of a random action
    :param kwargs: :class:`QLearning`'s keyword arguments
    """

    def __init__(self, *args: Any, epsilon: Callable[[], float], **kwargs: Any) -> None:
        self._epsilon = epsilon
        super().__init__(*args, **kwargs)

    def _make_bootstrap(
        self, values: Callable[[list[int]], list[float]], cache: RowCache
    ) -> Callable[[list[int]], float]:
        epsilon = self._epsilon
        if self._one_row:  # a grid's row is its values
            return lambda next_rows: expected_value(cache[next_rows[0]], epsilon())
        return lambda next_rows: expected_value(values(next_rows), epsilon())


class ExpectedSARSA(TabularQ):
    """Expected SARSA (van Seijen et al., 2009) on a table, as a Stable-Baselines3 algorithm.

    TabularQ with the expected next value under the current epsilon-greedy policy as the target:
    SARSA's on-policy answer without the variance of the sampled next action. It takes TabularQ's
    arguments, presets, callbacks, logger keys, ``predict`` and save format, except eligibility
    traces: an explicit ``trace_lambda > 0`` is refused, and a preset's is not applied.

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import ExpectedSARSA
    >>> model = ExpectedSARSA("CliffWalking-v1", seed=0).learn(2_000)
    """

    algorithm_name: ClassVar[str] = "expected_sarsa"
    batched_rule: ClassVar[bool] = True
    supports_traces: ClassVar[bool] = False

    def _make_rule(
        self, n_envs: int, step_size: PerVisitStepSize | None, explorer: EpsilonGreedy
    ) -> QLearning:
        return ExpectedSARSARule(**self._rule_arguments(step_size), epsilon=current_epsilon(self))

    def learn(
        self: SelfExpectedSARSA,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "ExpectedSARSA",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfExpectedSARSA:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )

    def _make_batched_rule(self, step_size: PerVisitStepSize | None, n_envs: int) -> BatchedQLearning:
        """The vector path's Expected SARSA (:class:`BatchedExpectedSARSA`)."""
        arguments = (self.policy, self.gamma, self._td_stats, step_size, n_envs)
        return BatchedExpectedSARSA(*arguments, epsilon=current_epsilon(self))
