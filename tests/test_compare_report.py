"""The compare report's presentation, from made-up results (nothing is trained): a --quick report
says it is a quick check, intervals are CIs from 5 seeds on and ranges below, an unreached
threshold says how many seeds reached it, and the figures say which band they draw."""

from __future__ import annotations

import math
import pathlib
from typing import Any

import pytest

from tabular_sb3.compare import stats
from tabular_sb3.compare.config import CompareConfig
from tabular_sb3.compare.figures import QUICK_MARK, learning_curve_figure
from tabular_sb3.compare.markdown import render_markdown, results_table
from tabular_sb3.compare.summary import build_summary

THRESHOLD = 100.0
EVAL_STEPS = (1_000, 2_000, 3_000)


def fake_result(spec: Any, returns: tuple[float, ...]) -> dict[str, Any]:
    """A result.json as the runner writes it, with made-up numbers: ``returns`` per evaluation."""
    history = [
        {
            "timestep": step,
            "train_time": 0.1 * step / 1_000,
            "wall_time": 0.2 * step / 1_000,
            "mean_reward": value,
        }
        for step, value in zip(EVAL_STEPS, returns, strict=True)
    ]
    return {
        "run_id": spec.run_id,
        "history": history,
        "final": {"mean_reward": returns[-1], "success_rate": None},
        "steps_per_second": 1_000.0 + spec.seed,
        "train_seconds": 3.0 + spec.seed,
        "wall_seconds": 6.0 + spec.seed,
        "effective_hyperparameters": {},
        "worker": {"load_average": 1.0},
        "started": "2026-01-01T00:00:00+00:00",
        "finished": "2026-01-01T00:01:00+00:00",
    }


def summary_of(tmp_path: pathlib.Path, seeds: int, quick: bool, dqn_returns=None) -> dict[str, Any]:
    """TabularQ reaches the threshold at its second evaluation; DQN, by default, never."""
    config = CompareConfig.create(
        "CartPole-v1",
        seeds=seeds,
        timesteps={"*": 3_000},
        eval_freq=1_000,
        threshold=THRESHOLD,
        out=tmp_path,
        jobs=1,
        quick=quick,
    )
    specs = config.run_specs()
    results = {}
    for spec in specs:
        if spec.algo == "tabular_q":
            returns = (50.0, 120.0 + spec.seed, 150.0 + 2 * spec.seed)
        else:
            returns = dqn_returns(spec.seed) if dqn_returns else (10.0, 20.0 + spec.seed, 30.0 + spec.seed)
        results[spec.run_id] = fake_result(spec, returns)
    return build_summary(config, specs, results, [], "tabular-sb3 compare CartPole-v1")


def table_row(summary: dict[str, Any], starts: str) -> list[str]:
    line = next(line for line in results_table(summary).splitlines() if line.startswith(f"| {starts}"))
    return [cell.strip() for cell in line.strip("|").split("|")]


@pytest.mark.parametrize("seeds", [2, 3, 4])
def test_below_five_seeds_intervals_are_ranges_named_as_such(tmp_path, seeds):
    summary = summary_of(tmp_path, seeds, quick=False)
    final = summary["algorithms"]["tabular_q"]["final_return"]
    values = [150.0 + 2 * seed for seed in range(seeds)]
    assert (final["interval"], final["min"], final["max"]) == ("range", min(values), max(values))
    assert final["ci_low"] is None
    label, cell, *_ = table_row(summary, "Final return")
    assert "95% CI" not in label
    assert cell == f"{final['iqm']:.1f} (range {min(values):.1f} to {max(values):.1f})"
    assert "95% CI" not in results_table(summary)


def test_from_five_seeds_intervals_are_the_bootstrap_cis(tmp_path):
    summary = summary_of(tmp_path, 5, quick=False)
    final = summary["algorithms"]["tabular_q"]["final_return"]
    values = [150.0 + 2 * seed for seed in range(5)]
    assert (final["ci_low"], final["ci_high"]) == stats.bootstrap_interval(values, stats.iqm)
    assert final["interval"] == "95% CI"
    label, cell, *_ = table_row(summary, "Final return")
    assert label == "Final return, IQM [95% CI] (100 episodes)"
    assert cell == f"{final['iqm']:.1f} [{final['ci_low']:.1f}, {final['ci_high']:.1f}]"


