"""A callback that measures a learned table against the exact optimum (:mod:`.optimum`).

For envs exposing ``P`` (FrozenLake, Taxi, CliffWalking), :class:`OptimalityCallback` logs at
each evaluation how far the model's table is from Q* and how good its greedy policy is, computed
exactly rather than estimated from rollouts. It reads only ``model.q_table``, the visit counts
(``model.visits`` or ``model.policy.visits``), ``model.gamma`` and ``model.predict``, so it drives
every tabular algorithm of the package.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.common.checks import check_int, check_positive_int, check_range
from tabular_sb3.common.optimum import Optimum, value_iteration

__all__ = ["OPTIMALITY_KEYS", "OptimalityCallback", "optimality_figures"]

#: The logger keys :class:`OptimalityCallback` records.
OPTIMALITY_KEYS = ("eval/q_error_max", "eval/q_error_mean", "eval/optimal_action_rate", "eval/value_gap")


def optimality_figures(model: Any, optimum: Optimum) -> dict[str, float]:
    """The four figures of :data:`OPTIMALITY_KEYS` for a model's current table.

    - ``q_error_max`` and ``q_error_mean``: ``|Q - Q*|`` over the visited state-action pairs;
    - ``optimal_action_rate``: the share of visited non-terminal states whose greedy action (as
      ``model.predict(deterministic=True)`` chooses it, ties included) is optimal;
    - ``value_gap``: V* minus the greedy policy's exact value, averaged over the start states
      (``inf`` when, with gamma 1, the greedy policy may loop forever collecting reward).

    The first three are NaN while nothing has been visited.

    :param model: a tabular model with ``q_table``, visit counts and ``predict``
    :param optimum: the env's optimum, for the model's gamma
    :return: the figures by key
    :raises ValueError: if the model's table does not have the optimum's shape
    """
    q_table = np.asarray(model.q_table, dtype=np.float64)
    visits = np.asarray(_visits(model))
    if q_table.shape != optimum.q.shape or visits.shape != optimum.q.shape:
        raise ValueError(
            f"the model's table has shape {q_table.shape} and the env's optimum {optimum.q.shape}: "
            "the figures need a Discrete observation used as the table row (no discretizer)"
        )
    n_states = q_table.shape[0]
    greedy, _ = model.predict(np.arange(n_states), deterministic=True)
    greedy = np.asarray(greedy, dtype=np.int64).reshape(n_states)
    visited_pairs = visits > 0
    errors = np.abs(q_table - optimum.q)[visited_pairs]
    visited_states = visited_pairs.any(axis=1) & ~optimum.terminal
    greedy_optimal = optimum.optimal[np.arange(n_states), greedy][visited_states]
    nan = float("nan")
    return {
        "eval/q_error_max": float(errors.max()) if errors.size else nan,
        "eval/q_error_mean": float(errors.mean()) if errors.size else nan,
        "eval/optimal_action_rate": float(greedy_optimal.mean()) if greedy_optimal.size else nan,
        "eval/value_gap": optimum.value_gap(greedy),
    }


def _visits(model: Any) -> Any:
    """The visit counts: ``model.visits``, else the policy's (TabularQ keeps them there)."""
    found = getattr(model, "visits", None)
    return model.policy.visits if found is None else found


class OptimalityCallback(BaseCallback):
    """Log how far the table is from Q*, every ``eval_freq`` calls, as SB3's ``EvalCallback``.

    It records :data:`OPTIMALITY_KEYS` with ``self.logger.record`` and dumps them at once, at the
    evaluation's step, as ``EvalCallback`` does (so each reaches TensorBoard at its step), and
    keeps the last figures in ``last_figures`` and all of them in ``history``. Q* is computed
    once, at the start of training, by value iteration on the env's ``P`` for the model's gamma.

    :param eval_freq: evaluate every this many calls (env steps, or steps of all envs together
        with a vectorized env, as ``EvalCallback``)
    :param env: the env whose ``P`` to use: a Gymnasium env or a registered id (default: the
        model's training env, else the env id of its preset)
    :param gamma: the discount of Q* (default: the model's ``gamma``)
    :param verbose: 1 prints the figures at each evaluation (an int, >= 0)

    >>> from tabular_sb3 import TabularQ
    >>> callback = OptimalityCallback(eval_freq=1_000)
    >>> model = TabularQ("Taxi-v4", seed=0).learn(2_000, callback=callback)
    >>> sorted(callback.last_figures) == sorted(OPTIMALITY_KEYS)
    True
    """

    def __init__(
        self,
        eval_freq: int = 10_000,
        env: gym.Env | str | None = None,
        gamma: float | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=check_int("verbose", verbose, low=0))
        self.eval_freq = check_positive_int("eval_freq", eval_freq)
        if env is not None and not isinstance(env, (str, gym.Env)):
            raise TypeError(f"env must be a Gymnasium env, an env id or None, got {type(env).__name__}")
        self.gamma = None if gamma is None else check_range("gamma", gamma, 0.0, 1.0)
        self._env = env
        self.optimum: Optimum | None = None
        self.last_figures: dict[str, float] = {}
        self.history: list[tuple[int, dict[str, float]]] = []

    def _find_env(self) -> Any:
        if isinstance(self._env, str):
            return gym.make(self._env)
        if self._env is not None:
            return self._env
        training = self.model.get_env()
        if training is not None:
            try:
                found = training.get_attr("unwrapped", [0])[0]
            except (AttributeError, TypeError, NotImplementedError):
                found = None
            if getattr(found, "P", None) is not None:
                return found
        spec = getattr(self.model, "env_spec", None)
        env_id = getattr(spec, "env_id", None)
        if env_id is None:
            raise ValueError("OptimalityCallback found no env with P: pass env=, an env or its id")
        return gym.make(env_id)

    def _init_callback(self) -> None:
        model: Any = self.model
        gamma = model.gamma if self.gamma is None else self.gamma
        self.optimum = value_iteration(self._find_env(), gamma=gamma)
        if np.shape(model.q_table) != self.optimum.q.shape:
            raise ValueError(
                f"the model's table has shape {np.shape(model.q_table)} and the env's optimum "
                f"{self.optimum.q.shape}: the callback needs the observation itself as the table row"
            )

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq == 0:
            self.evaluate()
            # As EvalCallback: dumped now, so that each evaluation shows at its own step (the last
            # one too) rather than with the next rollout's figures, or never.
            self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
            self.logger.dump(self.num_timesteps)
        return True

    def evaluate(self) -> dict[str, float]:
        """Compute and record the figures now (recorded, not dumped: the next dump writes them).

        :return: the figures by key
        """
        if self.optimum is None:
            raise ValueError("OptimalityCallback.evaluate needs the callback set up by learn() first")
        figures = optimality_figures(self.model, self.optimum)
        for key, value in figures.items():
            self.logger.record(key, value)
        self.last_figures = figures
        self.history.append((self.num_timesteps, figures))
        if self.verbose >= 1:
            shown = ", ".join(f"{key[5:]}={value:.4g}" for key, value in figures.items())
            print(f"Optimality at {self.num_timesteps} steps: {shown}")
        return figures
