"""Where DQN and TabularQ should behave alike, the same test runs both."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN

from tabular_sb3 import TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS

ALGOS = [DQN, *TABULAR_ALGORITHMS.values()]
# DQN with tiny budgets: it trains from its first step, on a small buffer.
DQN_KWARGS = {"learning_starts": 0, "train_freq": 1, "buffer_size": 200, "batch_size": 8}


def make(algo: type, env: Any = "FrozenLake-v1", **kwargs: Any) -> Any:
    if algo is DQN:
        return DQN("MlpPolicy", env, seed=0, **DQN_KWARGS, **kwargs)
    return algo(env, seed=0, **kwargs)


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("deterministic", [True, False])
def test_predict_returns_arrays_for_one_observation_and_a_batch(algo, deterministic):
    model = make(algo)
    single, _ = model.predict(np.int64(5), deterministic=deterministic)
    assert isinstance(single, np.ndarray)
    assert single.shape == ()
    batch, _ = model.predict(np.array([0, 5, 10]), deterministic=deterministic)
    assert isinstance(batch, np.ndarray)
    assert batch.shape == (3,)
    vec_obs = model.get_env().reset()
    from_vec_env, _ = model.predict(vec_obs, deterministic=deterministic)
    assert isinstance(from_vec_env, np.ndarray)
    assert from_vec_env.shape == (1,)


@pytest.mark.parametrize("algo", ALGOS)
def test_the_train_keys_are_recorded_when_learn_returns(algo):
    model = make(algo).learn(150, log_interval=None)
    values = model.logger.name_to_value
    for key in ("train/n_updates", "train/loss", "train/learning_rate"):
        assert key in values, key
    assert values["train/n_updates"] > 0


def test_n_updates_counts_one_td_update_a_transition():
    # A deliberate difference: DQN's train/n_updates counts gradient steps.
    model = TabularQ("FrozenLake-v1", seed=0).learn(300, log_interval=None)
    assert model.logger.name_to_value["train/n_updates"] == model.num_timesteps == 300


@pytest.mark.parametrize("algo", ALGOS)
def test_an_obs_info_pair_is_refused_as_sb3_refuses_it(algo):
    model = make(algo)
    obs_info = gym.make("FrozenLake-v1").reset(seed=0)
    with pytest.raises(ValueError, match="You are probably mixing Gym API with SB3 VecEnv API"):
        model.predict(obs_info)


@pytest.mark.parametrize("device", ["auto", "cpu", "cuda"])
def test_the_table_stays_on_the_cpu_whatever_the_device(device):
    # A deliberate difference: DQN puts its network on get_device(device); a table lives in numpy.
    model = TabularQ("FrozenLake-v1", device=device)
    assert model.device == th.device("cpu")
    assert model.policy.device == th.device("cpu")
