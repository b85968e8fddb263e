"""``save(exclude=[...])`` as in SB3, the file's ``excluded`` record, and damage it does not cover.

A model is trained with a non-default value in every field, saved with one field excluded, and
loaded: the excluded field takes the preset's value (the file names FrozenLake's preset) or the
constructor's default, and every other field comes back as saved.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np
import pytest
from conftest import frozen_lake
from stable_baselines3 import DQN
from stable_baselines3.common.utils import LinearSchedule

from tabular_sb3 import TabularQ
from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.schedules import schedule_to_json
from tabular_sb3.common.tabular.model_file import EXCLUDABLE, FIELDS, TABLE_FIELDS

SEED = 5
# Non-default hyperparameters (FrozenLake's preset sets learning_rate, gamma, exploration_fraction).
HYPERPARAMETERS = {
    "learning_rate": 0.3,
    "gamma": 0.9,
    "exploration_fraction": 0.5,
    "exploration_initial_eps": 0.9,
    "exploration_final_eps": 0.2,
    "q_init": (0.0, 0.5),
    "trace_lambda": 0.5,
}


def trained() -> TabularQ:
    model = TabularQ("FrozenLake-v1", seed=SEED, stats_window_size=7, **HYPERPARAMETERS).learn(1_003)
    model.learn(500, reset_num_timesteps=False)  # so that _num_timesteps_at_start is not 0
    model.verbose, model.tensorboard_log = 2, "runs"  # set after learning: nothing printed or written
    # As a callback may set it; otherwise it equals the one rebuilt from the exploration arguments.
    model.exploration_schedule = LinearSchedule(0.8, 0.1, 0.4)
    return model


def fresh() -> TabularQ:
    """What the constructor and the preset give: the values an excluded field takes."""
    return TabularQ("FrozenLake-v1")


def value_of(model: TabularQ, field: str) -> Any:
    """The model's value for a saved field, in a comparable form."""
    if field in ("learning_rate", "exploration_schedule"):
        return schedule_to_json(getattr(model, field))
    if field in ("env_spec", "discretizer", "tile_coder"):
        value = getattr(model, field)
        return None if value is None else (value.to_json() if field == "env_spec" else value.config())
    aliases = {
        "rng_state": "_rng",
        "pending_draws": "_pending_draws",
        "traces": "_traces",
        "pending_updates": "_pending_updates",
    }
    value = getattr(model, aliases.get(field, field))
    if field == "rng_state":
        return value.bit_generator.state
    if isinstance(value, np.ndarray):
        return value.tolist()
    if field.startswith("ep_") and value is not None:
        return list(value)
    return value


def default_of(field: str, saved: TabularQ) -> Any:
    """What ``load`` gives a field that the file excluded."""
    if field in HYPERPARAMETERS:
        return value_of(fresh(), field)  # the preset's value, else the constructor's default
    defaults = {
        "exploration_rate": saved.exploration_initial_eps,
        "exploration_schedule": schedule_to_json(
            LinearSchedule(
                saved.exploration_initial_eps, saved.exploration_final_eps, saved.exploration_fraction
            )
        ),
        # A new model's generator: seeded with the file's seed, then drawn from for q_init's range.
        "rng_state": TabularQ(frozen_lake(), seed=SEED, q_init=saved.q_init)._rng.bit_generator.state,
        "_current_progress_remaining": 1.0,
        "_stats_window_size": 100,
        "pending_draws": [],
    }
    # Counters 0, verbose 0; seed, tensorboard_log, the encoders and the buffers None.
    zero = {
        "num_timesteps",
        "_total_timesteps",
        "_num_timesteps_at_start",
        "_episode_num",
        "_n_updates",
        "verbose",
    }
    return defaults.get(field, 0 if field in zero else None)


def members(path: Any) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


# TabularQ has no waiting updates (SARSA's; tests/test_family.py excludes them).
COMPARED = sorted(EXCLUDABLE - {"system_info", "pending_updates"})


@pytest.fixture(scope="module")
def saved() -> TabularQ:
    model = trained()
    assert model._traces is not None
    assert model._pending_draws
    assert model._last_obs is not None
    return model


