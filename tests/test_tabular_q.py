"""TabularQ's constructor, spaces, update rule, predict and learning outcomes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import TinyChain, frozen_lake, greedy_return
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

from tabular_sb3 import TabularPolicy, TabularQ
from tabular_sb3.common.schedules import ExponentialSchedule

# ----------------------------------------------------------------- constructor forms


@pytest.mark.parametrize(
    "build",
    [
        pytest.param(lambda env: TabularQ(env), id="env-only"),
        pytest.param(lambda env: TabularQ("TabularPolicy", env), id="alias-and-env"),
        pytest.param(lambda env: TabularQ(policy="TabularPolicy", env=env), id="keywords"),
        pytest.param(lambda env: TabularQ(policy=TabularPolicy, env=env), id="policy-class"),
        pytest.param(lambda env: TabularQ(TabularPolicy, env), id="class-positional"),
    ],
)
def test_constructor_forms_build_the_same_model(build):
    model = build(frozen_lake())
    assert isinstance(model.policy, TabularPolicy)
    assert model.q_table.shape == (16, 4)
    assert model.n_envs == 1


def test_env_id_string_is_an_env_not_a_policy():
    model = TabularQ("FrozenLake-v1")
    assert model.q_table.shape == (16, 4)


def test_a_model_without_env_refuses_to_learn(tmp_path):
    with pytest.raises(TypeError, match="needs an env to size its table"):
        TabularQ()
    TabularQ(frozen_lake()).save(tmp_path / "model")
    model = TabularQ.load(tmp_path / "model")
    assert model.env is None
    with pytest.raises(ValueError, match="learn\\(\\) needs an environment"):
        model.learn(10)


@pytest.mark.parametrize(
    ("args", "kwargs", "message"),
    [
        ((frozen_lake(),), {"env": frozen_lake()}, "got an env twice"),
        (("MlpPolicy", frozen_lake()), {}, "neural-network policy"),
        ((int, frozen_lake()), {}, "TabularPolicy or a subclass"),
        ((frozen_lake(),), {"buffer_size": 10, "learning_starts": 5}, "buffer_size, learning_starts"),
        ((frozen_lake(),), {"target_update_interval": 10}, "target_update_interval"),
        ((frozen_lake(),), {"not_an_argument": 1}, "unexpected keyword arguments: not_an_argument"),
        ((frozen_lake(),), {"learning_rate": lambda _: 0.1}, "learning_rate must be a float, or one of"),
        ((frozen_lake(),), {"seed": 1.5}, "seed must be an int"),
    ],
)
def test_conflicting_or_foreign_arguments_raise_type_error(args, kwargs, message):
    with pytest.raises(TypeError, match=message):
        TabularQ(*args, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gamma": 1.5}, "gamma must lie in"),
        ({"gamma": -0.1}, "gamma must lie in"),
        ({"learning_rate": 1.5}, "learning_rate must lie in"),  # 0 is allowed: a schedule may end there
        ({"learning_rate": -1.0}, "learning_rate must lie in"),
        ({"exploration_initial_eps": 1.1}, "exploration_initial_eps"),
        ({"exploration_final_eps": -0.1}, "exploration_final_eps"),
        ({"exploration_fraction": 2.0}, "exploration_fraction"),
        ({"q_init": (1.0, -1.0)}, "low <= high"),
        ({"q_init": (1.0, 2.0, 3.0)}, "pair"),
        ({"q_init": float("nan")}, "q_init must be finite"),
        ({"stats_window_size": 0}, "stats_window_size"),
    ],
)
def test_out_of_range_hyperparameters_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TabularQ(frozen_lake(), **kwargs)


@pytest.mark.parametrize(
    "schedule",
    [
        0.3,
        ConstantSchedule(0.3),
        LinearSchedule(0.5, 0.1, 0.5),
        FloatSchedule(0.3),
        ExponentialSchedule(0.5, 0.05),
    ],
)
def test_serializable_learning_rate_schedules_are_accepted(schedule, tmp_path):
    model = TabularQ(frozen_lake(), learning_rate=schedule).learn(50)
    model.save(tmp_path / "model")
    assert TabularQ.load(tmp_path / "model").lr_schedule(0.5) == pytest.approx(model.lr_schedule(0.5))


# ------------------------------------------------------------------------- spaces


@pytest.mark.parametrize(
    ("observation_space", "shape"),
    [
        (spaces.Discrete(5), (5, 2)),
        (spaces.Discrete(5, start=-2), (5, 2)),
        (spaces.MultiDiscrete([3, 4]), (3, 4, 2)),
        (spaces.MultiDiscrete([3, 4], start=[1, -1]), (3, 4, 2)),
        (spaces.Tuple((spaces.Discrete(32), spaces.Discrete(11), spaces.Discrete(2))), (32, 11, 2, 2)),
    ],
)
def test_table_shape_follows_the_observation_space(observation_space, shape):
    policy = TabularPolicy(observation_space, spaces.Discrete(2))
    assert policy.q_table.shape == shape


@pytest.mark.parametrize(
    ("env_id", "space_name"),
    [("MountainCar-v0", "Box"), ("CartPole-v1", "Box")],
)
def test_box_observations_are_refused_with_a_pointer_to_the_discretizer(env_id, space_name):
    with pytest.raises(TypeError, match=f"observation_space={space_name}.*DiscretizeObservation"):
        TabularQ(gym.make(env_id))


@pytest.mark.parametrize(
    ("observation_space", "action_space", "message"),
    [
        (spaces.Box(0, 1, (2,)), spaces.Discrete(2), "observation_space=Box"),
        (spaces.Dict({"a": spaces.Discrete(2)}), spaces.Discrete(2), "observation_space=Dict"),
        (spaces.Tuple((spaces.Discrete(2), spaces.Box(0, 1))), spaces.Discrete(2), "observation_space=Tuple"),
        (spaces.Discrete(3), spaces.Box(-1, 1, (1,)), "action_space=Box"),
        (spaces.Discrete(3), spaces.MultiDiscrete([2, 2]), "action_space=MultiDiscrete"),
    ],
)
def test_unsupported_spaces_raise_type_error_naming_the_space(observation_space, action_space, message):
    with pytest.raises(TypeError, match=message):
        TabularPolicy(observation_space, action_space)


def test_table_over_the_size_limit_is_refused_before_allocation():
    space = spaces.MultiDiscrete([100] * 8)  # 10^16 states, as 100 bins on LunarLander would give
    with pytest.raises(ValueError, match=r"needs \d+ bytes.*max_table_bytes.*fewer bins"):
        TabularPolicy(space, spaces.Discrete(4))


def test_table_dtype_option():
    model = TabularQ(frozen_lake(), policy_kwargs={"dtype": "float32"}, seed=0).learn(300)
    assert model.q_table.dtype == np.float32
    with pytest.raises(ValueError, match="dtype must be one of"):
        TabularQ(frozen_lake(), policy_kwargs={"dtype": "float16"})


def test_discrete_action_space_with_start_offset():
    env = TimeLimit(TinyChain(), max_episode_steps=20)
    env.action_space = spaces.Discrete(2, start=5)
    stepped = []
    original_step = env.step

    def step(action):
        stepped.append(int(action))
        return original_step(int(action) - 5)

    env.step = step  # type: ignore[method-assign]
    model = TabularQ(env, seed=0).learn(100)
    assert set(stepped) <= {5, 6}
    action, _ = model.predict(0, deterministic=True)
    assert int(action) in (5, 6)


# -------------------------------------------------------------- the update rule


def _chain_model(env: gym.Env, **kwargs) -> TabularQ:
    model = TabularQ(
        env, learning_rate=0.5, gamma=0.9, exploration_initial_eps=0.0, exploration_final_eps=0.0, **kwargs
    )
    initial = np.array([[0.2, 0.1], [0.0, 0.3], [0.0, 0.0]])
    model.set_parameters({"policy": {"q_table": initial}}, exact_match=False)
    return model


def test_golden_q_table_on_a_hand_computable_chain(tiny_chain):
    """Five greedy steps on TinyChain, every update written out by hand."""
    model = _chain_model(tiny_chain).learn(5)
    lr, gamma = 0.5, 0.9
    q00 = 0.2 + lr * (-1 + gamma * 0.2 - 0.2)  # stays (0.2 > 0.1): reward -1, back in state 0
    q01 = 0.1 + lr * (0 + gamma * 0.3 - 0.1)  # now 0.1 > q00: moves to state 1
    q11 = 0.3 + lr * (1 - 0.3)  # moves into the goal: terminal, no bootstrap
    q01 = q01 + lr * (0 + gamma * q11 - q01)  # new episode from state 0
    q11 = q11 + lr * (1 - q11)
    expected = np.array([[q00, q01], [0.0, q11], [0.0, 0.0]])
    np.testing.assert_array_equal(model.q_table, expected)
    np.testing.assert_array_equal(model.policy.visits, [[1, 2], [0, 2], [0, 0]])


def test_truncation_bootstraps_from_the_terminal_observation():
    model = _chain_model(TimeLimit(TinyChain(), max_episode_steps=2)).learn(2)
    lr, gamma = 0.5, 0.9
    q00 = 0.2 + lr * (-1 + gamma * 0.2 - 0.2)
    q01 = 0.1 + lr * (0 + gamma * 0.3 - 0.1)  # truncated in state 1: bootstrap from it anyway
    np.testing.assert_array_equal(model.q_table[0], [q00, q01])


def test_observation_space_start_offset_indexes_rows_from_zero():
    model = _chain_model(TinyChain(start=10)).learn(5)
    assert model.q_table[1, 1] == pytest.approx(0.3 + 0.5 * (1 - 0.3) + 0.5 * (1 - (0.3 + 0.5 * 0.7)))
    assert model.predict(11, deterministic=True)[0] == 1


# ------------------------------------------------------------------------ predict


def test_predict_single_and_batched_observations():
    model = TabularQ(TinyChain())
    model.set_parameters(
        {"policy": {"q_table": np.array([[0.0, 1.0], [2.0, 1.0], [0.0, 0.0]])}}, exact_match=False
    )
    action, state = model.predict(0, deterministic=True)
    assert action.shape == ()
    assert int(action) == 1
    assert state is None
    actions, _ = model.predict(np.array([0, 1, 2]), deterministic=True)
    np.testing.assert_array_equal(actions, [1, 0, 0])  # state 2 ties: lowest index
    np.testing.assert_array_equal(model.q_values(np.array([0, 1])), [[0.0, 1.0], [2.0, 1.0]])


def test_predict_on_vec_env_batches_and_tuple_observations():
    vec_env = make_vec_env("Blackjack-v1", n_envs=3, seed=0)
    model = TabularQ(vec_env, seed=0)
    obs = vec_env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (3,)
    single, _ = model.predict((14, 10, 0), deterministic=True)
    assert single.shape == ()


def test_stochastic_predict_draws_once_per_observation_from_the_model_generator():
    model = TabularQ(TinyChain(), exploration_initial_eps=1.0, seed=3)
    np.random.seed(123)
    global_state = np.random.get_state()[1].copy()
    actions, _ = model.predict(np.zeros(2000, dtype=np.int64))
    assert np.array_equal(np.random.get_state()[1], global_state)
    assert 0.4 < actions.mean() < 0.6  # each observation explored independently
    again = TabularQ(TinyChain(), exploration_initial_eps=1.0, seed=3).predict(
        np.zeros(2000, dtype=np.int64)
    )[0]
    np.testing.assert_array_equal(actions, again)


@pytest.mark.parametrize(
    ("observation", "error", "message"),
    [
        (3, ValueError, "out of range"),
        (-1, ValueError, "out of range"),
        (1.0, TypeError, "must hold integers"),
        (True, TypeError, "must hold integers"),
        (float("nan"), TypeError, "must hold integers"),
        (np.zeros((2, 2), dtype=np.int64), ValueError, "scalar or a 1-D batch"),
        ((0, {}), ValueError, "obs, info"),
    ],
)
def test_predict_refuses_bad_observations(observation, error, message):
    model = TabularQ(TinyChain())
    with pytest.raises(error, match=message):
        model.predict(observation)


# ----------------------------------------------------------------------- learning


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_frozen_lake_is_solved(seed):
    model = TabularQ(frozen_lake(), seed=seed).learn(3_000)
    mean_reward, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=5, deterministic=True)
    assert mean_reward == 1.0


@pytest.mark.parametrize("seed", [0, 1])
def test_taxi_reaches_a_mean_return_of_seven(seed):
    model = TabularQ("Taxi-v4", learning_rate=0.5, seed=seed).learn(80_000)
    assert greedy_return(model, "Taxi-v4", episodes=50, seed=1000) >= 7.0


def test_blackjack_clearly_beats_the_random_policy():
    # The random policy averages about -0.4; the optimal one about -0.05.
    model = TabularQ("Blackjack-v1", learning_rate=0.05, exploration_fraction=0.5, seed=0).learn(100_000)
    mean_reward, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=3_000, deterministic=True)
    assert mean_reward > -0.2


def test_n_envs_four_learns_frozen_lake():
    env = make_vec_env("FrozenLake-v1", n_envs=4, seed=0, env_kwargs={"is_slippery": False})
    model = TabularQ(env, seed=0).learn(8_000)
    assert model.num_timesteps == 8_000
    assert greedy_return(model, "FrozenLake-v1", episodes=3, is_slippery=False) == 1.0


# -------------------------------------------------------------------- determinism


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "Taxi-v4", "Blackjack-v1"])
def test_same_seed_gives_a_bit_identical_table(env_id):
    tables = [TabularQ(env_id, q_init=(-1.0, 1.0), seed=7).learn(3_000).q_table for _ in range(2)]
    np.testing.assert_array_equal(tables[0], tables[1])
    other = TabularQ(env_id, q_init=(-1.0, 1.0), seed=8).learn(3_000).q_table
    assert not np.array_equal(tables[0], other)


def test_learn_returns_self_and_repeated_learn_keeps_the_table():
    model = TabularQ(frozen_lake(), seed=0)
    assert model.learn(500) is model
    table = model.q_table.copy()
    model.learn(500)
    assert model.num_timesteps == 500  # reset_num_timesteps=True restarts the counter
    assert np.count_nonzero(model.q_table) >= np.count_nonzero(table)
    model.learn(500, reset_num_timesteps=False)
    assert model.num_timesteps == 1_000


@pytest.mark.parametrize(
    ("total_timesteps", "error"),
    [(0, ValueError), (-5, ValueError), (1.5, TypeError), (True, TypeError)],
)
def test_learn_refuses_bad_total_timesteps(total_timesteps, error):
    with pytest.raises(error, match="total_timesteps"):
        TabularQ(frozen_lake()).learn(total_timesteps)


def test_non_finite_reward_stops_learning_before_the_table_is_corrupted():
    class NanReward(gym.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, float("nan") if obs == 1 else reward, terminated, truncated, info

    model = _chain_model(NanReward(TinyChain()))
    with pytest.raises(ValueError, match="non-finite TD update at timestep 2"):
        model.learn(10)
    assert np.all(np.isfinite(model.q_table))
    assert model.q_table.flags.writeable
