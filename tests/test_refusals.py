"""A refused call changes no state, and the checks a file or an argument meets name what is wrong:
huge step budgets, Double Q's two tables, out-of-range values, ``custom_objects``, SARSA's waiting
transition across a change in the number of envs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from conftest import TinyChain
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from tabular_sb3 import DoubleQ, TabularQ, TabularSARSA
from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.common.archive import InvalidModelFile

ALGORITHMS = list(TABULAR_ALGORITHMS.values())  # every registered algorithm


def _state(model: Any) -> tuple[Any, ...]:
    traces = None if model._traces is None else model._traces.tobytes()
    return (
        model.num_timesteps,
        model._episode_num,
        model._n_updates,
        None if model._last_obs is None else np.asarray(model._last_obs).tobytes(),
        model.q_table.tobytes(),
        model.policy.visits.tobytes(),
        traces,
        model._rng.bit_generator.state["state"]["state"],
    )


@pytest.mark.parametrize("vector", [False, True], ids=["VecEnv", "VectorEnv"])
@pytest.mark.parametrize("algo", ALGORITHMS)
@pytest.mark.parametrize("total", [10**400, 2**62 + 1, 0, -3])
@pytest.mark.parametrize("reset", [True, False])
def test_a_refused_step_budget_changes_nothing(algo, vector, total, reset):
    if vector and not algo.batched_rule:
        pytest.skip(f"{algo.__name__} has no batched rule: the vector path refuses it (test_vector_family)")
    env = SyncVectorEnv([TinyChain] * 2, autoreset_mode=AutoresetMode.NEXT_STEP) if vector else None
    model = algo(env if vector else DummyVecEnv([TinyChain]), seed=0).learn(50)
    before = _state(model)
    with pytest.raises(ValueError, match="total_timesteps must be between 1 and"):
        model.learn(total, reset_num_timesteps=reset)
    assert _state(model) == before


def test_a_budget_that_would_pass_the_counters_limit_is_refused():
    model = TabularQ("FrozenLake-v1", seed=0).learn(10)
    model.num_timesteps = 2**62 - 5
    with pytest.raises(ValueError, match="num_timesteps"):
        model.learn(10, reset_num_timesteps=False)
    assert model.num_timesteps == 2**62 - 5


def test_double_q_set_parameters_restarts_both_tables_from_the_new_table():
    model = DoubleQ("FrozenLake-v1", seed=0).learn(2_000)
    table = np.arange(64, dtype=np.float64).reshape(16, 4)
    model.set_parameters({"policy": {"q_table": table}}, exact_match=False)
    np.testing.assert_array_equal(model.q_table_a, table)
    np.testing.assert_array_equal(model.q_table_b, table)


def test_double_q_tables_near_the_float_limit_learn_a_finite_mean_that_saves(tmp_path):
    model = DoubleQ("FrozenLake-v1", seed=0)
    for table in (model.q_table_a, model.q_table_b, model.q_table):
        table[...] = 1.7e308
    model.learn(300)
    assert np.isfinite(model.q_table).all()
    np.testing.assert_array_equal(model.q_table, model.q_table_a * 0.5 + model.q_table_b * 0.5)
    model.save(tmp_path / "near_the_limit.zip")
    assert np.array_equal(DoubleQ.load(tmp_path / "near_the_limit.zip").q_table, model.q_table)


def test_a_double_q_file_whose_table_is_not_the_mean_of_its_two_is_refused(tmp_path):
    model = DoubleQ("FrozenLake-v1", seed=0).learn(2_000)
    model.q_table[0, 0] += 1.0  # no longer the mean of q_table_a and q_table_b
    model.save(tmp_path / "model.zip")
    with pytest.raises(InvalidModelFile, match="q_table must be the mean of q_table_a and q_table_b"):
        DoubleQ.load(tmp_path / "model.zip")


@pytest.mark.parametrize(
    ("custom_objects", "error", "message"),
    [
        ({"exploration_rate": 2}, ValueError, r"custom_objects\['exploration_rate'\]"),
        ({"gamma": -0.5}, ValueError, r"custom_objects\['gamma'\]"),
        ({"gamma": "high"}, (TypeError, ValueError), r"custom_objects\['gamma'\]"),
        ({"seed": 1.5}, (TypeError, ValueError), r"custom_objects\['seed'\]"),
        ([("gamma", 0.9)], TypeError, "custom_objects must be a dict"),
    ],
)
def test_custom_objects_are_checked_as_the_files_fields_are(custom_objects, error, message, tmp_path):
    TabularQ("FrozenLake-v1", seed=0).learn(100).save(tmp_path / "model.zip")
    with pytest.raises(error, match=message):
        TabularQ.load(tmp_path / "model.zip", custom_objects=custom_objects)


def test_custom_objects_replace_the_files_fields_and_ignore_names_it_does_not_hold(tmp_path):
    TabularQ("FrozenLake-v1", seed=0).learn(100).save(tmp_path / "model.zip")
    loaded = TabularQ.load(tmp_path / "model.zip", custom_objects={"gamma": 0.5, "clip_range": 0.2})
    assert loaded.gamma == 0.5


def test_a_q_init_range_wider_than_a_float_is_refused():
    with pytest.raises(ValueError, match=r"q_init's range .* is wider than a float can hold"):
        TabularQ("FrozenLake-v1", q_init=(-1.7e308, 1.7e308))


def test_sarsa_learns_its_waiting_transition_when_loaded_onto_another_number_of_envs(tmp_path):
    model = TabularSARSA(make_vec_env("FrozenLake-v1", n_envs=2, seed=0), seed=0).learn(101)
    assert model._pending_updates is not None  # the last step's transitions wait for their next actions
    model.save(tmp_path / "model.zip")
    visits = int(model.policy.visits.sum())
    waiting = sum(transition is not None for transition in model._pending_updates)
    loaded = TabularSARSA.load(tmp_path / "model.zip", env=make_vec_env("FrozenLake-v1", n_envs=3, seed=1))
    loaded.learn(3, reset_num_timesteps=False)
    # Every waiting transition is learned (with the expectation), then one step of 3 envs waits.
    assert int(loaded.policy.visits.sum()) == visits + waiting


def _sarsa_waiting_on_tiles(tmp_path: Any) -> Any:
    model = TabularSARSA("MountainCar-v0", seed=0).learn(50)
    assert model._pending_updates is not None
    model.save(tmp_path / "model.zip")
    return tmp_path / "model.zip"


def test_a_tile_coded_files_waiting_rows_must_be_one_per_tiling(tmp_path):
    from test_save_exclude import rewritten

    def shuffle(data: dict[str, Any]) -> None:
        rows = data["pending_updates"][0]["rows"]
        data["pending_updates"][0]["rows"] = [rows[1], rows[0], *rows[2:]]  # tilings 1, 0, ...

    path = rewritten(_sarsa_waiting_on_tiles(tmp_path), shuffle)
    with pytest.raises(InvalidModelFile, match="must hold one row of each tiling, in order"):
        TabularSARSA.load(path)


def test_a_files_grid_that_does_not_fit_its_table_is_refused(tmp_path):
    from test_save_exclude import rewritten

    TabularQ("MountainCar-v0", preset="grid", seed=0).learn(50).save(tmp_path / "model.zip")

    def wider(data: dict[str, Any]) -> None:
        data["discretizer"]["bins"] = [11, 10]  # 110 cells for a table of 100 rows

    with pytest.raises(InvalidModelFile, match="discretizer"):
        TabularQ.load(rewritten(tmp_path / "model.zip", wider))


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_huge_finite_values_make_learn_refuse_with_a_value_error(algo):
    model = algo("FrozenLake-v1", learning_rate=1.0, gamma=1.0, seed=0)
    model.q_table[:, 0] = -1.7e308  # a TD error from -1.7e308 to +1.7e308 overflows
    model.q_table[:, 1:] = 1.7e308
    if isinstance(model, DoubleQ):
        model.q_table_a[...] = model.q_table_b[...] = model.q_table
    with pytest.raises(ValueError, match="non-finite TD update"):
        model.learn(2_000)
    assert np.isfinite(model.q_table).all()


class RaiseAtStart(BaseCallback):
    def _on_training_start(self) -> None:
        raise RuntimeError("refused at the start")

    def _on_step(self) -> bool:
        return True


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "CliffWalking-v1"])
@pytest.mark.parametrize("algo", ALGORITHMS)
def test_a_callback_raising_at_the_start_leaves_a_fresh_start_that_learns_as_one(algo, env_id):
    # With reset_num_timesteps=True the counters and the env are reset before on_training_start:
    # the model is then a fresh start on its table, and learning goes on as from one (the
    # transitions SARSA kept waiting belong to the episodes the reset ended; CliffWalking's
    # rewards make them count).
    model = algo(env_id, seed=0).learn(300)
    twin = algo(env_id, seed=0).learn(300)
    with pytest.raises(RuntimeError, match="refused at the start"):
        model.learn(500, callback=RaiseAtStart())
    assert model.num_timesteps == 0
    model.learn(500, reset_num_timesteps=False)
    twin.learn(500)
    np.testing.assert_array_equal(model.q_table, twin.q_table)