@pytest.mark.parametrize("field", sorted(EXCLUDABLE))
def test_an_excluded_field_takes_its_default_and_the_rest_round_trips(field, saved, tmp_path):
    saved.save(tmp_path / "model.zip", exclude=[field])
    stored = members(tmp_path / "model.zip")
    data = json.loads(stored["data"])
    assert data["excluded"] == [field]
    assert field not in data
    assert f"{field}.npy" not in stored
    loaded = TabularQ.load(tmp_path / "model.zip")
    for other in COMPARED:
        expected = default_of(other, saved) if other == field else value_of(saved, other)
        assert value_of(loaded, other) == expected, other
    np.testing.assert_array_equal(loaded.q_table, saved.q_table)


def test_every_field_differs_from_its_default(saved):
    # Otherwise the round trip above could not tell an excluded field from a kept one. FrozenLake
    # has no grid or tile coder (MountainCar's presets have one or the other; see below).
    same = [field for field in COMPARED if value_of(saved, field) == default_of(field, saved)]
    assert same == ["discretizer", "tile_coder"]


@pytest.mark.parametrize(("preset", "field"), [("grid", "discretizer"), ("default", "tile_coder")])
def test_an_excluded_encoder_loads_as_none(preset, field, tmp_path):
    model = TabularQ("MountainCar-v0", preset=preset, seed=0)
    assert getattr(model, field) is not None
    model.save(tmp_path / "model.zip", exclude=[field])
    loaded = TabularQ.load(tmp_path / "model.zip")
    assert getattr(loaded, field) is None
    assert loaded.env_spec == model.env_spec


@pytest.mark.parametrize(
    ("alias", "field"), [("_rng", "rng_state"), ("_pending_draws", "pending_draws"), ("_traces", "traces")]
)
def test_an_attribute_name_excludes_its_field(alias, field, saved, tmp_path):
    saved.save(tmp_path / "model.zip", exclude=[alias])
    assert json.loads(members(tmp_path / "model.zip")["data"])["excluded"] == [field]


def test_everything_excludable_at_once_still_loads_the_table(saved, tmp_path):
    saved.save(tmp_path / "model.zip", exclude=sorted(EXCLUDABLE))
    loaded = TabularQ.load(tmp_path / "model.zip")
    np.testing.assert_array_equal(loaded.q_table, saved.q_table)
    np.testing.assert_array_equal(loaded.policy.visits, saved.policy.visits)
    assert loaded.gamma == fresh().gamma
    assert loaded.num_timesteps == 0


def test_sb3s_always_excluded_names_are_ignored_as_in_sb3(saved, tmp_path):
    # SB3 never saves these attributes (or saves the policy's parameters apart), whatever exclude says.
    saved.save(tmp_path / "model.zip", exclude=["policy", "env", "device", "_logger", "replay_buffer"])
    assert json.loads(members(tmp_path / "model.zip")["data"])["excluded"] == []
    np.testing.assert_array_equal(TabularQ.load(tmp_path / "model.zip").q_table, saved.q_table)


def test_include_of_a_name_the_file_cannot_hold_is_refused(saved, tmp_path):
    with pytest.raises(ValueError, match="cannot include 'env': it cannot be stored without pickling"):
        saved.save(tmp_path / "model.zip", include=["env"])
    assert not (tmp_path / "model.zip").exists()


def test_include_takes_a_name_back_out_of_exclude(saved, tmp_path):
    saved.save(tmp_path / "model.zip", exclude=["gamma", "verbose"], include=["gamma"])
    assert json.loads(members(tmp_path / "model.zip")["data"])["excluded"] == ["verbose"]


@pytest.mark.parametrize("field", sorted(TABLE_FIELDS))
def test_a_field_the_table_is_rebuilt_from_cannot_be_excluded(field, saved, tmp_path):
    (tmp_path / "model.zip").write_bytes(b"the previous file")
    with pytest.raises(ValueError, match=r"cannot exclude \[.*: the model's table is rebuilt from"):
        saved.save(tmp_path / "model.zip", exclude=[field, "gamma"])
    assert (tmp_path / "model.zip").read_bytes() == b"the previous file"


@pytest.mark.parametrize(
    ("exclude", "error", "message"),
    [
        ("gamma", TypeError, "exclude must be a list of field names, got str"),
        ([3], TypeError, "exclude must hold field names"),
        (5, TypeError, "exclude must be a list of field names, got int"),
    ],
)
def test_a_bad_exclude_argument_is_refused(exclude, error, message, saved, tmp_path):
    with pytest.raises(error, match=message):
        saved.save(tmp_path / "model.zip", exclude=exclude)
    assert not (tmp_path / "model.zip").exists()


