"""Model files saved in format 2 (``tests/fixtures/format_2``) load, predict and learn on as they did."""

from __future__ import annotations

import json
import pathlib
import zipfile

import numpy as np
import pytest
from fixtures.make_fixtures import continued, sha1
from fixtures.make_fixtures_2 import EXCLUDED

from tabular_sb3 import TabularQ
from tabular_sb3.common.presets import get_preset

FIXTURES = pathlib.Path(__file__).parent / "fixtures" / "format_2"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


def stored_data(name: str) -> dict:
    with zipfile.ZipFile(FIXTURES / f"{name}.zip") as archive:
        return json.loads(archive.read("data"))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_format_2_file_records_its_version_algorithm_and_exclusions(name):
    data = stored_data(name)
    assert data["format_version"] == 2
    assert data["algorithm"] == "tabular_q"
    expected = (
        ["ep_info_buffer", "gamma", "num_timesteps", "rng_state", "traces"] if name == "excluded" else []
    )
    assert data["excluded"] == expected


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_format_2_file_loads_with_its_table_and_counters(name):
    model = TabularQ.load(FIXTURES / f"{name}.zip")
    expected = EXPECTED[name]
    assert sha1(model.q_table) == expected["q_table"]
    assert sha1(model.policy.visits) == expected["visits"]
    assert model.num_timesteps == expected["num_timesteps"]


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_format_2_file_predicts_as_it_did(name):
    model = TabularQ.load(FIXTURES / f"{name}.zip")
    actions, _ = model.predict(np.array(EXPECTED[name]["observations"]), deterministic=True)
    assert actions.tolist() == EXPECTED[name]["actions"]


def test_a_format_2_file_keeps_its_traces_and_pending_draws():
    assert np.count_nonzero(TabularQ.load(FIXTURES / "tiles_traces.zip")._traces) > 0
    assert len(TabularQ.load(FIXTURES / "three_envs.zip")._pending_draws) > 0


def test_the_excluded_fields_load_as_the_preset_or_the_default():
    model = TabularQ.load(FIXTURES / "excluded.zip")
    assert len(EXCLUDED) == len(stored_data("excluded")["excluded"])
    assert model.gamma == get_preset("FrozenLake-v1").hyperparameters["gamma"]
    assert model.trace_lambda == 0.5  # kept
    assert model.ep_info_buffer is None
    assert model._traces is None
    assert model._rng.bit_generator.state == np.random.default_rng(3).bit_generator.state


@pytest.mark.parametrize("name", ["grid", "tiles_traces"])
def test_a_format_2_file_learns_on_as_it_did(name):
    assert sha1(continued(FIXTURES / f"{name}.zip").q_table) == EXPECTED[name]["continued"]
