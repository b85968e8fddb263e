"""Compare's progress: the steps done over the steps planned, the time left, and how they are shown.

On a terminal, a rich progress bar; elsewhere (piped through ``tee``, written to a file, a CI log),
plain lines every :data:`PLAIN_EVERY` seconds, since a bar that is not on a terminal is only
printed once it has finished.

The time left is not the steps left over the steps' recent speed: the algorithms' steps differ in
cost by 20 times and more (a TabularQ step against a DQN step), and a run goes on after its last
step (the final evaluation, the pictures). So each run is timed from its first report to its end;
a run still going has left its steps to go at its own pace since its first report (or, before its
second report, what the ended runs of its algorithm took, less its time so far); a run still to
come takes what the ended runs of its algorithm took (or, before one has ended, what the runs
going are expected to take); and the runs still to come are laid out on the workers in order.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from tabular_sb3.compare.config import RunSpec

__all__ = ["PLAIN_EVERY", "StepProgress", "format_seconds", "progress_display"]

#: Seconds between two plain progress lines (when the output is not a terminal).
PLAIN_EVERY = 10.0


def format_seconds(seconds: float | None) -> str:
    """``H:MM:SS``, or ``-:--:--`` for a time not known yet.

    :param seconds: a duration, or None
    """
    if seconds is None:
        return "-:--:--"
    whole = round(max(0.0, seconds))
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


class StepProgress:
    """The steps done over the steps planned, across runs, and the time the runs have left.

    A run counts its reported steps, at most its budget (DQN may pass it by a rollout), and its
    whole budget once it has ended, finished or failed; reports that come after are ignored.

    :param specs: the runs to execute, in the order the backend starts them
    :param jobs: how many run at a time
    :param clock: seconds, monotonic (a parameter for the tests)
    """

    def __init__(
        self, specs: Sequence[RunSpec], jobs: int = 1, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.planned = {spec.run_id: spec.timesteps for spec in specs}
        self.algo = {spec.run_id: spec.algo for spec in specs}
        self.steps = dict.fromkeys(self.planned, 0)
        self.ended: set[str] = set()
        self.jobs = max(1, jobs)
        self.clock = clock
        self.started = clock()
        # When each run first reported and its steps then, and how long the ended ones took.
        self.first_seen: dict[str, float] = {}
        self.first_steps: dict[str, int] = {}
        self.durations: dict[str, list[float]] = {}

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
        if run_id not in self.first_seen:
            self.first_seen[run_id] = self.clock()
            self.first_steps[run_id] = self.steps[run_id]

    def end(self, run_id: str, finished: bool = True) -> None:
        """:param run_id: a run that finished or failed
        :param finished: False for a failed run, whose time says nothing about the others'
        """
        if run_id not in self.planned or run_id in self.ended:
            return
        self.ended.add(run_id)
        self.steps[run_id] = self.planned[run_id]
        seen = self.first_seen.get(run_id)
        if finished and seen is not None:
            self.durations.setdefault(self.algo[run_id], []).append(self.clock() - seen)

    def runs_text(self) -> str:
        return f"{len(self.ended)}/{len(self.planned)} runs"

    def elapsed(self) -> float:
        """Seconds since the progress began."""
        return self.clock() - self.started

    def _own_remaining(self, run_id: str, now: float) -> float | None:
        """A going run's steps to go at its pace since its first report; None before a second."""
        done = self.steps[run_id] - self.first_steps[run_id]
        spent = now - self.first_seen[run_id]
        if done <= 0 or spent <= 0:
            return None
        return (self.planned[run_id] - self.steps[run_id]) * spent / done

    def _ended_mean(self, algo: str) -> float | None:
        ended = self.durations.get(algo)
        return sum(ended) / len(ended) if ended else None

    def _remaining(self, run_id: str, now: float) -> float | None:
        """The time a going run has left, or None without an estimate."""
        own = self._own_remaining(run_id, now)
        if own is not None:
            return own
        mean = self._ended_mean(self.algo[run_id])
        return None if mean is None else max(0.0, mean - (now - self.first_seen[run_id]))

    def _whole(self, algo: str, now: float, going: list[str]) -> float | None:
        """A whole run of ``algo``: the mean of its ended runs, else the longest expected of its
        going runs, else None."""
        mean = self._ended_mean(algo)
        if mean is not None:
            return mean
        guesses = []
        for run_id in going:
            left = self._own_remaining(run_id, now) if self.algo[run_id] == algo else None
            if left is not None:
                guesses.append(now - self.first_seen[run_id] + left)
        return max(guesses) if guesses else None

    def seconds_left(self) -> float | None:
        """The time until the last run ends, or None while some run has no estimate yet."""
        now = self.clock()
        going = [r for r in self.planned if r in self.first_seen and r not in self.ended]
        waiting = [r for r in self.planned if r not in self.first_seen and r not in self.ended]
        workers: list[float] = []
        for run_id in going:
            left = self._remaining(run_id, now)
            if left is None:
                return None
            workers.append(left)
        workers += [0.0] * max(0, self.jobs - len(workers))
        heapq.heapify(workers)
        for run_id in waiting:
            whole = self._whole(self.algo[run_id], now, going)
            if whole is None:
                return None
            heapq.heappush(workers, heapq.heappop(workers) + whole)
        return max(workers, default=0.0)

    def line(self) -> str:
        """One plain progress line: steps, runs, elapsed time and the time left."""
        share = self.completed / self.total if self.total else 1.0
        return (
            f"training: {self.completed:,}/{self.total:,} steps ({share:.0%}), {self.runs_text()}, "
            f"elapsed {format_seconds(self.elapsed())}, ETA {format_seconds(self.seconds_left())}"
        )


class _PlainLines:
    """Progress as plain lines, at most one every :data:`PLAIN_EVERY` seconds, and the last one."""

    def __init__(self, console: Console, steps: StepProgress) -> None:
        self.console = console
        self.steps = steps
        self.last = -PLAIN_EVERY

    def show(self, force: bool = False) -> None:
        now = self.steps.clock()
        if force or now - self.last >= PLAIN_EVERY:
            self.last = now
            self.console.print(self.steps.line(), markup=False, highlight=False, soft_wrap=True)


@contextmanager
def progress_display(console: Console, steps: StepProgress) -> Iterator[Callable[..., Any]]:
    """Show ``steps`` on ``console`` while the block runs; yields ``show()``, to call on each change.

    On a terminal a bar, refreshed by rich; otherwise plain lines (:class:`_PlainLines`), the
    first at once and the last when the block ends.

    :param console: where to show it
    :param steps: the progress
    """
    if not console.is_terminal:
        plain = _PlainLines(console, steps)
        plain.show(force=True)
        yield plain.show
        plain.show(force=True)
        return
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TextColumn("{task.fields[runs]}"),
        TimeElapsedColumn(),
        TextColumn("ETA {task.fields[eta]}"),
    )
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("training", total=steps.total, runs=steps.runs_text(), eta="-:--:--")

        def show(force: bool = False) -> None:
            eta = format_seconds(steps.seconds_left())
            progress.update(task, completed=steps.completed, runs=steps.runs_text(), eta=eta)

        yield show
        show()
