"""A table's grades: greedy episodes on seeded resets, and its distance to the exact optimum.

Every submission plays the same episodes: episode ``i`` starts from ``env.reset(seed=seed + i)``,
and the greedy action (ties to the lowest index, as ``predict(deterministic=True)``) is taken at
every step, so two runs give the same grades. Where the target has an exact optimum, the greedy
policy is also evaluated exactly (:meth:`~tabular_sb3.common.optimum.Optimum.value_gap`: no
sampling), and its actions are compared with the optimal ones in every state an episode can reach.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from tabular_sb3.common.optimum import Optimum
from tabular_sb3.grade.target import GradingTarget

__all__ = ["MAX_EPISODE_STEPS", "exact_scores", "exact_value_gap", "greedy_actions", "play_episodes"]

#: The most steps of one graded episode, for an env without a time limit of its own.
MAX_EPISODE_STEPS = 10_000


def greedy_actions(table: np.ndarray) -> np.ndarray:
    """The greedy action of each row of a ``(n_rows, n_actions)`` table (ties to the lowest index)."""
    return np.asarray(table).argmax(axis=1)


def play_episodes(target: GradingTarget, model: Any, episodes: int, seed: int) -> dict[str, float | None]:
    """The mean and standard deviation of the greedy returns, and the preset's success rate.

    FrozenLake, CliffWalking and Taxi play every episode at once from ``P`` and the env's own
    draws (:class:`~tabular_sb3.grade.walker.TransitionWalker`); other envs step side by side,
    one env per episode.

    :param target: the env and preset
    :param model: the target's model, holding the table to grade
    :param episodes: the episodes to play
    :param seed: the first reset's seed; episode ``i`` resets with ``seed + i``
    :return: ``mean_return``, ``std_return`` and ``success_rate`` (None without a criterion)
    """
    if target.walker is not None:
        actions = greedy_actions(model.q_table)
        env = target.episode_envs(1)[0]
        returns, terminated, truncated = target.walker.play(env, actions, episodes, seed, MAX_EPISODE_STEPS)
    else:
        returns, terminated, truncated = _stepped_episodes(target.episode_envs(episodes), model, seed)
    criterion = target.success
    successes = (
        None
        if criterion is None
        else [
            criterion(float(g), bool(t), bool(c))
            for g, t, c in zip(returns, terminated, truncated, strict=True)
        ]
    )
    return {
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "success_rate": None if successes is None else float(np.mean(successes)),
    }


def _stepped_episodes(
    envs: list[Any], model: Any, seed: int, cap: int = MAX_EPISODE_STEPS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The greedy episodes through ``env.step``, one env each, stepped side by side: returns, ended
    in a terminal state, cut short. One ``predict`` a step for every running episode (a ``Box`` or
    ``Discrete`` observation): a call per episode and step made a MountainCar class take minutes.
    """
    n = len(envs)
    observations = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    batched = isinstance(envs[0].observation_space, (gym.spaces.Box, gym.spaces.Discrete))
    returns, ended, cut = np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    running, steps = list(range(n)), 0
    while running and steps < cap:
        if batched:
            actions = model.predict(np.stack([observations[i] for i in running]), deterministic=True)[0]
        else:
            actions = [model.predict(observations[i], deterministic=True)[0] for i in running]
        still = []
        for i, action in zip(running, actions, strict=True):
            observations[i], reward, terminated, truncated, _ = envs[i].step(int(action))  # P: int keys
            returns[i] += float(reward)
            ended[i], cut[i] = bool(terminated), bool(truncated)
            if not (terminated or truncated):
                still.append(i)
        running, steps = still, steps + 1
    cut[running] = True  # stopped at the cap without ending
    return returns, ended, cut


def exact_scores(target: GradingTarget, table: np.ndarray) -> dict[str, float | None]:
    """The optimal-action rate and the value gap of the table's greedy policy (None without an
    optimum).

    - ``optimal_action_rate``: the share of the states an episode can reach where the greedy action
      is one of the optimal ones (:meth:`~tabular_sb3.common.optimum.Optimum.optimal_action_rate`);
    - ``value_gap``: V* minus the greedy policy's exact value, averaged over the start states
      (``inf`` when, undiscounted, the greedy policy may never end an episode); exactly 0 when
      the greedy action is optimal in every state an episode can reach.

    :param target: the env and preset
    :param table: the table, ``(n_states, n_actions)``
    """
    if target.optimum is None:
        return {"optimal_action_rate": None, "value_gap": None}
    greedy = greedy_actions(table)
    rate = target.optimum.optimal_action_rate(greedy)
    # Optimal in every state an episode can reach is an optimal policy: its gap is 0, not the
    # solver's rounding (-1e-11) that a student would read as better than optimal.
    gap = 0.0 if rate == 1.0 else exact_value_gap(target.optimum, greedy)
    return {"optimal_action_rate": rate, "value_gap": gap}


def exact_value_gap(optimum: Optimum, actions: np.ndarray) -> float:
    """:meth:`~tabular_sb3.common.optimum.Optimum.value_gap`, without its dense solve when every
    step of the policy is certain (Taxi, CliffWalking): there, each state's value follows its path.

    :param optimum: the env's optimum
    :param actions: the policy's action per state
    """
    values = _path_values(optimum, actions)
    if values is None or optimum.initial is None:
        return optimum.value_gap(actions)
    used = optimum.initial > 0
    return float(np.dot(optimum.initial[used], optimum.v[used] - values[used]))


def _path_values(optimum: Optimum, actions: np.ndarray) -> np.ndarray | None:
    """The values of a policy whose every step has one outcome, or None for any other policy.

    Each state's path is followed by doubling: after ``k`` rounds, ``reward[s]`` holds the
    discounted return of the path's first ``2**k`` steps, ``discount[s]`` the discount after them
    and ``ahead[s]`` the state they reach (``n`` once the episode has ended). The dense solve of
    500 states took 0.2 s under a 2-thread BLAS on a busy machine; this takes 17 vector steps.
    """
    t = optimum.transitions
    n, n_actions = t.n_states, t.n_actions
    if not optimum.gamma < 1.0 or optimum.epsilon > 0:
        return None
    source = t.pair // n_actions
    taken = (t.prob > 0) & (t.pair % n_actions == np.asarray(actions)[source])
    if not np.array_equal(np.bincount(source[taken], minlength=n), np.ones(n)) or np.any(
        t.prob[taken] != 1.0
    ):
        return None
    ahead, reward, discount = np.full(n + 1, n), np.zeros(n + 1), np.zeros(n + 1)
    ended = t.terminated[taken]
    ahead[source[taken]] = np.where(ended, n, t.next_state[taken])
    reward[source[taken]] = t.reward[taken]
    discount[source[taken]] = np.where(ended, 0.0, optimum.gamma)
    # What is left after the path's doubled length weighs discount * |V| < 1e-17 |V|: nothing.
    while discount.max() > 1e-17:
        reward, discount, ahead = reward + discount * reward[ahead], discount * discount[ahead], ahead[ahead]
    return reward[:n]
