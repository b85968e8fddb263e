"""TabularSARSA: on-policy TD control, TabularQ with the next action's value as the target."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

from stable_baselines3.common.type_aliases import MaybeCallback

from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.tabular_q.batched_family import BatchedSARSA
from tabular_sb3.tabular_q.batched_rule import BatchedQLearning
from tabular_sb3.tabular_q.exploration import EpsilonGreedy, current_epsilon, expected_value
from tabular_sb3.tabular_q.q_lambda import WatkinsQLambda
from tabular_sb3.tabular_q.tabular_q import TabularQ
from tabular_sb3.tabular_q.updates import QLearning, RowCache

__all__ = ["SARSA", "SARSALambda", "TabularSARSA"]

SelfTabularSARSA = TypeVar("SelfTabularSARSA", bound="TabularSARSA")


class SARSA(QLearning):
    """SARSA's rule: ``Q(s, a) += step * (r + gamma * Q(s', a') - Q(s, a))``, ``a'`` the next
    action taken. An update waits in :attr:`pending` until the loop has chosen ``a'``, so the
    choice is made from the table before the update, as in Sutton & Barto's SARSA. At a time-limit
    truncation no ``a'`` is taken: the target uses the epsilon-greedy expectation at ``s'``.

    :param args: :class:`QLearning`'s arguments
    :param n_envs: the number of envs (each has one waiting transition at most)
    :param epsilon: the current probability of a random action, for truncations
    :param pending: transitions left waiting by the previous ``learn`` call
    :param resumed: whether this call continues their episodes (else they take the expectation)
    :param kwargs: :class:`QLearning`'s keyword arguments
    """

    hooks_choice = True
    reads_greedy = False  # SARSA(lambda) too: its traces are not cut after exploratory actions

    def __init__(
        self,
        *args: Any,
        n_envs: int,
        epsilon: Callable[[], float],
        pending: list[Any] | None = None,
        resumed: bool = False,
        **kwargs: Any,
    ) -> None:
        QLearning.__init__(self, *args, **kwargs)
        self._init_waiting(n_envs, epsilon, pending, resumed)

    def _init_waiting(
        self, n_envs: int, epsilon: Callable[[], float], pending: list[Any] | None, resumed: bool
    ) -> None:
        self._epsilon = epsilon
        self._next_action: int | None = None
        self._apply = self.update  # the base rule's update, which reads _next_action
        self.update = self._wait
        self.pending: list[Any] = list(pending) if pending and len(pending) == n_envs else [None] * n_envs
        if not resumed:
            self.after_actions(None, None)

    def _make_bootstrap(
        self, values: Callable[[list[int]], list[float]], cache: RowCache
    ) -> Callable[[list[int]], float]:
        rule = self
        # A grid's row is its values, read from the row cache (which traces do not keep).
        direct = self._one_row and not self.traces

        def bootstrap(next_rows: list[int]) -> float:
            action = rule._next_action
            next_values = cache[next_rows[0]] if direct else values(next_rows)
            if action is None:
                return expected_value(next_values, rule._epsilon())
            return next_values[action]

        return bootstrap

    def _wait(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        self.pending[env] = (rows, action, reward, next_rows, lr)

    def update_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        self._next_action = None
        self._apply(env, rows, action, reward, next_rows, lr)

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None = None) -> None:
        """Learn the waiting transitions, from the actions just chosen (None: the expectation)."""
        pending = self.pending
        for env, transition in enumerate(pending):
            if transition is not None:
                self._next_action = None if chosen is None else chosen[env]
                self._apply(env, *transition)
                pending[env] = None

    def pending_state(self) -> list[Any] | None:
        return self.pending if any(transition is not None for transition in self.pending) else None


class SARSALambda(SARSA, WatkinsQLambda):
    """SARSA(lambda) with replacing traces: Watkins's trace machinery, bootstrapping from the
    next action taken, and no cut after exploratory actions (SARSA follows its own policy)."""

    def __init__(
        self,
        *args: Any,
        n_envs: int,
        trace_lambda: float,
        traces: Any,
        epsilon: Callable[[], float],
        pending: list[Any] | None = None,
        resumed: bool = False,
        **kwargs: Any,
    ) -> None:
        WatkinsQLambda.__init__(
            self, *args, trace_lambda=trace_lambda, n_envs=n_envs, traces=traces, **kwargs
        )
        self._init_waiting(n_envs, epsilon, pending, resumed)


class TabularSARSA(TabularQ):
    """SARSA (Rummery & Niranjan, 1994) on a table, as a Stable-Baselines3 algorithm.

    TabularQ with an on-policy target: the value of the next action actually taken. It takes
    TabularQ's arguments, presets, callbacks, logger keys, ``predict`` and save format; with
    ``trace_lambda > 0`` it is SARSA(lambda) with replacing traces.

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import TabularSARSA
    >>> model = TabularSARSA("CliffWalking-v1", seed=0).learn(2_000)
    """

    algorithm_name: ClassVar[str] = "sarsa"
    batched_rule: ClassVar[bool] = True

    def _make_rule(
        self, n_envs: int, step_size: PerVisitStepSize | None, explorer: EpsilonGreedy
    ) -> QLearning:
        arguments: dict[str, Any] = {
            **self._rule_arguments(step_size),
            "n_envs": n_envs,
            "epsilon": current_epsilon(self),
            "pending": self._pending_updates,
            "resumed": self._continues_episode,
        }
        if self.trace_lambda > 0.0:
            return SARSALambda(**arguments, trace_lambda=self.trace_lambda, traces=self._traces)
        return SARSA(**arguments)

    def learn(
        self: SelfTabularSARSA,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "TabularSARSA",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfTabularSARSA:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )

    def _make_batched_rule(self, step_size: PerVisitStepSize | None, n_envs: int) -> BatchedQLearning:
        """The vector path's SARSA: each batch waits for the next actions (:class:`BatchedSARSA`)."""
        return BatchedSARSA(
            self.policy,
            self.gamma,
            self._td_stats,
            step_size,
            n_envs,
            epsilon=current_epsilon(self),
            pending=self._pending_updates,
            resumed=self._continues_episode,
        )
