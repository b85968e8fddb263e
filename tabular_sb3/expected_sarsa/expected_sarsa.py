"""ExpectedSARSA: the target is the next state's value under the epsilon-greedy policy.

Expected SARSA (van Seijen et al., 2009) moves ``Q(s, a)`` towards
``r + gamma * sum_a' pi(a' | s') Q(s', a')``, ``pi`` the epsilon-greedy policy at the current
epsilon, whose greedy actions share ``1 - epsilon`` as the explorer shares its ties
(:func:`~tabular_sb3.common.tabular.explorer.expected_value`): SARSA's on-policy target without the
variance of the sampled next action, and with no transition waiting for it.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from tabular_sb3.common.masks import masked_expected_values
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import (
    BatchedEpsilonGreedy,
    EpsilonGreedy,
    expected_value,
    expected_values,
)
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule

__all__ = ["ExpectedSARSA", "ExpectedSARSARule"]


class ExpectedSARSARule(TDRule):
    """Expected SARSA's TD target: the reward plus the discounted epsilon-greedy expectation."""

    def target(self, reward: float, next_rows: list[int]) -> float:
        return reward + self.gamma * expected_value(self.bootstrap_values(next_rows), self.epsilon())

    def batched_target(self, rewards: np.ndarray, next_rows: np.ndarray) -> np.ndarray:
        if self.next_masks is not None:
            values = self.q_rows.take(next_rows, axis=0)
            return rewards + self.gamma * masked_expected_values(values, self.epsilon(), self.next_masks)
        return rewards + self.gamma * expected_values(self.q_rows.take(next_rows, axis=0), self.epsilon())


class ExpectedSARSA(TabularAlgorithm):
    """Expected SARSA (van Seijen et al., 2009) on a table, as a Stable-Baselines3 algorithm.

    TabularQ's interface with the expected next value under the current epsilon-greedy policy as
    the target: the same arguments, presets, callbacks, logger keys, ``predict`` and save format,
    except eligibility traces (an explicit ``trace_lambda > 0`` is refused, a preset's is dropped).

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import ExpectedSARSA
    >>> model = ExpectedSARSA("CliffWalking-v1", seed=0).learn(2_000)
    """

    algorithm_name: ClassVar[str] = "expected_sarsa"

    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        return ExpectedSARSARule(self, explorer, write)
