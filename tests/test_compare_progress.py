"""tabular-sb3 compare's progress: the runs report their steps, the local backend's workers send
them to the driver, and the bar shows steps done over steps planned, across runs, with an ETA.

Nothing here depends on how fast the machine is: reports come every so many steps, not seconds.
"""

from __future__ import annotations

import io
from typing import Any

import pytest
from rich.console import Console

from tabular_sb3.compare import CompareConfig, LocalBackend, execute_run, run_compare
from tabular_sb3.compare.command import StepProgress
from tabular_sb3.compare.execute import PROGRESS_REPORTS

TIMESTEPS = 1_000
TIMING = {"train_time", "wall_time"}


def config(tmp_path, algos=("tabular_q", "dqn"), seeds=1, **overrides: Any) -> CompareConfig:
    options = {
        "algos": algos,
        "seeds": seeds,
        "timesteps": {"*": TIMESTEPS},
        "eval_freq": 500,
        "n_eval_episodes": 2,
        "final_eval_episodes": 2,
        "out": tmp_path,
        "jobs": 2,
        **overrides,
    }
    return CompareConfig.create("CartPole-v1", **options)


def learned(result: dict[str, Any]) -> dict[str, Any]:
    """What a run learned and measured, its timings aside."""
    history = [{k: v for k, v in record.items() if k not in TIMING} for record in result["history"]]
    return {"history": history, "final": result["final"], "timesteps": result["timesteps"]}


def expected_reports(taken: int) -> list[int]:
    """Every budget / PROGRESS_REPORTS steps, and once more at the end, of a run that took
    ``taken`` steps (DQN's last rollout may pass its budget)."""
    every = TIMESTEPS // PROGRESS_REPORTS
    return [*range(every, taken + 1, every), taken]


# ------------------------------------------------------------------------------- one run


@pytest.mark.parametrize("algo", ["tabular_q", "dqn"])
def test_a_run_reports_its_steps_and_learns_the_same(tmp_path, algo):
    (spec,) = config(tmp_path / "reported", algos=(algo,)).run_specs()
    (quiet,) = config(tmp_path / "quiet", algos=(algo,)).run_specs()
    reports: list[int] = []
    outcome = execute_run(spec, progress=reports.append)
    assert outcome.status == "finished", outcome.error
    assert reports == expected_reports(outcome.result["timesteps"])
    again = execute_run(quiet)
    assert learned(again.result) == learned(outcome.result)


# --------------------------------------------------------------------------- the display


def test_step_progress_counts_steps_up_to_each_budget_and_whole_ended_runs(tmp_path):
    specs = config(tmp_path, seeds=2).run_specs()
    steps = StepProgress(specs)
    assert (steps.total, steps.completed) == (4 * TIMESTEPS, 0)
    first, second, third, _ = (spec.run_id for spec in specs)
    steps.report(first, 300)
    steps.report(first, 200)  # out of order: never backwards
    steps.report(second, 5_000)  # DQN past its budget: counted up to it
    steps.report("unknown", 10)
    assert steps.completed == 300 + TIMESTEPS
    steps.end(third)  # failed early: its budget is no longer to come
    steps.report(third, 10)  # a late report of an ended run
    assert steps.completed == 300 + 2 * TIMESTEPS
    assert steps.runs_text() == "1/4 runs"


def test_the_local_backend_passes_the_workers_reports_on(tmp_path):
    specs = config(tmp_path, seeds=1).run_specs()
    reports: dict[str, list[int]] = {spec.run_id: [] for spec in specs}
    outcomes = LocalBackend(2).run(specs, lambda outcome: None, lambda run, steps: reports[run].append(steps))
    for spec, outcome in zip(specs, outcomes, strict=True):
        assert outcome.status == "finished", outcome.error
        # All of them, in order: the last ones are read after the workers have exited.
        assert reports[spec.run_id] == expected_reports(outcome.result["timesteps"])


def test_without_a_listener_the_local_backend_sends_nothing(tmp_path):
    (spec,) = config(tmp_path, algos=("tabular_q",)).run_specs()
    (outcome,) = LocalBackend(1).run([spec], lambda outcome: None)
    assert outcome.status == "finished", outcome.error


def test_the_bar_shows_steps_done_over_steps_planned_with_an_eta(tmp_path):
    output = io.StringIO()
    console = Console(file=output, width=200, force_terminal=False)
    done = run_compare(config(tmp_path, seeds=1), console=console)
    assert done.exit_code == 0
    text = output.getvalue()
    bar = next(line for line in text.splitlines() if line.startswith("training"))
    assert f"{2 * TIMESTEPS:,}/{2 * TIMESTEPS:,} steps" in bar
    assert "2/2 runs" in bar
    assert "ETA" in bar
