"""Bad arguments, observations, rewards and spaces at run time: a ValueError or TypeError naming them.

The Discrete predict cases, the basic out-of-range hyperparameters and the NaN reward live in
test_tabular_q.py; this file adds the rest. It also runs itself under ``python -O``, since
validation must not rely on ``assert``.
"""

from __future__ import annotations

import ast
import os
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import UNDER_O, TinyChain, frozen_lake, run_under_python_O
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.callbacks import BaseCallback

import tabular_sb3
from tabular_sb3 import TabularQ


class SpacesEnv(gym.Env):
    """An env with the given spaces that always observes its first observation."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, True, False, {}


# ---------------------------------------------------------------------------- predict
MULTI_DISCRETE = spaces.MultiDiscrete([3, 4], start=[0, -1])
PREDICT_CASES = {
    "MultiDiscrete": (
        MULTI_DISCRETE,
        [
            (np.array([3, 0]), ValueError, r"observation 3 \(component 0\) is out of range"),
            (np.array([0, 3]), ValueError, r"observation 3 \(component 1\) is out of range"),
            (np.array([0, -2]), ValueError, r"observation -2 \(component 1\) is out of range"),
            (np.array([[0, 0], [-1, 0]]), ValueError, "observation -1 .*out of range"),
            (np.array([1.0, 2.0]), TypeError, "must hold integers, got float64"),
            (np.array([True, False]), TypeError, "must hold integers, got bool"),
            (np.array([np.nan, 1.0]), TypeError, "must hold integers"),
            (np.array([1, 2, 3]), ValueError, r"shape \(2,\) or \(batch, 2\).*got \(3,\)"),
            (np.zeros((2, 2, 2), dtype=np.int64), ValueError, r"got \(2, 2, 2\)"),
            (5, ValueError, r"got \(\)"),
            ("12", TypeError, "must hold integers"),
        ],
    ),
    "Tuple (Blackjack)": (
        spaces.Tuple((spaces.Discrete(32), spaces.Discrete(11), spaces.Discrete(2))),
        [
            ((32, 5, 0), ValueError, r"observation 32 \(component 0\) is out of range"),
            ((14, 11, 0), ValueError, r"observation 11 \(component 1\) is out of range"),
            ((-1, 5, 0), ValueError, r"observation -1 \(component 0\) is out of range"),
            (([14, 40], [5, 5], [0, 0]), ValueError, r"observation 40 \(component 0\) is out of range"),
            ((14.0, 5, 0), TypeError, "must hold integers, got float64"),
            ((14, 5, True), TypeError, "must hold integers, got bool"),
            ((np.nan, 5, 0), TypeError, "must hold integers"),
            ((14, 5), ValueError, "must be a tuple of 3 values"),
            ((14, 5, 0, 0), ValueError, "must be a tuple of 3 values"),
            (np.array([14, 5, 0]), ValueError, "must be a tuple of 3 values"),
            (([14, 15], [5], [0, 1]), ValueError, "scalars or 1-D arrays of one length"),
            ((14, [5, 6], 0), ValueError, "scalars or 1-D arrays of one length"),
            (((14, 5, 0), {}), ValueError, r"\(obs, info\) pair"),
        ],
    ),
    "Discrete": (
        spaces.Discrete(3),
        [
            (np.array([0, 3]), ValueError, "observation 3 is out of range"),
            ([0, 1.5], TypeError, "must hold integers"),
            (None, TypeError, "must hold integers"),
            ("0", TypeError, "must hold integers"),
            (np.array([[[0]]]), ValueError, "scalar or a 1-D batch"),
        ],
    ),
}


def _predict_cases() -> list[Any]:
    return [
        pytest.param(space_name, observation, error, message, id=f"{space_name}-{i}")
        for space_name, (_, cases) in PREDICT_CASES.items()
        for i, (observation, error, message) in enumerate(cases)
    ]


@pytest.mark.parametrize("deterministic", [True, False], ids=["greedy", "epsilon-greedy"])
@pytest.mark.parametrize(("space_name", "observation", "error", "message"), _predict_cases())
def test_predict_refuses_bad_observations_naming_them(space_name, observation, error, message, deterministic):
    model = TabularQ(SpacesEnv(PREDICT_CASES[space_name][0], spaces.Discrete(2)), seed=0)
    with pytest.raises(error, match=message):
        model.predict(observation, deterministic=deterministic)
    with pytest.raises(error, match=message):
        model.policy.predict(observation)
    with pytest.raises(error, match=message):
        model.q_values(observation)


# ------------------------------------------------------------------ rewards during learn
class ConstantReward(gym.Env):
    """One state, one action, the same reward at every step: the TD target grows each step."""

    observation_space = spaces.Discrete(1)
    action_space = spaces.Discrete(1)

    def __init__(self, reward: float) -> None:
        self.reward = reward

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        return 0, self.reward, False, False, {}


class TableRecorder(BaseCallback):
    """A copy of the table at each step, taken before that step's transition is learned."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.tables.append(self.model.q_table.copy())
        return True


