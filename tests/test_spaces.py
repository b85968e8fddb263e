"""Observation spaces a table can index: MultiBinary, beside the others, for DQN and TabularQ alike."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import DQN

from tabular_sb3 import TabularQ


class Bits(gym.Env):
    """Observations of random bits of a given shape; action 1 is rewarded when the first bit is set."""

    def __init__(self, shape: Any = (3, 2)) -> None:
        self.observation_space = spaces.MultiBinary(shape)
        self.action_space = spaces.Discrete(2)
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._steps = 0
        self._obs = self.np_random.integers(0, 2, size=self.observation_space.shape, dtype=np.int8)
        return self._obs, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = float(int(action) == int(self._obs.reshape(-1)[0]))
        self._steps += 1
        self._obs = self.np_random.integers(0, 2, size=self.observation_space.shape, dtype=np.int8)
        return self._obs, reward, False, self._steps >= 10, {}


@pytest.mark.parametrize("shape", [4, (3, 2)])
def test_a_multibinary_observation_is_one_of_2_to_the_n_rows(shape):
    model = TabularQ(Bits(shape), learning_rate=0.5, gamma=0.0, seed=0).learn(3_000)
    n_bits = int(np.prod(shape))
    assert model.q_table.shape == (2,) * n_bits + (2,)
    # The first bit decides the rewarded action: the greedy policy learns it.
    on = np.zeros(shape, dtype=np.int8).reshape(-1)
    on[0] = 1
    off = np.zeros(n_bits, dtype=np.int8)
    batch = np.stack([on.reshape(shape), off.reshape(shape)])
    assert model.predict(batch, deterministic=True)[0].tolist() == [1, 0]
    assert model.predict(on.reshape(shape), deterministic=True)[0].shape == ()


def test_a_multibinary_model_saves_and_loads_exactly(tmp_path):
    model = TabularQ(Bits(), seed=0).learn(1_000)
    model.save(tmp_path / "bits")
    loaded = TabularQ.load(tmp_path / "bits", env=model.get_env(), force_reset=False)
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    np.testing.assert_array_equal(loaded._last_obs, model._last_obs)
    assert loaded.observation_space == model.observation_space
    loaded.learn(500, reset_num_timesteps=False)


def test_too_many_bits_are_refused_by_the_table_guard():
    with pytest.raises(ValueError, match="max_table_bytes"):
        TabularQ(Bits(40))


@pytest.mark.parametrize("algo", [DQN, TabularQ])
def test_dqn_and_tabular_q_take_multibinary_observations(algo):
    kwargs = {"learning_starts": 0, "buffer_size": 100, "batch_size": 8} if algo is DQN else {}
    model = (algo("MlpPolicy", Bits(), **kwargs) if algo is DQN else algo(Bits())).learn(100)
    obs = model.get_env().reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (1,)
