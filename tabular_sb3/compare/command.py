"""The compare command from start to end: plan the runs, keep the finished ones, execute the rest
on a backend with a progress display, and rebuild the report from every finished run."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from rich.console import Console
from rich.markup import escape

from tabular_sb3.common.files import real_folder
from tabular_sb3.compare.config import CompareConfig, RunSpec
from tabular_sb3.compare.execute import check_builds, run_folders
from tabular_sb3.compare.extras import check_extra
from tabular_sb3.compare.markdown import results_table
from tabular_sb3.compare.progress import StepProgress, progress_display
from tabular_sb3.compare.report import write_report
from tabular_sb3.compare.results import RunOutcome, load_result, read_result, write_result
from tabular_sb3.compare.runner import BACKENDS, Backend
from tabular_sb3.compare.settings import algorithm_label

__all__ = ["CompareRun", "check_folders", "run_compare"]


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
        where = "" if outcome.traceback_path is None else f" (traceback: {escape(outcome.traceback_path)})"
        return f"[red]failed[/] {name}: {escape(str(outcome.error))}{where}"
    result = outcome.result
    pictures = result.get("figure_seconds") or 0.0
    drawn = f", {pictures:.1f} s of TensorBoard pictures" if pictures else ""
    return (
        f"[green]done[/] {name}: final return {result['final']['mean_reward']:.1f}, "
        f"{result['steps_per_second']:,.0f} steps/s, training {result['train_seconds']:.1f} s "
        f"({result['wall_seconds']:.1f} s with evaluation{drawn})"
    )


def _execute(backend: Backend, specs: Sequence[RunSpec], console: Console, jobs: int) -> list[RunOutcome]:
    steps = StepProgress(specs, jobs)
    with progress_display(console, steps) as show:

        def on_progress(run_id: str, taken: int) -> None:
            steps.report(run_id, taken)
            show()

        def on_outcome(outcome: RunOutcome) -> None:
            # A backend whose workers could not write locally returns the result: store it here.
            if outcome.result is not None and load_result(outcome.spec) is None:
                write_result(run_folders(outcome.spec), outcome.result)
            console.print(_describe(outcome), soft_wrap=True)
            steps.end(outcome.spec.run_id, finished=outcome.status == "finished")
            show(force=True)

        return backend.run(specs, on_outcome, on_progress)


def check_folders(config: CompareConfig, specs: Sequence[RunSpec]) -> None:
    """Refuse, before any work, an output folder holding links where the runs would write (links
    shipped in a cloned repository under ``runs/compare/ENV_ID``, say): they could send the files
    anywhere. Nothing is created here.

    :param config: the comparison
    :param specs: its runs
    :raises ValueError: naming the first folder that is a link, or a file
    """
    real_folder(config.out, create=False)
    for spec in specs:
        for folder in (spec.run_dir, spec.tensorboard_dir):
            real_folder(folder, config.out, create=False)


def run_compare(config: CompareConfig, command: str = "", console: Console | None = None) -> CompareRun:
    """Run a comparison and write its report; runs stored with the same key are not run again.

    :param config: the comparison
    :param command: the command line, recorded in the summary
    :param console: where to print (default: stderr)
    :return: what was done; ``exit_code`` says whether some runs failed
    :raises ValueError: for a link in the output folder (:func:`check_folders`) or an algorithm
        that refuses the env (:func:`~tabular_sb3.compare.execute.check_builds`), before any run
    """
    check_extra()
    # Built first, so that a backend's missing extra stops the command before any training.
    backend = BACKENDS[config.backend](config)
    console = console or Console(stderr=True)
    specs = config.run_specs()
    check_folders(config, specs)
    check_builds(specs)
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
        outcomes = _execute(backend, todo, console, min(config.jobs, len(todo)))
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