@pytest.mark.parametrize(
    ("reward", "dtype", "failing_step"),
    [
        (float("inf"), "float64", 1),
        (float("-inf"), "float64", 1),
        (float("nan"), "float32", 1),
        (3e38, "float32", 2),  # fits float32; twice it does not
    ],
    ids=["inf", "-inf", "nan float32", "float32 overflow"],
)
@pytest.mark.parametrize("trace_lambda", [0.0, 0.5], ids=["one-step", "Q(lambda)"])
@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_a_non_finite_td_update_stops_learning_before_the_table_changes(
    reward, dtype, failing_step, trace_lambda
):
    model = TabularQ(
        ConstantReward(reward),
        learning_rate=1.0,
        gamma=1.0,
        trace_lambda=trace_lambda,
        policy_kwargs={"dtype": dtype},
        seed=0,
    )
    recorder = TableRecorder()
    with pytest.raises(ValueError, match=f"non-finite TD update at timestep {failing_step} .*reward="):
        model.learn(10, callback=recorder)
    assert len(recorder.tables) == failing_step
    np.testing.assert_array_equal(model.q_table, recorder.tables[-1])  # the failing step left no trace
    assert np.all(np.isfinite(model.q_table))
    assert model.q_table.flags.writeable


def test_a_float64_overflow_from_finite_numbers_is_caught_too():
    # A step size lies in [0, 1], so a float64 TD error overflows only between extreme values:
    # the greedy value 1.7e308 against a taken action's -1.7e308.
    env = ConstantReward(0.0)
    env.action_space = spaces.Discrete(2)
    model = TabularQ(env, learning_rate=1.0, gamma=1.0, exploration_initial_eps=1.0, seed=0)
    model.policy.set_q_table(np.array([[1.7e308, -1.7e308]]))
    with pytest.raises(ValueError, match=r"non-finite TD update at timestep \d+ .*TD error=inf"):
        model.learn(100)
    np.testing.assert_array_equal(model.q_table, [[1.7e308, -1.7e308]])
    assert model.q_table.flags.writeable


# -------------------------------------------------------------------- hyperparameters
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gamma": float("inf")}, "gamma must be finite"),
        ({"learning_rate": float("nan")}, "learning_rate must be finite"),
        ({"exploration_fraction": -0.1}, "exploration_fraction must lie in"),
        ({"exploration_initial_eps": -0.1}, "exploration_initial_eps must lie in"),
        ({"exploration_final_eps": 1.5}, "exploration_final_eps must lie in"),
        ({"q_init": (0.0, float("inf"))}, "q_init high must be finite"),
        ({"stats_window_size": -3}, "stats_window_size must be >= 1"),
        ({"verbose": -1}, "verbose must be >= 0"),
        ({"seed": -1}, "seed must be between 0 and 4294967295"),
        ({"seed": 2**32}, "seed must be between 0 and 4294967295"),
        ({"policy_kwargs": {"max_table_bytes": 0}}, "max_table_bytes must be a positive int"),
    ],
)
def test_out_of_range_arguments_raise_value_error_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TabularQ(frozen_lake(), **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gamma": "0.9"}, "gamma must be a number"),
        ({"gamma": [0.9]}, "gamma must be a number"),
        ({"learning_rate": "0.1"}, "learning_rate must be a float, or one of"),
        ({"learning_rate": [0.1]}, "learning_rate must be a float, or one of"),
        ({"exploration_fraction": "0.1"}, "exploration_fraction must be a number"),
        ({"exploration_initial_eps": "1"}, "exploration_initial_eps must be a number"),
        ({"exploration_final_eps": [0.1]}, "exploration_final_eps must be a number"),
        ({"q_init": "0"}, "q_init must be a number"),
        ({"q_init": ("a", 1.0)}, "q_init low must be a number"),
        ({"stats_window_size": "100"}, "stats_window_size must be an int"),
        ({"stats_window_size": 10.0}, "stats_window_size must be an int"),
        ({"verbose": "1"}, "verbose must be an int"),
        ({"verbose": None}, "verbose must be an int"),
        ({"seed": "0"}, "seed must be an int"),
        ({"tensorboard_log": 5}, "tensorboard_log must be a folder path or None"),
        ({"policy_kwargs": "float32"}, "policy_kwargs must be a dict or None"),
        ({"policy_kwargs": {"net_arch": [64]}}, "unexpected keyword argument 'net_arch'"),
    ],
)
def test_wrong_types_raise_type_error_naming_the_argument(kwargs, message):
    with pytest.raises(TypeError, match=message):
        TabularQ(frozen_lake(), **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"total_timesteps": "10"}, TypeError, "total_timesteps must be an int"),
        ({"total_timesteps": None}, TypeError, "total_timesteps must be an int"),
        ({"total_timesteps": float("inf")}, TypeError, "total_timesteps must be an int"),
        ({"total_timesteps": 10, "log_interval": 0}, ValueError, "log_interval must be >= 1"),
        ({"total_timesteps": 10, "log_interval": "4"}, TypeError, "log_interval must be an int"),
        ({"total_timesteps": 10, "log_interval": 1.5}, TypeError, "log_interval must be an int"),
        ({"total_timesteps": 10, "log_interval": [1]}, TypeError, "log_interval must be an int"),
    ],
)
def test_learn_refuses_bad_arguments_naming_them(kwargs, error, message):
    with pytest.raises(error, match=message):
        TabularQ(frozen_lake()).learn(**kwargs)


