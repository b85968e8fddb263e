"""The seam between the learn loops and the algorithms: :class:`TDRule`.

An algorithm gives its TD target in two forms, :meth:`TDRule.target` for one transition (the SB3
path) and :meth:`TDRule.batched_target` for a batch (the vector path); the rule hands it to the
table write, which knows no algorithm (:class:`~tabular_sb3.common.tabular.td_write.StepWrite`,
:class:`~tabular_sb3.common.tabular.traces.TraceWrite`,
:class:`~tabular_sb3.common.tabular.batched_write.BatchedWrite`). An algorithm whose transitions
wait for the next action (SARSA) or that writes another table than the acting one (Double Q)
overrides :meth:`TDRule.learn`, :meth:`TDRule.learn_final` and :meth:`TDRule.learn_batch` in its
own module, with the hooks below.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from tabular_sb3.common import masks
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy, EpsilonGreedy
from tabular_sb3.common.tabular.td_write import StepWrite
from tabular_sb3.common.tabular.traces import TraceWrite

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["ScalarWrite", "TDRule"]

#: The SB3 path's writes: one step, or with eligibility traces.
ScalarWrite = StepWrite | TraceWrite


class TDRule:
    """An algorithm's update rule for one ``learn`` call, on one of the two paths.

    The SB3 path gives it a scalar write (:attr:`table`) and the explorer; the vector path a
    batched write (:attr:`batch`) and the batched explorer. ``learn`` and ``learn_batch`` learn a
    transition at once by default; the hooks' defaults do nothing.

    :param model: the model learning
    :param explorer: the call's explorer (its draws are the model's random stream)
    :param write: the table write: a scalar one (SB3 path) or a batched one (vector path)
    """

    #: Whether the loop calls :meth:`after_actions` once the next actions are chosen.
    hooks_choice: ClassVar[bool] = False
    #: Whether :meth:`after_actions` reads whether each action was greedy (the explorer then
    #: looks at a state's values after a random action too).
    reads_greedy: ClassVar[bool] = False

    table: ScalarWrite
    batch: BatchedWrite
    #: ``values(rows)``: a state's action values, as the explorer and the targets read them.
    values: Callable[[list[int]], list[float]]

    def __init__(
        self,
        model: TabularAlgorithm,
        explorer: EpsilonGreedy | BatchedEpsilonGreedy,
        write: ScalarWrite | BatchedWrite,
    ) -> None:
        self.model = model
        self.gamma = model.gamma
        self.explorer = explorer
        self.q_rows = model.policy.q_rows
        if isinstance(write, BatchedWrite):
            self.batch = write
        else:
            self.table = write
            self.values = write.values
            #: A state's values as a bootstrap reads them (a max, an expectation): every action's,
            #: or only the valid actions' once :meth:`use_masks` switched the rule to masks.
            self.bootstrap_values: Callable[[list[int]], list[float]] = write.values
        #: The vector path's masks of the batch's next states while the rule is masked (else None).
        self.next_masks: np.ndarray | None = None

    def use_masks(self) -> None:
        """Bootstrap over valid actions only, for this ``learn`` call: on the SB3 path a state's
        rows carry their valid actions (:class:`~tabular_sb3.common.masks.MaskedRows`), on the
        vector path :attr:`next_masks` holds the batch's. A rule that reads values another way
        (Double Q's tables) extends it; an algorithm whose rule cannot says so with
        ``supports_masks = False`` on its class, and ``learn`` refuses masked envs."""
        if hasattr(self, "table"):
            self.bootstrap_values = masks.valid_values(self.values)

    def epsilon(self) -> float:
        """The explorer's epsilon now (the targets of the on-policy algorithms read it)."""
        return self.model.exploration_rate

    def start(self) -> None:
        """``learn`` starts, inside the loop's handling of non-finite updates (SARSA learns what
        waited from a previous call here)."""

    # ------------------------------------------------------------------ the targets
    def target(self, reward: float, next_rows: list[int]) -> float:
        """The TD target of a transition that did not terminate (the SB3 path).

        :param reward: the transition's reward
        :param next_rows: the active rows of the state reached
        """
        raise NotImplementedError(f"{type(self).__name__} gives no TD target")

    def batched_target(self, rewards: np.ndarray, next_rows: np.ndarray) -> np.ndarray:
        """The TD targets of a batch, as a new float64 array (the vector path); the write takes a
        terminated transition's reward instead of its entry here.

        :param rewards: the rewards
        :param next_rows: the rows of the states reached
        """
        raise NotImplementedError(f"{type(self).__name__} gives no batched TD target")

    # ------------------------------------------------------------------ the SB3 path
    def learn(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int], lr: float
    ) -> None:
        """Learn a transition of env ``env`` that did not end its episode, at once (SARSA
        overrides this to wait for the next action).

        :raises FloatingPointError: if the write would make the table non-finite (nothing written)
        """
        self.table.write(env, rows, action, self.target(reward, next_rows), lr, next_rows)

    def learn_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        """Learn an episode's last transition at once: ``next_rows`` is the truncated state to
        bootstrap from, or None where it terminated (no bootstrap)."""
        target = reward if next_rows is None else self.target(reward, next_rows)
        self.table.write(env, rows, action, target, lr, next_rows)
        self.table.end_episode(env)

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None) -> None:
        """The hook once the next actions are chosen (one per env, from 0), with whether each was
        greedy when :attr:`reads_greedy`; ``chosen`` None: ``learn`` ends and none will be."""

    def pending_state(self) -> list[Any] | None:
        """Transitions waiting for their next action, kept across ``learn`` calls (None: none)."""
        return None

    # ------------------------------------------------------------------ the vector path
    def learn_batch(
        self,
        cells: np.ndarray,
        rewards: np.ndarray,
        next_rows: np.ndarray,
        terminated: np.ndarray,
        dones: np.ndarray,
        real: np.ndarray | None,
        n_real: int,
        lr: float,
    ) -> None:
        """Learn a batch of transitions.

        :param cells: the flat table entries taken, ``row * n_actions + action``
        :param rewards: their rewards
        :param next_rows: the rows reached (the last observation's where an episode ended)
        :param terminated: which ended in a terminal state
        :param dones: which ended an episode (terminated or truncated)
        :param real: which are transitions (None: all); the others are left out
        :param n_real: how many are
        :param lr: the step size
        :raises ValueError: if the write would make the table non-finite (nothing written)
        """
        targets = self.batched_target(rewards, next_rows)
        self.batch.write(cells, targets, rewards, terminated, lr, real, n_real)

    def finish(self) -> None:
        """``learn`` returns (a rule holding a batch learns what it can)."""
