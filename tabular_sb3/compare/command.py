"""The compare command from start to end: plan the runs, keep the finished ones, execute the rest
on a backend with a progress display, and rebuild the report from every finished run."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from tabular_sb3.compare.config import CompareConfig, RunSpec
from tabular_sb3.compare.extras import check_extra
from tabular_sb3.compare.markdown import results_table
from tabular_sb3.compare.report import write_report
from tabular_sb3.compare.results import RunOutcome, load_result, read_result, write_result
from tabular_sb3.compare.runner import BACKENDS, Backend
from tabular_sb3.compare.settings import algorithm_label

__all__ = ["CompareRun", "StepProgress", "run_compare"]


@dataclasses.dataclass
class CompareRun:
    """What :func:`run_compare` did.

    :param specs: every run of the configuration
    :param kept: run ids whose results were already stored and were reused
    :param executed: the outcomes of the runs executed now
    :param summary: the report's summary
    """

    specs: list[RunSpec]
    kept: list[str]
    executed: list[RunOutcome]
    summary: dict[str, Any]

    @property
    def failures(self) -> list[RunOutcome]:
        return [outcome for outcome in self.executed if outcome.status != "finished"]

    @property
    def exit_code(self) -> int:
        """0 if every run finished, 1 if some failed."""
        return 1 if self.failures else 0


def _describe(outcome: RunOutcome) -> str:
    name = f"{algorithm_label(outcome.spec.algo)} seed {outcome.spec.seed}"
    if outcome.status != "finished" or outcome.result is None:
        where = escape(str(outcome.traceback_path))
        return f"[red]failed[/] {name}: {escape(str(outcome.error))} (traceback: {where})"
    result = outcome.result
    return (
        f"[green]done[/] {name}: final return {result['final']['mean_reward']:.1f}, "
        f"{result['steps_per_second']:,.0f} steps/s, training {result['train_seconds']:.1f} s "
        f"({result['wall_seconds']:.1f} s with evaluation)"
    )


class StepProgress:
    """The steps done over the steps planned, across runs: what the progress bar shows.

    A run counts its reported steps, at most its budget (DQN may pass it by a rollout), and its
    whole budget once it has ended, finished or failed; reports that come after are ignored.

    :param specs: the runs to execute
    """

    def __init__(self, specs: Sequence[RunSpec]) -> None:
        self.planned = {spec.run_id: spec.timesteps for spec in specs}
        self.steps = dict.fromkeys(self.planned, 0)
        self.ended: set[str] = set()

    @property
    def total(self) -> int:
        return sum(self.planned.values())

    @property
    def completed(self) -> int:
        return sum(self.steps.values())

    def report(self, run_id: str, steps: int) -> None:
        """:param run_id: the run
        :param steps: the steps it has taken so far
        """
        if run_id in self.ended or run_id not in self.planned:
            return
        self.steps[run_id] = max(self.steps[run_id], min(int(steps), self.planned[run_id]))

    def end(self, run_id: str) -> None:
        """:param run_id: a run that finished or failed"""
        self.ended.add(run_id)
        self.steps[run_id] = self.planned[run_id]

    def runs_text(self) -> str:
        return f"{len(self.ended)}/{len(self.planned)} runs"


def _execute(backend: Backend, specs: Sequence[RunSpec], console: Console) -> list[RunOutcome]:
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TextColumn("{task.fields[runs]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    steps = StepProgress(specs)
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("training", total=steps.total, runs=steps.runs_text())

        def show() -> None:
            progress.update(task, completed=steps.completed, runs=steps.runs_text())

        def on_progress(run_id: str, taken: int) -> None:
            steps.report(run_id, taken)
            show()

        def on_outcome(outcome: RunOutcome) -> None:
            # A backend whose workers could not write locally returns the result: store it here.
            if outcome.result is not None and load_result(outcome.spec) is None:
                outcome.spec.run_dir.mkdir(parents=True, exist_ok=True)
                write_result(outcome.spec.run_dir, outcome.result)
            progress.console.print(_describe(outcome), soft_wrap=True)
            steps.end(outcome.spec.run_id)
            show()

        return backend.run(specs, on_outcome, on_progress)


def run_compare(config: CompareConfig, command: str = "", console: Console | None = None) -> CompareRun:
    """Run a comparison and write its report; runs stored with the same key are not run again.

    :param config: the comparison
    :param command: the command line, recorded in the summary
    :param console: where to print (default: stderr)
    :return: what was done; ``exit_code`` says whether some runs failed
    """
    check_extra()
    # Built first, so that a backend's missing extra stops the command before any training.
    backend = BACKENDS[config.backend](config)
    console = console or Console(stderr=True)
    specs = config.run_specs()
    stored = {spec.run_id: read_result(spec) for spec in specs}
    for run_id, (_, problem) in stored.items():
        if problem is not None:
            console.print(
                f"[yellow]{run_id}: its result.json is damaged ({escape(problem)}); the run is done again[/]",
                soft_wrap=True,
            )
    results = {run_id: result for run_id, (result, _) in stored.items() if result is not None}
    todo = [spec for spec in specs if spec.run_id not in results]
    if results:
        console.print(
            f"Keeping {len(results)} finished runs of this configuration (in {config.out / 'runs'})."
        )
    outcomes: list[RunOutcome] = []
    if todo:
        console.print(
            f"Running {len(todo)} runs of {config.env_id}, {min(config.jobs, len(todo))} at a time."
        )
        outcomes = _execute(backend, todo, console)
    results.update({o.spec.run_id: o.result for o in outcomes if o.status == "finished" and o.result})
    failures = [outcome for outcome in outcomes if outcome.status != "finished"]
    summary = write_report(config, specs, results, failures, command)
    if summary["notice"]:
        console.print(f"[bold red]{escape(summary['notice'])}[/]", soft_wrap=True)
    console.print(results_table(summary), markup=False, highlight=False, soft_wrap=True)
    console.print(f"Report: {config.out / 'summary.md'}")
    if failures:
        covered = "the others" if len(results) else "no run: none finished"
        console.print(f"[red]{len(failures)} of {len(specs)} runs failed[/]; the report covers {covered}.")
    return CompareRun(specs, sorted(set(results) - {o.spec.run_id for o in outcomes}), outcomes, summary)
