"""A table's grades: greedy episodes on seeded resets, and its distance to the exact optimum.

Every submission plays the same episodes: episode ``i`` starts from ``env.reset(seed=seed + i)``,
and the greedy action (ties to the lowest index, as ``predict(deterministic=True)``) is taken at
every step, so two runs give the same grades. Where the target has an exact optimum, the greedy
policy is also evaluated exactly (:meth:`~tabular_sb3.common.optimum.Optimum.value_gap`: no
sampling), and its actions are compared with the optimal ones in every state an episode can reach.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tabular_sb3.grade.target import GradingTarget

__all__ = ["MAX_EPISODE_STEPS", "exact_scores", "greedy_actions", "play_episodes"]

#: The most steps of one graded episode, for an env without a time limit of its own.
MAX_EPISODE_STEPS = 10_000


def greedy_actions(table: np.ndarray) -> np.ndarray:
    """The greedy action of each row of a ``(n_rows, n_actions)`` table (ties to the lowest index)."""
    return np.asarray(table).argmax(axis=1)


def play_episodes(target: GradingTarget, model: Any, episodes: int, seed: int) -> dict[str, float | None]:
    """The mean and standard deviation of the greedy returns, and the preset's success rate.

    :param target: the env and preset
    :param model: the target's model, holding the table to grade
    :param episodes: the episodes to play
    :param seed: the first reset's seed; episode ``i`` resets with ``seed + i``
    :return: ``mean_return``, ``std_return`` and ``success_rate`` (None without a criterion)
    """
    env = target.make_env()
    # With an optimum the observation is the table row: one argmax per state, looked up per step.
    lookup = None if target.optimum is None else greedy_actions(model.q_table).tolist()
    returns, successes = [], []
    try:
        for episode in range(episodes):
            observation, _ = env.reset(seed=seed + episode)
            total, terminated, truncated, steps = 0.0, False, False, 0
            while not (terminated or truncated) and steps < MAX_EPISODE_STEPS:
                if lookup is not None:
                    action: Any = lookup[int(observation)]
                else:
                    action = model.predict(observation, deterministic=True)[0]
                observation, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                steps += 1
            truncated = truncated or not terminated
            returns.append(total)
            if target.success is not None:
                successes.append(target.success(total, bool(terminated), bool(truncated)))
    finally:
        env.close()
    return {
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "success_rate": float(np.mean(successes)) if successes else None,
    }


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
    gap = 0.0 if rate == 1.0 else target.optimum.value_gap(greedy)
    return {"optimal_action_rate": rate, "value_gap": gap}
