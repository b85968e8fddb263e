"""A callback that stops ``learn`` still has its step learned: a table has no buffer to keep it in.

DQN's order stays (the callbacks see the table before the step's update), but the stopping
step's transitions are learned before ``learn`` returns, on the SB3 path and the vector path, for
every algorithm; a stopped run resumed equals an uninterrupted one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from conftest import TinyChain
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3.common.callbacks import BaseCallback, StopTrainingOnMaxEpisodes
from stable_baselines3.common.vec_env import DummyVecEnv

from tabular_sb3 import DoubleQ, ExpectedSARSA, TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS

ALGORITHMS = list(TABULAR_ALGORITHMS.values())  # every registered algorithm


def chain_env(vector: bool) -> Any:
    if vector:
        return SyncVectorEnv([TinyChain], autoreset_mode=AutoresetMode.SAME_STEP)  # a step per timestep
    return DummyVecEnv([TinyChain])


class StopAt(BaseCallback):
    """Stops ``learn`` at its ``at``-th step, recording the table it saw there."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at
        self.seen: np.ndarray | None = None

    def _on_step(self) -> bool:
        if self.n_calls == self.at:
            self.seen = self.model.q_table.copy()
            return False
        return True


@pytest.mark.parametrize("vector", [False, True], ids=["VecEnv", "VectorEnv"])
@pytest.mark.parametrize("algo", ALGORITHMS)
def test_one_episode_per_learn_call_learns_every_terminal_step(algo, vector):
    if vector and not algo.batched_rule:
        pytest.skip(f"{algo.__name__} has no batched rule: the vector path refuses it (test_vector_family)")
    # The chain's only reward above 0 is its terminal one: unlearned, every value stays at or below 0.
    model = algo(chain_env(vector), learning_rate=0.5, gamma=0.9, seed=0)
    for _ in range(20):
        model.learn(10_000, callback=StopTrainingOnMaxEpisodes(max_episodes=1), reset_num_timesteps=False)
    assert model._episode_num == 20
    assert model.q_table[1, 1] > 0.0  # the terminal move's value: its reward +1 was learned
    # Every step of every episode was written once (SARSA's last wait is learned at the episode end),
    # and Dyna-Q's planning updates write planning_steps more after each.
    assert model.policy.visits.sum() == model.num_timesteps * (1 + getattr(model, "planning_steps", 0))


# Epsilon at its final value from the start, so that calls of different lengths draw alike.
FLAT = {"learning_rate": 0.5, "gamma": 0.9, "exploration_fraction": 1e-9}


# SARSA is left out: its fourth transition waits for the fifth action, which learn(4) never takes.
@pytest.mark.parametrize("vector", [False, True], ids=["VecEnv", "VectorEnv"])
@pytest.mark.parametrize("algo", [TabularQ, ExpectedSARSA, DoubleQ])
def test_the_callback_sees_the_table_before_the_step_it_stops_at(algo, vector):
    stopper = StopAt(5)
    model = algo(chain_env(vector), seed=1, **FLAT).learn(1_000, callback=stopper)
    assert model.num_timesteps == 5
    four = algo(chain_env(vector), seed=1, **FLAT).learn(4)
    five = algo(chain_env(vector), seed=1, **FLAT).learn(5)
    np.testing.assert_array_equal(stopper.seen, four.q_table)  # four steps learned when it looked
    np.testing.assert_array_equal(model.q_table, five.q_table)  # and the fifth, after
    np.testing.assert_array_equal(model.policy.visits, five.policy.visits)


@pytest.mark.parametrize("vector", [False, True], ids=["VecEnv", "VectorEnv"])
@pytest.mark.parametrize("algo", ALGORITHMS)
def test_a_stopped_run_resumed_equals_an_uninterrupted_one(algo, vector):
    if vector and not algo.batched_rule:
        pytest.skip(f"{algo.__name__} has no batched rule: the vector path refuses it (test_vector_family)")
    settings = {"seed": 2, **FLAT}
    whole = algo(chain_env(vector), **settings).learn(300)
    stopped = algo(chain_env(vector), **settings).learn(300, callback=StopAt(37))
    assert stopped.num_timesteps == 37
    stopped.learn(300 - 37, reset_num_timesteps=False)
    np.testing.assert_array_equal(stopped.q_table, whole.q_table)
    np.testing.assert_array_equal(stopped.policy.visits, whole.policy.visits)
