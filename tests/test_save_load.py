"""Saving and loading: the pickle-free file, exact round trips, and refusals."""

from __future__ import annotations

import io
import json
import pickle
import zipfile

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from conftest import frozen_lake
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import LinearSchedule

from tabular_sb3 import TabularPolicy, TabularQ
from tabular_sb3.common.schedules import ExponentialSchedule


def _trained(env_id: str = "FrozenLake-v1", steps: int = 2_000, **kwargs) -> TabularQ:
    kwargs.setdefault("seed", 0)
    return TabularQ(env_id, q_init=(-0.5, 0.5), **kwargs).learn(steps)


def _same_model(a: TabularQ, b: TabularQ) -> None:
    np.testing.assert_array_equal(a.q_table, b.q_table)
    np.testing.assert_array_equal(a.policy.visits, b.policy.visits)
    for name in (
        "num_timesteps",
        "_episode_num",
        "_n_updates",
        "gamma",
        "exploration_rate",
        "exploration_fraction",
        "exploration_initial_eps",
        "exploration_final_eps",
        "q_init",
        "seed",
        "_current_progress_remaining",
    ):
        assert getattr(a, name) == getattr(b, name), name
    assert a.lr_schedule(0.3) == b.lr_schedule(0.3)
    assert a.exploration_schedule(0.3) == b.exploration_schedule(0.3)
    assert a._rng.bit_generator.state == b._rng.bit_generator.state
    assert a._pending_draws == b._pending_draws


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "Taxi-v4", "Blackjack-v1"])
def test_round_trip_through_a_path_is_exact(env_id, tmp_path):
    model = _trained(env_id, learning_rate=LinearSchedule(0.5, 0.1, 0.5))
    model.save(tmp_path / "model")
    assert (tmp_path / "model.zip").is_file()  # .zip appended, as in SB3
    _same_model(model, TabularQ.load(tmp_path / "model"))
    _same_model(model, TabularQ.load(tmp_path / "model.zip"))


def test_a_folder_beside_the_zip_does_not_hide_it(tmp_path):
    # rl-zoo3's run folder: save(".../FrozenLake-v1") next to its FrozenLake-v1/ config folder.
    (tmp_path / "FrozenLake-v1").mkdir()
    model = _trained()
    model.save(tmp_path / "FrozenLake-v1")
    _same_model(model, TabularQ.load(tmp_path / "FrozenLake-v1"))
    with pytest.raises(IsADirectoryError):
        TabularQ.load(tmp_path)  # a folder without a .zip beside it is still refused


def test_round_trip_through_a_file_object_is_exact():
    model = _trained(learning_rate=ExponentialSchedule(0.5, 0.05))
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    _same_model(model, TabularQ.load(buffer))


def test_loading_never_unpickles(tmp_path, monkeypatch):
    _trained().save(tmp_path / "model")

    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    for module in (pickle, cloudpickle):
        monkeypatch.setattr(module, "loads", refuse)
        monkeypatch.setattr(module, "load", refuse)
    TabularQ.load(tmp_path / "model")
    TabularQ(frozen_lake()).policy.save(tmp_path / "policy.zip")
    TabularPolicy.load(tmp_path / "policy.zip")


def test_file_is_json_and_npy_with_sb3_key_names(tmp_path):
    _trained().save(tmp_path / "model.zip")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive:
        names = set(archive.namelist())
        data = json.loads(archive.read("data"))
    assert {"data", "q_table.npy", "visits.npy", "pending_draws.npy", "_stable_baselines3_version"} <= names
    for key in (
        "observation_space",
        "action_space",
        "num_timesteps",
        "learning_rate",
        "gamma",
        "exploration_rate",
        "exploration_final_eps",
        "policy_class",
        "seed",
        "n_envs",
    ):
        assert key in data
    assert data["format_version"] == 2
    assert not any(isinstance(value, dict) and ":serialized:" in value for value in data.values())


