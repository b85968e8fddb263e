"""Acrobot-v1: the joint-angle wrapper, its place in an env description, and the two presets."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import greedy_return
from gymnasium import spaces

from tabular_sb3 import TabularQ
from tabular_sb3.common.env_spec import EnvSpec
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.tile_coding import TileSpace
from tabular_sb3.common.wrappers import AcrobotAngles


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_angles_are_the_envs_own_state(seed):
    env = AcrobotAngles(gym.make("Acrobot-v1"))
    obs, _ = env.reset(seed=seed)
    for action in [0, 2, 2, 1, 0, 2, 0, 0, 1, 2] * 5:
        # The env keeps its angles wrapped to [-pi, pi] and its velocities clipped: the observation
        # is that state, recovered from the cosines and sines it reports.
        np.testing.assert_allclose(obs, env.unwrapped.state, atol=1e-6)
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(action)


def test_the_angle_space_keeps_the_envs_velocity_bounds():
    env = AcrobotAngles(gym.make("Acrobot-v1"))
    velocity_high = gym.make("Acrobot-v1").observation_space.high[4:]
    np.testing.assert_array_equal(env.observation_space.high, [np.pi, np.pi, *velocity_high])
    np.testing.assert_array_equal(env.observation_space.low, -env.observation_space.high)


@pytest.mark.parametrize("env_id", ["CartPole-v1", "MountainCar-v0", "Taxi-v4"])
def test_the_angles_need_acrobots_observations(env_id):
    with pytest.raises(
        TypeError, match=r"AcrobotAngles needs Acrobot's observation space, a Box of shape \(6,\)"
    ):
        AcrobotAngles(gym.make(env_id))


def test_a_spec_names_its_wrapper_and_round_trips_through_json():
    spec = EnvSpec("Acrobot-v1", observation_wrapper="AcrobotAngles")
    data = json.loads(json.dumps(spec.to_json()))
    assert data["observation_wrapper"] == "AcrobotAngles"
    assert EnvSpec.from_json(data) == spec
    assert isinstance(spec.make_env().observation_space, spaces.Box)
    assert spec.make_env().observation_space.shape == (4,)


def test_a_spec_without_a_wrapper_keeps_the_json_it_had():
    # Files written before the key existed, and every spec without a wrapper, read and write as before.
    spec = EnvSpec("MountainCar-v0", max_episode_steps=300)
    data = spec.to_json()
    assert "observation_wrapper" not in data
    assert EnvSpec.from_json(data) == spec
    assert EnvSpec.from_json(data).observation_wrapper is None


@pytest.mark.parametrize(
    "name", ["Missing", "tabular_sb3.common.wrappers.AcrobotAngles", 3, ["AcrobotAngles"]]
)
def test_a_spec_names_only_wrappers_of_the_table(name):
    with pytest.raises(ValueError, match=r"observation_wrapper must be null or one of \['AcrobotAngles'\]"):
        EnvSpec("Acrobot-v1", observation_wrapper=name)
    data = {**EnvSpec("Acrobot-v1").to_json(), "observation_wrapper": name}
    with pytest.raises(ValueError, match="observation_wrapper must be null or one of"):
        EnvSpec.from_json(data)


def test_a_spec_with_an_unknown_key_is_refused():
    data = {**EnvSpec("Acrobot-v1").to_json(), "reward_wrapper": "AcrobotAngles"}
    with pytest.raises(ValueError, match="an env spec must have the keys"):
        EnvSpec.from_json(data)


def test_the_default_preset_tile_codes_the_angles_and_velocities():
    model = TabularQ("Acrobot-v1", seed=0)
    assert model.env_spec.preset == "default"
    assert model.env_spec.observation_wrapper == "AcrobotAngles"
    assert isinstance(model.observation_space, TileSpace)
    coder = model.tile_coder
    np.testing.assert_allclose(coder.high[:2], [np.pi, np.pi])
    assert len(coder.tiles) == 4
    assert model.trace_lambda == get_preset("Acrobot-v1").hyperparameters["trace_lambda"] > 0


def test_the_grid_preset_is_the_old_default():
    model = TabularQ("Acrobot-v1", preset="grid", seed=0)
    assert model.env_spec.observation_wrapper is None
    assert model.discretizer.bins == (4, 4, 4, 4, 6, 6)
    assert model.q_table.shape == (9216, 3)
    assert (model.learning_rate, model.gamma, model.trace_lambda) == (0.1, 1.0, 0.0)
    assert "observation_wrapper" not in model.env_spec.to_json()


def test_a_saved_model_rebuilds_the_angle_wrapper(tmp_path):
    model = TabularQ("Acrobot-v1", seed=0).learn(300)
    model.save(tmp_path / "acrobot")
    loaded = TabularQ.load(tmp_path / "acrobot")
    assert loaded.env_spec == model.env_spec
    env = loaded.make_env()
    assert AcrobotAngles in _wrapper_types(env)
    obs, _ = env.reset(seed=0)
    assert loaded.observation_space.contains(obs)
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    loaded.set_env(env)
    loaded.learn(200)


def _wrapper_types(env: gym.Env) -> list[type]:
    types = []
    while isinstance(env, gym.Wrapper):
        types.append(type(env))
        env = env.env
    return types


@pytest.mark.parametrize("seed", [0, 1])
def test_the_default_preset_swings_up_within_a_small_budget(seed):
    # After 10k steps the greedy policy swings up in 109 to 154 steps on seeds 0 to 4 (the 20-episode
    # evaluations of `tabular-sb3 compare Acrobot-v1`); a random policy did in none of 20 episodes
    # within the 500-step limit (-500). -250 leaves a margin of about 100 below the worst seed.
    model = TabularQ("Acrobot-v1", seed=seed).learn(10_000)
    assert greedy_return(model, model.make_env, episodes=20, seed=1_000) >= -250