@pytest.mark.parametrize("algo", [DQN, TabularQ])
def test_as_in_sb3_unknown_names_are_ignored_and_an_excluded_gamma_takes_the_default(algo, tmp_path):
    env = "CartPole-v1" if algo is DQN else frozen_lake()
    extra = {"buffer_size": 100, "learning_starts": 0, "device": "cpu"} if algo is DQN else {}
    model = algo("MlpPolicy" if algo is DQN else "TabularPolicy", env, gamma=0.5, **extra)
    model.save(tmp_path / "model.zip", exclude=["gamma", "no_such_attribute"])
    assert algo.load(tmp_path / "model.zip").gamma == 0.99


# ----------------------------------------------------------------- damage the record does not cover
def rewritten(path: Any, edit: Any, drop: tuple[str, ...] = ()) -> Any:
    """The file at ``path`` with its data edited and members dropped (from the zip and the checksums)."""
    stored = members(path)
    data = json.loads(stored["data"])
    edit(data)
    for member in drop:
        del stored[member]
        del data["checksums"][member]
    stored["data"] = json.dumps(data).encode()
    out = path.with_name("damaged.zip")
    with zipfile.ZipFile(out, "w") as archive:
        for name, content in stored.items():
            archive.writestr(name, content)
    return out


@pytest.mark.parametrize("field", sorted(set(FIELDS) | {"algorithm", "excluded"}))
def test_a_missing_field_not_recorded_as_excluded_is_damage(field, saved, tmp_path):
    saved.save(tmp_path / "model.zip")
    path = rewritten(tmp_path / "model.zip", lambda data: data.pop(field))
    with pytest.raises(InvalidModelFile, match=rf"'data' lacks the fields \['{field}'\]"):
        TabularQ.load(path)


@pytest.mark.parametrize("member", ["pending_draws.npy", "traces.npy"])
def test_a_missing_array_not_recorded_as_excluded_is_damage(member, saved, tmp_path):
    saved.save(tmp_path / "model.zip")
    path = rewritten(tmp_path / "model.zip", lambda data: None, drop=(member,))
    with pytest.raises(InvalidModelFile, match=f"the member '{member}' is missing"):
        TabularQ.load(path)


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ("gamma", "'excluded' must be a list of field names"),
        ([1], "'excluded' must be a list of field names"),
        (["seed", "seed"], "names a field twice"),
        (["q_table"], r"'excluded' names \['q_table'\], which every file holds"),
        (["observation_space"], "which every file holds"),
        (["gamma"], r"'excluded' names \['gamma'\], which the file holds too"),
        (["traces"], r"'excluded' names \['traces'\], which the file holds too"),
    ],
)
def test_a_bad_excluded_record_is_refused(record, message, saved, tmp_path):
    saved.save(tmp_path / "model.zip")
    path = rewritten(tmp_path / "model.zip", lambda data: data.__setitem__("excluded", record))
    with pytest.raises(InvalidModelFile, match=message):
        TabularQ.load(path)


def test_a_refused_file_leaves_the_model_it_was_loaded_into_unchanged(saved, tmp_path):
    saved.save(tmp_path / "model.zip")
    path = rewritten(tmp_path / "model.zip", lambda data: data.pop("gamma"))
    model = TabularQ("FrozenLake-v1", seed=0).learn(200)
    before = (model.q_table.copy(), model.policy.visits.copy(), model._rng.bit_generator.state)
    with pytest.raises(InvalidModelFile, match="lacks the fields"):
        model.set_parameters(path)
    np.testing.assert_array_equal(model.q_table, before[0])
    np.testing.assert_array_equal(model.policy.visits, before[1])
    assert model._rng.bit_generator.state == before[2]


def test_an_excluded_preset_value_needs_the_preset(saved, tmp_path):
    saved.save(tmp_path / "model.zip", exclude=["gamma"])

    def rename(data: dict[str, Any]) -> None:
        data["env_spec"]["preset"] = "no_such_preset"

    with pytest.raises(InvalidModelFile, match="env_spec names a preset this version does not have"):
        TabularQ.load(rewritten(tmp_path / "model.zip", rename))


def test_a_file_object_round_trips_with_an_exclusion(saved):
    buffer = io.BytesIO()
    saved.save(buffer, exclude=["ep_info_buffer"])
    buffer.seek(0)
    assert TabularQ.load(buffer).ep_info_buffer is None