def test_with_one_seed_there_is_no_interval(tmp_path):
    summary = summary_of(tmp_path, 1, quick=False)
    final = summary["algorithms"]["tabular_q"]["final_return"]
    assert (final["interval"], final["min"], final["ci_low"]) == (None, None, None)
    assert table_row(summary, "Final return")[1] == f"{final['iqm']:.1f}"


@pytest.mark.parametrize(
    ("seeds", "dqn_returns", "expected"),
    [
        (2, None, "not reached (0 of 2 seeds)"),
        (5, None, "not reached (0 of 5 seeds)"),
        # Seeds 0 and 1 reach it, at 3,000 steps: the median of 5 with three +inf is +inf.
        (
            5,
            lambda seed: (10.0, 20.0, 200.0 if seed < 2 else 30.0),
            "median not reached (2 of 5 seeds reached it)",
        ),
    ],
)
def test_an_unreached_threshold_says_how_many_seeds_reached_it(tmp_path, seeds, dqn_returns, expected):
    summary = summary_of(tmp_path, seeds, quick=False, dqn_returns=dqn_returns)
    dqn = summary["algorithms"]["dqn"]["steps_to_threshold"]
    assert math.isinf(dqn["median"])
    _, tabular, cell, ratio = table_row(summary, "Steps to 100")
    assert cell == expected
    assert "inf" not in tabular
    assert ratio == "n/a"


def test_a_quick_report_says_it_is_a_quick_check_at_the_top(tmp_path):
    summary = summary_of(tmp_path, 2, quick=True)
    assert summary["notice"].startswith(
        "Quick check, not a comparison: --quick trains 3,000 steps over 2 seeds"
    )
    lines = render_markdown(summary).splitlines()
    assert lines[0] == "# TabularQ vs DQN on CartPole-v1: quick check, not a comparison"
    assert lines[2] == f"> **{summary['notice']}**"


def test_a_full_report_has_no_notice(tmp_path):
    summary = summary_of(tmp_path, 5, quick=False)
    assert summary["notice"] is None
    text = render_markdown(summary)
    assert text.splitlines()[0] == "# TabularQ vs DQN on CartPole-v1"
    assert "quick check" not in text.lower()


def histories(seeds: int) -> dict[str, list[list[dict[str, Any]]]]:
    return {
        "TabularQ": [fake_result_history(seed) for seed in range(seeds)],
        "DQN": [fake_result_history(seed) for seed in range(min(seeds, 2))],
    }


def fake_result_history(seed: int) -> list[dict[str, Any]]:
    return [
        {"timestep": step, "train_time": step / 1_000, "mean_reward": float(step // 100 + seed)}
        for step in EVAL_STEPS
    ]


@pytest.mark.parametrize("field", ["timestep", "train_time"])
@pytest.mark.parametrize("quick", [True, False])
def test_figures_name_their_bands_and_mark_a_quick_check(field, quick):
    figure = learning_curve_figure(histories(5), field, "CartPole-v1", THRESHOLD, quick=quick)
    (axes,) = figure.axes
    legend = [text.get_text() for text in axes.get_legend().get_texts()]
    assert legend == ["TabularQ (5 seeds; band: 95% CI)", "DQN (2 seeds; band: range)", "solved (100)"]
    assert "else the seeds' range" in axes.get_title()
    assert figure.get_suptitle() == (QUICK_MARK if quick else "")


def test_a_figure_of_two_seeds_draws_the_range():
    figure = learning_curve_figure(histories(2), "timestep", "CartPole-v1")
    (axes,) = figure.axes
    assert axes.get_title().endswith("band: the seeds' range (lowest to highest): no CI below 5 seeds")
    band = axes.collections[0].get_paths()[0].vertices[:, 1]
    values = [step // 100 + seed for seed in range(2) for step in EVAL_STEPS]
    assert (band.min(), band.max()) == (min(values), max(values))  # the band spans the seeds
