"""The greedy episodes of FrozenLake, CliffWalking and Taxi, all stepped at once from the env's ``P``.

Stepping 100 Taxi episodes one ``env.step`` at a time takes most of a second for a poor policy (200
steps each, through three wrappers): 50 submissions took half a minute. These envs' ``step`` is
``categorical_sample`` over ``P[s][a]`` with one ``np_random.random()`` draw a step, and nothing
else; so after each real ``env.reset(seed=...)`` the walker draws the episode's uniforms from the
env's own generator in one call and steps every episode together with numpy. The returns are the
env's own, draw for draw (``tests/test_grade.py`` checks them against ``env.step``).

Only the exact classes qualify, under only the wrappers ``gym.make`` adds (a Taxi with a fickle
passenger draws more): anything else has no walker and steps through ``env.step``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.toy_text import CliffWalkingEnv, FrozenLakeEnv, TaxiEnv
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

__all__ = ["TransitionWalker"]

_STEPPED_BY_P = (FrozenLakeEnv, CliffWalkingEnv, TaxiEnv)
# The wrappers gym.make adds, which change no observation, reward or draw.
_PLAIN_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


def _plain(layer: gym.Wrapper) -> bool:
    kind = type(layer)
    # Importing rl-zoo3 replaces TimeLimit by its PatchedTimeLimit, which ends episodes alike.
    return kind in _PLAIN_WRAPPERS or (
        isinstance(layer, TimeLimit) and kind.__module__ == "rl_zoo3.gym_patches"
    )


@dataclasses.dataclass(frozen=True)
class TransitionWalker:
    """``P`` as arrays ``(n_states, n_actions, most outcomes)``, in ``P``'s order of outcomes.

    :param cumulative: each ``P[s][a]``'s cumulative probabilities, padded with -1 (never drawn)
    :param next_state: each outcome's next state
    :param reward: each outcome's reward
    :param done: whether each outcome ends the episode
    :param max_steps: the env's time limit, or None
    """

    cumulative: np.ndarray
    next_state: np.ndarray
    reward: np.ndarray
    done: np.ndarray
    max_steps: int | None

    @classmethod
    def of(cls, env: gym.Env) -> TransitionWalker | None:
        """The walker of ``env``, or None when its steps are not exactly ``P``'s draws.

        :param env: the env the episodes are played on (as ``gym.make`` built it)
        """
        max_steps, layer = None, env
        while isinstance(layer, gym.Wrapper):
            if not _plain(layer):
                return None
            if isinstance(layer, TimeLimit):
                max_steps = int(layer._max_episode_steps)
            layer = layer.env
        if type(layer) not in _STEPPED_BY_P or getattr(layer, "fickle_passenger", False):
            return None
        table: Any = layer.P  # type: ignore[attr-defined]
        n_states, n_actions = len(table), len(table[0])
        most = max(len(outcomes) for row in table.values() for outcomes in row.values())
        cumulative = np.full((n_states, n_actions, most), -1.0)
        next_state = np.zeros((n_states, n_actions, most), dtype=np.int64)
        reward = np.zeros((n_states, n_actions, most))
        done = np.zeros((n_states, n_actions, most), dtype=bool)
        for s, row in table.items():
            for a, outcomes in row.items():
                k = len(outcomes)
                probs, nexts, rewards, dones = zip(*outcomes, strict=True)
                # categorical_sample's own arithmetic: np.cumsum of the listed probabilities.
                cumulative[s, a, :k] = np.cumsum(np.asarray(probs))
                next_state[s, a, :k], reward[s, a, :k], done[s, a, :k] = nexts, rewards, dones
        return cls(cumulative, next_state, reward, done, max_steps)

    def play(
        self, env: gym.Env, actions: np.ndarray, episodes: int, seed: int, cap: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Play the greedy episodes reset with ``seed + i``: their returns, and whether each ended
        in a terminal state or was cut by the time limit (or by ``cap`` steps without one).

        :param env: the env the walker was made of (reset here, never stepped)
        :param actions: the policy's action per state
        :param episodes: the episodes
        :param seed: the first reset's seed
        :param cap: the most steps of an episode when the env has no time limit
        """
        limit = self.max_steps if self.max_steps is not None else cap
        state = np.zeros(episodes, dtype=np.int64)
        uniforms = np.empty((episodes, limit))
        for episode in range(episodes):
            state[episode] = int(env.reset(seed=seed + episode)[0])
            # The draws env.step would take, in its order; reset(seed=) made a new generator.
            uniforms[episode] = env.unwrapped.np_random.random(limit)
        total, terminated = np.zeros(episodes), np.zeros(episodes, dtype=bool)
        alive = np.arange(episodes)
        for step in range(limit):
            if not alive.size:
                break
            here = state[alive]
            chosen = actions[here]
            outcome = (self.cumulative[here, chosen] > uniforms[alive, step, None]).argmax(axis=1)
            total[alive] += self.reward[here, chosen, outcome]
            state[alive] = self.next_state[here, chosen, outcome]
            ended = self.done[here, chosen, outcome]
            terminated[alive[ended]] = True
            alive = alive[~ended]
        return total, terminated, ~terminated
