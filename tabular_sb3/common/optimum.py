"""The exact optimum of a small env: value iteration on its transition table ``P``.

Gymnasium's toy-text envs (FrozenLake, Taxi, CliffWalking) expose their dynamics as
``env.unwrapped.P[s][a] = [(probability, next_state, reward, terminated), ...]``. From it,
:func:`value_iteration` computes Q*, V* and the optimal actions of every state, and
:meth:`Optimum.policy_values` evaluates any deterministic policy exactly, so a learned table can be
compared with the truth rather than with another run.

>>> import gymnasium as gym
>>> from tabular_sb3.common.optimum import value_iteration
>>> optimum = value_iteration(gym.make("CliffWalking-v1"), gamma=1.0)
>>> float(optimum.v[36])  # the start: 13 steps along the cliff's edge
-13.0

This module depends on numpy, Gymnasium and the standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from tabular_sb3.common import masks
from tabular_sb3.common.checks import check_int, check_range, is_int, is_real, shown
from tabular_sb3.common.undiscounted import undiscounted_values

__all__ = ["MAX_EVALUATED_STATES", "Optimum", "Transitions", "initial_state_distribution", "value_iteration"]

#: The most states :meth:`Optimum.policy_values` evaluates: it solves a dense linear system.
MAX_EVALUATED_STATES = 4096


@dataclass(frozen=True)
class Transitions:
    """An env's ``P`` as flat arrays: transition ``i`` leaves pair ``pair[i] = s * n_actions + a``.

    :param n_states: the number of states (``observation_space.n``)
    :param n_actions: the number of actions (``action_space.n``)
    :param pair: the state-action pair each transition leaves
    :param prob: its probability
    :param next_state: the state it enters
    :param reward: its reward
    :param terminated: whether it ends the episode (nothing is bootstrapped after it)
    """

    n_states: int
    n_actions: int
    pair: np.ndarray
    prob: np.ndarray
    next_state: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray

    @classmethod
    def from_env(cls, env: Any) -> Transitions:
        """Read ``env.unwrapped.P``, checking its shape against the env's spaces.

        :param env: a Gymnasium env (wrappers allowed) whose unwrapped env has ``P``
        :raises TypeError: for an env without ``P``, or without Discrete spaces
        :raises ValueError: for a ``P`` that does not match the spaces or holds bad transitions
        """
        base = getattr(env, "unwrapped", env)
        table = getattr(base, "P", None)
        if table is None:
            raise TypeError(
                f"{type(base).__name__} has no transition table P; value iteration needs an env in "
                "Gymnasium's toy-text format (FrozenLake, Taxi, CliffWalking)"
            )
        n_states = _discrete_size("observation_space", env.observation_space)
        n_actions = _discrete_size("action_space", env.action_space)
        if len(table) != n_states or any(s not in table for s in range(n_states)):
            raise ValueError(f"P must have an entry for each of the {n_states} states 0..{n_states - 1}")
        rows: list[tuple[int, float, int, float, bool]] = []
        for s in range(n_states):
            if len(table[s]) != n_actions or any(a not in table[s] for a in range(n_actions)):
                raise ValueError(f"P[{s}] must have an entry for each of the {n_actions} actions")
            for a in range(n_actions):
                rows.extend(_read_outcomes(s, a, table[s][a], n_states, s * n_actions + a))
        pair, prob, next_state, reward, terminated = zip(*rows, strict=True)
        return cls(
            n_states=n_states,
            n_actions=n_actions,
            pair=np.asarray(pair, dtype=np.int64),
            prob=np.asarray(prob, dtype=np.float64),
            next_state=np.asarray(next_state, dtype=np.int64),
            reward=np.asarray(reward, dtype=np.float64),
            terminated=np.asarray(terminated, dtype=bool),
        )

    def backup(self, v: np.ndarray, gamma: float) -> np.ndarray:
        """One Bellman backup: ``Q(s, a) = sum p * (r + gamma * V(s'))``, with no ``V(s')`` after an end.

        :param v: a value per state
        :param gamma: the discount factor
        :return: the action values, shape ``(n_states, n_actions)``
        """
        continued = np.where(self.terminated, 0.0, gamma * v[self.next_state])
        q = np.bincount(self.pair, self.prob * (self.reward + continued), self.n_states * self.n_actions)
        return q.reshape(self.n_states, self.n_actions)

    def terminal_states(self) -> np.ndarray:
        """A mask of the states entered only by transitions that end the episode (a goal, a hole)."""
        entered_ending = np.zeros(self.n_states, dtype=bool)
        entered_going_on = np.zeros(self.n_states, dtype=bool)
        entered_ending[self.next_state[self.terminated]] = True
        entered_going_on[self.next_state[~self.terminated]] = True
        return entered_ending & ~entered_going_on


def _discrete_size(name: str, space: Any) -> int:
    if not isinstance(space, spaces.Discrete):
        raise TypeError(f"value iteration needs a Discrete {name}, got {space}")
    if int(space.start) != 0:
        raise ValueError(f"value iteration needs a Discrete {name} starting at 0, got start={space.start}")
    return int(space.n)


def _read_outcomes(s: int, a: int, outcomes: Any, n_states: int, pair: int) -> list[tuple[Any, ...]]:
    """Check the outcomes ``P[s][a]`` and return them as rows of :class:`Transitions`."""
    where = f"P[{s}][{a}]"
    if not isinstance(outcomes, (list, tuple)) or not outcomes:
        raise ValueError(f"{where} must be a non-empty list of (prob, next_state, reward, terminated)")
    rows = []
    for outcome in outcomes:
        if not isinstance(outcome, (list, tuple)) or len(outcome) != 4:
            raise ValueError(f"{where} holds {outcome!r}, not a (prob, next_state, reward, terminated)")
        prob, next_state, reward, terminated = outcome
        if not 0.0 <= _as_float(prob) <= 1.0:
            raise ValueError(f"{where} has a probability {shown(prob)} outside [0, 1]")
        check_int(f"the next state in {where}", next_state, low=0, high=n_states - 1)
        if not math.isfinite(_as_float(reward)):
            raise ValueError(f"{where} has a reward {shown(reward)} that is not a finite number")
        # bool("no") is True: only a flag or 0/1 says whether the transition ends the episode.
        if not (isinstance(terminated, (bool, np.bool_)) or (is_int(terminated) and terminated in (0, 1))):
            raise TypeError(
                f"{where} has terminated={shown(terminated)} ({type(terminated).__name__}), not a bool"
            )
        rows.append((pair, float(prob), int(next_state), float(reward), bool(terminated)))
    total = sum(row[1] for row in rows)
    if abs(total - 1.0) > 1e-9:
        raise ValueError(f"the probabilities of {where} sum to {total}, not 1")
    return rows


def _as_float(value: Any) -> float:
    """``value`` as a float; NaN for anything else, and for an int too large for a float (a
    reward of ``10**400``), so that the caller's range check refuses it with a ValueError."""
    if not is_real(value):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def initial_state_distribution(env: Any) -> np.ndarray | None:
    """The env's start-state probabilities, from ``env.unwrapped.initial_state_distrib``.

    FrozenLake, Taxi and CliffWalking expose it (Taxi's start is random over 300 states).

    :param env: a Gymnasium env (wrappers allowed)
    :return: a probability per state, or None when the env does not expose it
    :raises ValueError: if it does not sum to 1 or does not match the observation space
    """
    base = getattr(env, "unwrapped", env)
    found = getattr(base, "initial_state_distrib", None)
    if found is None:
        return None
    try:
        distribution = np.asarray(found, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"initial_state_distrib must be probabilities, got {shown(found)}") from None
    n_states = _discrete_size("observation_space", env.observation_space)
    # NaN compares false to everything: checked first, or it would pass as a distribution.
    valid = distribution.shape == (n_states,) and bool(np.all(np.isfinite(distribution)))
    if not valid or np.any(distribution < 0) or abs(distribution.sum() - 1) > 1e-9:
        raise ValueError(
            f"initial_state_distrib must be {n_states} non-negative probabilities summing to 1, "
            f"got shape {distribution.shape} summing to {distribution.sum()}"
        )
    return distribution


@dataclass(frozen=True)
class Optimum:
    """What :func:`value_iteration` found.

    :param q: Q*, shape ``(n_states, n_actions)``
    :param v: V*, the row maxima of ``q`` (with ``epsilon``, the epsilon-greedy values)
    :param optimal: a mask of the optimal actions: within ``action_tolerance`` of their row's max
    :param gamma: the discount factor it was computed for
    :param iterations: the sweeps value iteration took
    :param transitions: the env's dynamics, for :meth:`policy_values`
    :param initial: the start-state distribution, or None when the env does not expose it
    :param terminal: a mask of the terminal states (entered only by episode-ending transitions)
    :param epsilon: the exploration the values include: 0 for Q*, else the best epsilon-greedy
        policy's (see :func:`value_iteration`)
    :param masks: the valid actions of each state, when the optimum was restricted to them
    """

    q: np.ndarray
    v: np.ndarray
    optimal: np.ndarray
    gamma: float
    iterations: int
    transitions: Transitions
    initial: np.ndarray | None
    terminal: np.ndarray
    epsilon: float = 0.0
    masks: np.ndarray | None = None

    def policy_values(self, actions: Any) -> np.ndarray:
        """The exact value of each state under the policy ``actions[s]`` (epsilon-greedy around
        it when the optimum's ``epsilon`` is above 0).

        It solves the Bellman equation of the policy. With gamma 1, a state from which the policy
        may never end the episode and still collects reward has no finite value: it is NaN, as is
        any state that reaches such a state with positive probability.

        :param actions: an action per state
        :return: a value per state
        :raises ValueError: for actions of the wrong shape or out of range, or too many states
        """
        t = self.transitions
        actions = self._checked_actions(actions)
        if t.n_states > MAX_EVALUATED_STATES:
            raise ValueError(
                f"exact policy evaluation solves a dense system: at most {MAX_EVALUATED_STATES} states"
            )
        source = t.pair // t.n_actions
        chosen = actions[source] == t.pair % t.n_actions
        # Each transition weighs by the probability that the policy takes its action.
        weight = np.where(chosen, 1.0 - self.epsilon, 0.0) + masks.random_share(self.masks, t, self.epsilon)
        prob, nxt, going_on = t.prob * weight, t.next_state, ~t.terminated
        reward = np.bincount(source, prob * t.reward, t.n_states)
        matrix = np.zeros((t.n_states, t.n_states))
        np.add.at(matrix, (source[going_on], nxt[going_on]), prob[going_on])
        if self.gamma < 1.0:
            return np.linalg.solve(np.eye(t.n_states) - self.gamma * matrix, reward)
        return undiscounted_values(matrix, reward, source[~going_on & (prob > 0)], t.n_states)

    def _checked_actions(self, actions: Any) -> np.ndarray:
        t = self.transitions
        actions = np.asarray(actions)
        if actions.shape != (t.n_states,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(
                f"actions must be {t.n_states} integers, got shape {actions.shape} of {actions.dtype}"
            )
        if np.any(actions < 0) or np.any(actions >= t.n_actions):
            raise ValueError(f"actions must lie in 0..{t.n_actions - 1}")
        masks.refuse_invalid_actions(self.masks, actions)
        return actions

    def decision_states(self) -> np.ndarray:
        """A mask of the states where an episode may have to choose an action, under some policy.

        The start states, and every state entered from one of them by a transition that does not
        end the episode, whatever the actions. A state entered only by an ending transition (a
        hole, a goal, Taxi's passenger at its destination) is not one, nor one never entered (the
        cliff). Without a start distribution, every state that is not terminal starts.

        :return: the mask, one entry per state

        >>> import gymnasium as gym
        >>> int(value_iteration(gym.make("Taxi-v4"), gamma=0.99).decision_states().sum())
        400
        """
        t = self.transitions
        reached = self.initial > 0 if self.initial is not None else ~self.terminal
        going_on = ~t.terminated & (t.prob > 0)
        source, target = t.pair[going_on] // t.n_actions, t.next_state[going_on]
        while True:
            grown = reached.copy()
            grown[target[reached[source]]] = True
            if np.array_equal(grown, reached):
                return reached
            reached = grown

    def suboptimal_states(self, actions: Any) -> np.ndarray:
        """A mask of the states an episode can reach (:meth:`decision_states`) where ``actions[s]``
        is not one of the optimal actions.

        :param actions: an action per state
        :return: the mask, one entry per state
        """
        return self.decision_states() & ~self._is_optimal(actions)

    def optimal_action_rate(self, actions: Any) -> float:
        """The share of the states an episode can reach where ``actions[s]`` is optimal.

        :param actions: an action per state
        """
        return float(self._is_optimal(actions)[self.decision_states()].mean())

    def _is_optimal(self, actions: Any) -> np.ndarray:
        actions = self._checked_actions(actions)
        return self.optimal[np.arange(actions.size), actions]

    def value_gap(self, actions: Any) -> float:
        """V* minus the policy's value, averaged over the start states.

        :param actions: an action per state
        :return: the gap (``inf`` when the policy's value is not finite from a start state); over
            the non-terminal states, uniformly, when the env exposes no start distribution
        """
        values = self.policy_values(actions)
        weights = self.initial
        if weights is None:
            weights = (~self.terminal).astype(np.float64) / max(1, int(np.count_nonzero(~self.terminal)))
        used = weights > 0
        if np.any(np.isnan(values[used])):
            return float("inf")
        return float(np.dot(weights[used], self.v[used] - values[used]))


def value_iteration(
    env: Any,
    gamma: float,
    tolerance: float = 1e-12,
    max_iterations: int = 100_000,
    action_tolerance: float = 1e-6,
    epsilon: float = 0.0,
    action_masks: Any = None,
) -> Optimum:
    """Q*, V* and the optimal actions of an env exposing ``P``, by value iteration.

    It sweeps ``V(s) = max_a sum p * (r + gamma * V(s'))`` from ``V = 0`` until no value moves by
    more than ``tolerance``. A terminating transition bootstraps nothing, as in TabularQ.

    :param env: a Gymnasium env with Discrete spaces whose unwrapped env has ``P`` in the toy-text
        format ``P[s][a] = [(prob, next_state, reward, terminated), ...]`` (wrappers allowed)
    :param gamma: the discount factor, in [0, 1]; use the model's ``gamma`` to compare with it
    :param tolerance: the largest change of a value in the last sweep, > 0
    :param max_iterations: the most sweeps before giving up
    :param action_tolerance: an action is optimal when its Q* is within this of its state's best
    :param epsilon: 0 (the default) for Q*; above 0, the action values of the best epsilon-greedy
        policy, ``V(s) = (1 - epsilon) * max_a Q(s, a) + epsilon * mean_a Q(s, a)``: what SARSA and
        Expected SARSA learn at a constant epsilon
    :param action_masks: the valid actions every max, mean and optimal action is restricted to, as
        ``(n_states, n_actions)`` flags, or True: Taxi-v4's ``action_mask(s)``; None: all
    :return: the :class:`Optimum`
    :raises TypeError: for an env without ``P`` or without Discrete spaces
    :raises ValueError: for bad arguments, a malformed ``P``, or values that do not converge (e.g.
        gamma 1 with a cycle that never ends and earns reward)

    >>> import gymnasium as gym
    >>> optimum = value_iteration(gym.make("FrozenLake-v1"), gamma=0.99)
    >>> bool(optimum.optimal[0, 0])  # from the start, "left" pushes against the wall: safest
    True
    """
    gamma = check_range("gamma", gamma, 0.0, 1.0)
    tolerance = check_range("tolerance", tolerance, 0.0, low_open=True)
    epsilon = check_range("epsilon", epsilon, 0.0, 1.0)
    max_iterations = check_int("max_iterations", max_iterations, low=1)
    action_tolerance = check_range("action_tolerance", action_tolerance, 0.0)
    transitions = Transitions.from_env(env)
    initial, v = initial_state_distribution(env), np.zeros(transitions.n_states)
    valid = masks.state_masks(env, action_masks, transitions.n_states, transitions.n_actions)
    for iteration in range(1, max_iterations + 1):
        q = transitions.backup(v, gamma)
        best, mean = masks.row_best_and_mean(q, valid)
        new_v = best if epsilon == 0.0 else (1.0 - epsilon) * best + epsilon * mean
        change = float(np.max(np.abs(new_v - v)))
        v = new_v
        if not np.isfinite(change):
            break
        if change <= tolerance:
            optimal = (q >= best[:, None] - action_tolerance) & (True if valid is None else valid)
            ending = transitions.terminal_states()
            return Optimum(q, v, optimal, gamma, iteration, transitions, initial, ending, epsilon, valid)
    raise ValueError(
        f"value iteration did not converge in {max_iterations} sweeps (last change {change:.3g} > "
        f"tolerance {tolerance:g}); with gamma={gamma}, a cycle that never ends the episode may "
        "earn reward forever: lower gamma, or raise max_iterations"
    )
