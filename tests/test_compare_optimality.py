"""compare's distance to the exact optimum: measured for tabular runs on envs with P only."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tabular_sb3 import TabularQ
from tabular_sb3.common.optimality import OPTIMALITY_KEYS
from tabular_sb3.compare.optimality import final_figures, markdown_lines, summarize


def test_final_figures_of_a_frozen_lake_run_reach_the_logger() -> None:
    model = TabularQ("FrozenLake-v1", seed=0).learn(2_000)
    figures = final_figures("FrozenLake-v1", model)
    assert figures is not None
    assert set(figures) == set(OPTIMALITY_KEYS)
    assert 0.0 <= figures["eval/optimal_action_rate"] <= 1.0
    assert {key: model.logger.name_to_value[key] for key in OPTIMALITY_KEYS} == figures


class NoTable:
    gamma = 0.99


@pytest.mark.parametrize(
    ("env_id", "model"),
    [
        ("FrozenLake-v1", NoTable()),  # DQN: no table
        ("CartPole-v1", None),  # no P
        ("Taxi-v4", None),  # a table of another env's shape
    ],
)
def test_final_figures_are_none_where_they_cannot_apply(env_id: str, model: Any) -> None:
    if model is None:
        model = TabularQ("FrozenLake-v1", seed=0)
    assert final_figures(env_id, model) is None


def test_the_summary_and_the_report_section() -> None:
    run = {key: 0.5 for key in OPTIMALITY_KEYS}
    runs = [
        {"optimality": run},
        {"optimality": {**run, "eval/value_gap": float("inf")}},
        {"optimality": None},
    ]
    summary = summarize(runs)
    assert summary is not None
    assert summary["n_runs"] == 2
    assert summary["eval/q_error_max"] == {"mean": 0.5, "min": 0.5, "max": 0.5}
    assert summary["eval/value_gap"]["mean"] is None
    assert summarize([{"optimality": None}, {}]) is None
    lines = markdown_lines({"algorithms": {"tabular_q": {"label": "TabularQ", "optimality": summary}}})
    assert lines[0] == "## Distance to the exact optimum"
    assert "| TabularQ | 0.5 (0.5 to 0.5) | 0.5 (0.5 to 0.5) | 50% (50 to 50) | not finite |" in lines
    assert markdown_lines({"algorithms": {"dqn": {"label": "DQN", "optimality": None}}}) == []
    assert np.isfinite(summary["eval/q_error_mean"]["mean"])