def test_resume_after_load_equals_uninterrupted_learning(tmp_path):
    def run(split: bool) -> np.ndarray:
        env = make_vec_env("Taxi-v4", n_envs=1, seed=3)
        model = TabularQ(env, exploration_fraction=0.0, exploration_final_eps=0.2, seed=3)
        if not split:
            return model.learn(4_000).q_table
        model.learn(2_000)
        model.save(tmp_path / "half")
        loaded = TabularQ.load(tmp_path / "half")
        loaded.set_env(env, force_reset=False)
        return loaded.learn(2_000, reset_num_timesteps=False).q_table

    np.testing.assert_array_equal(run(split=False), run(split=True))


def test_load_refuses_an_env_with_other_spaces(tmp_path):
    _trained().save(tmp_path / "model")
    with pytest.raises(
        ValueError, match=r"Observation spaces do not match: Discrete\(16\) != Discrete\(500\)"
    ):
        TabularQ.load(tmp_path / "model", env=gym.make("Taxi-v4"))
    with pytest.raises(ValueError, match=r"Action spaces do not match: Discrete\(4\) != Discrete\(3\)"):
        TabularQ.load(tmp_path / "model", env=_other_actions())


def _other_actions() -> gym.Env:
    env = frozen_lake()
    env.action_space = gym.spaces.Discrete(3)
    return env


def test_load_with_an_env_continues_learning_and_changes_hyperparameters(tmp_path):
    _trained().save(tmp_path / "model")
    vec_env = make_vec_env("FrozenLake-v1", n_envs=3, seed=0)
    model = TabularQ.load(tmp_path / "model", env=vec_env, gamma=0.5)
    assert model.n_envs == 3
    assert model.gamma == 0.5
    model.learn(300)
    with pytest.raises(TypeError, match="cannot change"):
        TabularQ.load(tmp_path / "model", replay_buffer=None)
    with pytest.raises(ValueError, match="gamma must lie in"):
        TabularQ.load(tmp_path / "model", gamma=3.0)
    with pytest.raises(ValueError, match="policy_kwargs must equal"):
        TabularQ.load(tmp_path / "model", policy_kwargs={"dtype": "float32"})


def test_custom_objects_replace_saved_fields(tmp_path):
    _trained().save(tmp_path / "model")
    model = TabularQ.load(tmp_path / "model", custom_objects={"learning_rate": 0.01})
    assert model.lr_schedule(1.0) == 0.01


def test_save_refuses_a_table_with_nan(tmp_path):
    model = TabularQ(frozen_lake())
    model.q_table[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        model.save(tmp_path / "model")
    assert not (tmp_path / "model.zip").exists()


def test_get_and_set_parameters(tmp_path):
    model = _trained()
    params = model.get_parameters()
    assert set(params) == {"policy"}
    assert set(params["policy"]) == {"q_table", "visits"}
    other = TabularQ(frozen_lake())
    other.set_parameters(params)
    np.testing.assert_array_equal(other.q_table, model.q_table)
    model.save(tmp_path / "model")
    fresh = TabularQ(frozen_lake())
    fresh.set_parameters(str(tmp_path / "model.zip"))
    np.testing.assert_array_equal(fresh.q_table, model.q_table)
    with pytest.raises(ValueError, match="shape"):
        fresh.set_parameters({"policy": {"q_table": np.zeros((3, 3))}}, exact_match=False)
    with pytest.raises(ValueError, match="'q_table' and 'visits'"):
        fresh.set_parameters({"policy": {"q_table": np.zeros((16, 4))}})
    with pytest.raises(ValueError, match="parameters must be"):
        fresh.set_parameters({"q_net": {}})


def test_policy_save_and_load(tmp_path):
    model = _trained()
    model.policy.save(tmp_path / "policy.zip")
    policy = TabularPolicy.load(tmp_path / "policy.zip")
    np.testing.assert_array_equal(policy.q_table, model.q_table)
    np.testing.assert_array_equal(
        policy.predict(np.arange(16))[0], model.predict(np.arange(16), deterministic=True)[0]
    )
    with pytest.raises(ValueError, match="holds a 'policy', expected a 'model'"):
        TabularQ.load(tmp_path / "policy.zip")
