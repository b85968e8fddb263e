"""tabular-sb3 compare's progress: the runs report their steps, the local backend's workers send
them to the driver, and the bar shows steps done over steps planned, across runs, with an ETA.

Nothing here depends on how fast the machine is: reports come every so many steps, not seconds.
"""

from __future__ import annotations

import io
import re
from typing import Any

import pytest
from rich.console import Console

from tabular_sb3.compare import CompareConfig, LocalBackend, execute_run, run_compare
from tabular_sb3.compare.execute import PROGRESS_REPORTS
from tabular_sb3.compare.progress import PLAIN_EVERY, StepProgress, format_seconds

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
    console = Console(file=output, width=200, force_terminal=True, color_system=None)
    done = run_compare(config(tmp_path, seeds=1), console=console)
    assert done.exit_code == 0
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", output.getvalue())  # the bar's cursor moves
    bar = [line for line in text.splitlines() if "training" in line][-1]
    assert "━" in bar  # a bar, not a plain line
    assert f"{2 * TIMESTEPS:,}/{2 * TIMESTEPS:,} steps" in bar
    assert "2/2 runs" in bar
    assert "ETA" in bar


def test_off_a_terminal_progress_is_printed_as_lines_from_the_start(tmp_path):
    # A rich bar off a terminal is printed once, at its end: piped through tee, nothing showed.
    output = io.StringIO()
    console = Console(file=output, width=200, force_terminal=False)
    assert run_compare(config(tmp_path, seeds=1), console=console).exit_code == 0
    lines = output.getvalue().splitlines()
    progress = [index for index, line in enumerate(lines) if line.startswith("training: ")]
    done = [index for index, line in enumerate(lines) if line.startswith("done ")]
    assert lines[progress[0]].startswith(f"training: 0/{2 * TIMESTEPS:,} steps (0%), 0/2 runs")
    assert progress[0] < done[0]
    assert len(progress) >= 3  # the first, one after each run's end, the last
    assert lines[progress[-1]].startswith(f"training: {2 * TIMESTEPS:,}/{2 * TIMESTEPS:,} steps (100%)")


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize("jobs", [1, 2])
def test_the_time_left_follows_each_algorithms_own_runs(tmp_path, jobs):
    # Two seeds of TabularQ (fast) and of DQN (slow): steps alone would make DQN's runs look fast.
    specs = config(tmp_path, seeds=2).run_specs()
    clock = FakeClock()
    steps = StepProgress(specs, jobs=jobs, clock=clock)
    by_algo = {algo: [spec.run_id for spec in specs if spec.algo == algo] for algo in ("tabular_q", "dqn")}
    assert steps.seconds_left() is None  # nothing reported yet
    first_q, second_q = by_algo["tabular_q"]
    first_dqn, second_dqn = by_algo["dqn"]
    steps.report(first_q, TIMESTEPS // 4)
    clock.now += 2.0
    steps.report(first_q, TIMESTEPS // 2)
    assert steps.seconds_left() is None  # DQN has no estimate yet
    steps.end(first_q)  # 2 s from its first report
    steps.report(first_dqn, TIMESTEPS // 4)
    clock.now += 10.0
    assert steps.seconds_left() is None  # one report gives no pace: not an ETA of 0
    steps.report(first_dqn, TIMESTEPS // 2)
    # DQN's run: 10 s for a quarter, so 20 s to come and 30 in all; the second TabularQ run 2 s.
    expected = 20.0 + 2.0 + 30.0 if jobs == 1 else max(20.0, 2.0 + 30.0)
    assert steps.seconds_left() == pytest.approx(expected)
    clock.now += 20.0
    steps.end(first_dqn)  # 30 s in all, as estimated: its own time now
    steps.report(second_q, 1)
    clock.now += 1.0
    # The second TabularQ run: one report, so its algorithm's 2 s less its 1 s so far.
    assert steps.seconds_left() == pytest.approx(1.0 + 30.0 if jobs == 1 else 30.0)
    steps.end(second_q)
    steps.end(second_dqn, finished=False)
    assert steps.seconds_left() == 0.0
    assert steps.durations == {"tabular_q": [2.0, 1.0], "dqn": [30.0]}  # the failed run not counted


@pytest.mark.parametrize(
    ("seconds", "text"), [(None, "-:--:--"), (0.4, "0:00:00"), (97.0, "0:01:37"), (3725.6, "1:02:06")]
)
def test_times_are_shown_as_hours_minutes_seconds(seconds, text):
    assert format_seconds(seconds) == text


def test_plain_lines_come_at_most_every_few_seconds(tmp_path):
    from tabular_sb3.compare.progress import _PlainLines

    output = io.StringIO()
    clock = FakeClock()
    steps = StepProgress(config(tmp_path).run_specs(), clock=clock)
    plain = _PlainLines(Console(file=output, force_terminal=False), steps)
    plain.show()
    clock.now += PLAIN_EVERY / 2
    plain.show()
    plain.show(force=True)
    clock.now += PLAIN_EVERY / 2
    plain.show()
    clock.now += PLAIN_EVERY
    plain.show()
    assert len(output.getvalue().splitlines()) == 3


# ------------------------------------------------------------------- the pictures' cost


@pytest.mark.parametrize("eval_freq", [TIMESTEPS // 4, 300])  # the budget a multiple of it, or not
def test_the_pictures_are_drawn_at_the_last_evaluation_and_their_time_is_in_the_summary(tmp_path, eval_freq):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from tabular_sb3.compare.tb_logging import FIGURE_DRAWS

    assert FIGURE_DRAWS == 1
    done = run_compare(config(tmp_path, eval_freq=eval_freq, jobs=1), console=Console(file=io.StringIO()))
    assert done.exit_code == 0
    (run,) = (path for path in (tmp_path / "tb").iterdir() if path.name.startswith("TabularQ"))
    accumulator = EventAccumulator(str(run), size_guidance={"images": 0})
    accumulator.Reload()
    steps = [event.step for event in accumulator.Images("tabular/visits")]
    assert steps == [TIMESTEPS - TIMESTEPS % eval_freq]  # one drawing, at the last evaluation
    summary = (tmp_path / "summary.md").read_text(encoding="utf-8")
    row = next(line for line in summary.splitlines() if line.startswith("| TensorBoard pictures"))
    tabular_cell, dqn_cell = row.split("|")[2:4]
    assert re.fullmatch(r" \d+\.\d+ s ", tabular_cell), row
    assert dqn_cell == " none ", row


@pytest.mark.parametrize("draws", [0, -1, 1.5, True, "5"])
def test_the_pictures_callback_refuses_a_bad_number_of_drawings(draws):
    from tabular_sb3.compare.tb_logging import EvalFigures

    with pytest.raises(ValueError, match="draws must be a positive int"):
        EvalFigures(draws=draws)