def test_learn_takes_numpy_integers():
    assert TabularQ(frozen_lake()).learn(np.int64(20), log_interval=np.int32(2)).num_timesteps == 20


# --------------------------------------------------------------------------- spaces
@pytest.mark.parametrize(
    ("observation_space", "action_space", "message"),
    [
        (spaces.Box(0, 1, (2,)), spaces.Discrete(2), "observation_space=Box.*DiscretizeObservation"),
        (spaces.Dict({"a": spaces.Discrete(2)}), spaces.Discrete(2), "observation_space=Dict"),
        (
            spaces.Tuple((spaces.Discrete(2), spaces.Tuple((spaces.Discrete(2),)))),
            spaces.Discrete(2),
            "observation_space=Tuple",
        ),
        (spaces.MultiDiscrete([[2, 2], [2, 2]]), spaces.Discrete(2), "observation_space=MultiDiscrete"),
        (spaces.Discrete(3), spaces.Tuple((spaces.Discrete(2),)), "action_space=Tuple"),
        (spaces.Discrete(3), spaces.MultiBinary(2), "action_space=MultiBinary"),
    ],
    ids=[
        "Box",
        "Dict",
        "nested Tuple",
        "2-D MultiDiscrete",
        "Tuple action",
        "MultiBinary action",
    ],
)
def test_an_env_with_unsupported_spaces_is_refused_naming_the_space(observation_space, action_space, message):
    with pytest.raises(TypeError, match=message):
        TabularQ(SpacesEnv(observation_space, action_space))


class ShiftedChain(gym.Wrapper):
    """TinyChain with observations from -2 and actions from 5: both spaces start away from 0."""

    def __init__(self) -> None:
        super().__init__(TimeLimit(TinyChain(start=-2), max_episode_steps=20))
        self.action_space = spaces.Discrete(2, start=5)
        self.actions: list[int] = []

    def step(self, action: Any) -> Any:
        self.actions.append(int(action))
        if int(action) not in (5, 6):
            raise ValueError(f"action {action} is outside {self.action_space}")
        return self.env.step(int(action) - 5)


def test_spaces_that_start_away_from_zero_work_end_to_end(tmp_path):
    env = ShiftedChain()
    model = TabularQ(env, seed=0).learn(300)
    assert set(env.actions) == {5, 6}
    greedy = model.predict(np.array([-2, -1]), deterministic=True)[0]
    np.testing.assert_array_equal(greedy, [6, 6])  # moving right is the way to the goal
    assert int(model.predict(-2)[0]) in (5, 6)

    model.save(tmp_path / "model")
    new_env = ShiftedChain()
    loaded = TabularQ.load(tmp_path / "model", env=new_env)
    assert loaded.action_space == spaces.Discrete(2, start=5)
    assert loaded.observation_space == spaces.Discrete(3, start=-2)
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    np.testing.assert_array_equal(loaded.predict(np.array([-2, -1]), deterministic=True)[0], greedy)
    loaded.learn(100)
    assert set(new_env.actions) <= {5, 6}
    assert loaded.num_timesteps == 100


# ------------------------------------------------------------------------ table size
def test_a_table_over_the_limit_gives_its_size_and_how_to_shrink_it():
    # FrozenLake: 16 x 4 cells of float64 plus int64 visits = 1024 bytes.
    with pytest.raises(
        ValueError, match=r"16 states x 4 actions needs 1024 bytes .*limit of 1000 bytes"
    ) as info:
        TabularQ(frozen_lake(), policy_kwargs={"max_table_bytes": 1000})
    assert "fewer bins per dimension" in str(info.value)
    assert "max_table_bytes" in str(info.value)


def test_a_huge_multi_discrete_space_is_refused_before_allocation():
    env = SpacesEnv(spaces.MultiDiscrete([1000] * 4), spaces.Discrete(3))
    with pytest.raises(
        ValueError, match=r"1000 x 1000 x 1000 x 1000 states x 3 actions needs 48000000000000 bytes"
    ):
        TabularQ(env)


# ---------------------------------------------------------------- no assert-based checks
def test_the_package_has_no_assert_statements():
    # python -O strips assert statements, so none may stand in for validation.
    package = pathlib.Path(tabular_sb3.__file__).parent
    found = [
        f"{path.relative_to(package)}:{node.lineno}"
        for path in sorted(package.rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Assert)
    ]
    assert found == []


@pytest.mark.skipif(bool(os.environ.get(UNDER_O)), reason="already running under python -O")
def test_this_file_passes_under_python_O():
    run_under_python_O(__file__)
