"""Exact policy values with gamma 1 (:meth:`~tabular_sb3.common.optimum.Optimum.policy_values`),
where a state from which the episode may never end has no finite value unless it earns nothing."""

from __future__ import annotations

import numpy as np

__all__ = ["reaching", "undiscounted_values"]


def reaching(matrix: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """A mask of the states from which ``targets`` are reached with positive probability."""
    reached = targets.copy()
    while True:
        grown = reached | (matrix[:, reached] > 0).any(axis=1)
        if np.array_equal(grown, reached):
            return reached
        reached = grown


def undiscounted_values(matrix: np.ndarray, reward: np.ndarray, ending: np.ndarray, n: int) -> np.ndarray:
    """Policy values with gamma 1: solved on the states that end the episode surely or collect nothing."""
    ends = np.zeros(n, dtype=bool)
    ends[ending] = True
    ends = reaching(matrix, ends)
    # A state that may never end keeps a finite value only if no reward is reachable from it.
    endless_reward = ~ends & reaching(matrix, ~ends & (reward != 0))
    unbounded = reaching(matrix, endless_reward)
    values = np.full(n, np.nan)
    values[~ends & ~unbounded] = 0.0
    solved = ends & ~unbounded
    # From these states the policy leaves the set surely (an end, or the zero-value states): nonsingular.
    inner = matrix[np.ix_(solved, solved)]
    values[solved] = np.linalg.solve(np.eye(int(solved.sum())) - inner, reward[solved])
    return values
