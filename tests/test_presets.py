"""Presets: TabularQ("<env id>") builds, discretizes and trains known envs, and remembers how."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import greedy_return
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import DiscretizeObservation, TabularQ
from tabular_sb3.common.env_spec import EnvSpec, SuccessCriterion
from tabular_sb3.common.presets import PRESETS, get_preset, preset_names
from tabular_sb3.common.tile_coding import TileSpace

CONTINUOUS_IDS = ["MountainCar-v0", "CartPole-v0", "CartPole-v1", "Acrobot-v1"]
DISCRETE_IDS = ["FrozenLake-v1", "Taxi-v4", "CliffWalking-v1", "Blackjack-v1"]


@pytest.mark.parametrize("env_id", CONTINUOUS_IDS)
def test_continuous_ids_are_discretized_automatically(env_id):
    model = TabularQ(env_id, seed=0)
    encoded = model.discretizer is not None or model.tile_coder is not None
    assert encoded
    assert isinstance(model.observation_space, (spaces.Discrete, TileSpace))
    assert model.env_spec.preset == "default"
    model.learn(500)
    obs = model.get_env().reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (1,)


@pytest.mark.parametrize("env_id", DISCRETE_IDS)
def test_discrete_ids_get_hyperparameters_only(env_id):
    preset = get_preset(env_id)
    model = TabularQ(env_id)
    assert model.discretizer is None
    for name, value in preset.hyperparameters.items():
        assert getattr(model, name if name != "learning_rate" else "learning_rate") == value


def test_explicit_arguments_win_over_the_preset():
    model = TabularQ("Taxi-v4", learning_rate=0.05, gamma=0.5)
    assert model.learning_rate == 0.05
    assert model.gamma == 0.5
    assert model.exploration_fraction == get_preset("Taxi-v4").hyperparameters["exploration_fraction"]


def test_cliff_walking_preset_adds_a_time_limit():
    # CliffWalking-v1 has no time limit: a greedy policy that walks into a wall would never end.
    assert gym.make("CliffWalking-v1").spec.max_episode_steps is None
    model = TabularQ("CliffWalking-v1")
    assert model.make_env().spec.max_episode_steps == 200
    never_moves = TabularQ("CliffWalking-v1")
    never_moves.q_table[:, 0] = 1.0  # always "up": stuck against the top wall from the start row
    assert greedy_return(never_moves, "CliffWalking-v1", episodes=1, max_episode_steps=200) == -200


@pytest.mark.parametrize(
    ("env_id", "criterion"),
    [
        ("MountainCar-v0", SuccessCriterion("terminated")),
        ("CartPole-v1", SuccessCriterion("truncated")),
        ("FrozenLake-v1", SuccessCriterion("return_at_least", 1.0)),
    ],
)
def test_each_preset_carries_its_success_criterion(env_id, criterion):
    assert TabularQ(env_id).success_criterion == criterion


@pytest.mark.parametrize(
    ("criterion", "episode", "expected"),
    [
        (SuccessCriterion("terminated"), (-120.0, True, False), True),
        (SuccessCriterion("terminated"), (-200.0, False, True), False),
        (SuccessCriterion("truncated"), (500.0, False, True), True),
        (SuccessCriterion("truncated"), (37.0, True, False), False),
        (SuccessCriterion("return_at_least", 1.0), (1.0, True, False), True),
        (SuccessCriterion("return_at_least", 1.0), (0.0, True, False), False),
    ],
)
def test_success_criteria(criterion, episode, expected):
    episode_return, terminated, truncated = episode
    assert criterion(episode_return, terminated, truncated) is expected


def test_lab_presets_keep_the_course_lab_settings():
    model = TabularQ("MountainCar-v0", preset="lab", seed=0)
    assert model.discretizer.bins == (19, 15)
    assert (model.learning_rate, model.gamma, model.q_init) == (0.2, 0.9, (-1.0, 1.0))
    assert (model.exploration_initial_eps, model.exploration_final_eps) == (0.8, 0.0)
    assert model.q_table.min() >= -1.0
    assert model.q_table.max() <= 1.0
    assert model.q_table.std() > 0.5  # drawn from U(-1, 1), not constant
    cartpole = TabularQ("CartPole-v0", preset="lab")
    assert cartpole.discretizer.bins == (20, 20, 20, 20)
    assert (cartpole.learning_rate, cartpole.gamma) == (0.1, 0.95)
    assert cartpole.env_spec.early_termination_penalty == -375.0


def test_lab_cartpole_grid_is_the_lab_digitize_with_clipping():
    edges = np.linspace(-4.8, 4.8, 20)
    grid = TabularQ("CartPole-v0", preset="lab").discretizer
    for value in [-10.0, -4.8, -4.5, -0.01, 0.0, 0.3, 4.79, 4.8, 7.0]:
        lab_index = np.digitize(value, edges) - 1
        expected = 0 if lab_index < 0 else lab_index  # as intended: clip instead of wrapping to -1
        assert grid.indices([value, 0.0, 0.0, 0.0])[0] == expected


@pytest.mark.parametrize(("env_id", "name"), sorted(PRESETS))
def test_every_preset_builds_and_its_spec_round_trips_through_json(env_id, name):
    spec = PRESETS[(env_id, name)].env_spec()
    assert EnvSpec.from_json(json.loads(json.dumps(spec.to_json()))) == spec
    env = spec.make_env()
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_preset_errors():
    with pytest.raises(ValueError, match=r"CartPole-v1 has no preset 'lab'; its presets are \['default'\]"):
        TabularQ("CartPole-v1", preset="lab")
    with pytest.raises(ValueError, match="has no presets"):
        TabularQ("FrozenLake8x8-v1", preset="default")
    with pytest.raises(TypeError, match="needs an env id"):
        TabularQ(gym.make("Taxi-v4"), preset="default")
    assert preset_names("Taxi-v4") == ["default"]
    assert get_preset("FrozenLake8x8-v1") is None


class BoxObservations(gym.Env):
    observation_space = spaces.Box(-1.0, 1.0, (2,))
    action_space = spaces.Discrete(2)


gym.register("tests/BoxObservations-v0", entry_point=BoxObservations)


def test_a_box_id_without_preset_says_how_to_wrap_it():
    with pytest.raises(
        TypeError,
        match=r"BoxObservations-v0 has a Box.*DiscretizeObservation\(gym.make\('tests/BoxObservations-v0'\)",
    ):
        TabularQ("tests/BoxObservations-v0")


def test_continuous_actions_are_named_before_the_observations():
    # Pendulum's actions are continuous too: discretizing its observations would not be enough.
    with pytest.raises(TypeError, match=r"needs a Discrete action space, and Pendulum-v1 has Box"):
        TabularQ("Pendulum-v1")


def test_discretizer_and_preset_are_saved_and_rebuild_the_env(tmp_path):
    model = TabularQ("MountainCar-v0", preset="grid", seed=0).learn(1_000)
    model.save(tmp_path / "model")
    loaded = TabularQ.load(tmp_path / "model")
    assert loaded.env_spec == model.env_spec
    assert loaded.discretizer == model.discretizer
    env = loaded.make_env()
    obs, _ = env.reset(seed=0)
    assert loaded.observation_space.contains(obs)
    loaded.set_env(make_vec_env(loaded.make_env, n_envs=1))
    loaded.learn(500)


def test_load_refuses_another_discretization_with_equal_spaces(tmp_path):
    TabularQ("MountainCar-v0", preset="grid", seed=0).save(tmp_path / "model")
    other = DiscretizeObservation(gym.make("MountainCar-v0"), 10, low=[-1.0, -0.07])
    assert other.observation_space == spaces.Discrete(100)
    with pytest.raises(ValueError, match="DiscretizeObservation differs from the model's: low"):
        TabularQ.load(tmp_path / "model", env=other)
    with pytest.raises(ValueError, match="has no DiscretizeObservation"):
        TabularQ.load(tmp_path / "model", env=_undiscretized_with_100_states())
    model = TabularQ.load(tmp_path / "model")
    with pytest.raises(ValueError, match="differs from the model's: low"):
        model.set_env(other)


def _undiscretized_with_100_states() -> gym.Env:
    env = gym.make("FrozenLake-v1", map_name="8x8")
    env.observation_space = spaces.Discrete(100)
    env.action_space = spaces.Discrete(3)
    return env


def test_models_built_from_env_objects_cannot_rebuild_their_env():
    model = TabularQ(DiscretizeObservation(gym.make("MountainCar-v0"), 8))
    assert model.discretizer is not None
    with pytest.raises(ValueError, match="built from an env object"):
        model.make_env()


@pytest.mark.parametrize("seed", [0, 1])
def test_cartpole_preset_balances_within_a_few_seconds(seed):
    # 193 to 200 steps on seeds 0 to 3 after 60k steps (a random policy lasts about 22); 475 and
    # more takes about 80k (benchmarks/preset_targets.py).
    model = TabularQ("CartPole-v1", seed=seed).learn(60_000)
    assert greedy_return(model, model.make_env, episodes=20, seed=1_000) >= 175


@pytest.mark.parametrize("seed", [0, 1])
def test_mountain_car_preset_learns_within_seconds(seed):
    # Tile coding with Q(lambda): well past the grid preset's -160 target after 30k steps.
    model = TabularQ("MountainCar-v0", seed=seed).learn(30_000)
    assert greedy_return(model, model.make_env, episodes=30, seed=1_000) >= -130
