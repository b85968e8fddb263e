"""Model files saved by older versions (``tests/fixtures``) load and predict as they did."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from fixtures.make_fixtures import continued, sha1

from tabular_sb3 import TabularQ

FIXTURES = pathlib.Path(__file__).parent / "fixtures" / "format_1"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_an_older_file_loads_with_its_table_and_counters(name):
    model = TabularQ.load(FIXTURES / f"{name}.zip")
    expected = EXPECTED[name]
    assert sha1(model.q_table) == expected["q_table"]
    assert sha1(model.policy.visits) == expected["visits"]
    assert model.num_timesteps == expected["num_timesteps"]


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_an_older_file_predicts_as_it_did(name):
    model = TabularQ.load(FIXTURES / f"{name}.zip")
    actions, _ = model.predict(np.array(EXPECTED[name]["observations"]), deterministic=True)
    assert actions.tolist() == EXPECTED[name]["actions"]


def test_an_older_file_keeps_its_traces_and_pending_draws():
    assert np.count_nonzero(TabularQ.load(FIXTURES / "tiles_traces.zip")._traces) > 0
    assert len(TabularQ.load(FIXTURES / "three_envs.zip")._pending_draws) > 0


@pytest.mark.parametrize("name", ["grid", "tiles_traces"])
def test_an_older_file_learns_on_as_it_did(name):
    assert sha1(continued(FIXTURES / f"{name}.zip").q_table) == EXPECTED[name]["continued"]
