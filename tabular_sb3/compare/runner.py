"""The backends that execute run specs, each run with :func:`~tabular_sb3.compare.execute.execute_run`.

A backend is
anything that maps it over a list of specs (:class:`Backend`); :class:`LocalBackend` uses a local
process pool. Another backend (a cluster, say) registers itself in :data:`BACKENDS`, as
:mod:`tabular_sb3.compare.ray_backend` does.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

import torch

from tabular_sb3.compare.config import CompareConfig, RunSpec
from tabular_sb3.compare.execute import execute_run, failure_outcome
from tabular_sb3.compare.results import RunOutcome

__all__ = ["BACKENDS", "Backend", "LocalBackend"]

# ------------------------------------------------------------------------------------ backends
OnOutcome = Callable[[RunOutcome], None]
OnProgress = Callable[[str, int], None]
"""``on_progress(run_id, steps)``: a run has taken ``steps`` env steps so far."""
# How often the driver looks at the workers' progress reports while it waits for runs to end.
PROGRESS_POLL_SECONDS = 0.5


class Backend(Protocol):
    """Executes run specs: each with :func:`execute_run`, wherever the backend runs it.

    ``run`` returns one outcome per spec, in the specs' order, and calls ``on_outcome`` as each
    run ends (for the progress display). A failed run is an outcome, never an exception. A backend
    whose workers cannot write to ``spec.out`` brings their files back and stores them
    (:mod:`tabular_sb3.compare.gather`), or returns the results and the caller stores them. A
    backend that can, passes the steps its workers report (:func:`execute_run`'s ``progress``) to
    ``on_progress``, in the caller's process; one that cannot ignores it, and the display then
    moves as runs end.
    """

    def run(
        self, specs: Sequence[RunSpec], on_outcome: OnOutcome, on_progress: OnProgress | None = None
    ) -> list[RunOutcome]:
        """:param specs: the runs
        :param on_outcome: called with each outcome as its run ends
        :param on_progress: called with ``(run_id, steps)`` as the workers report their steps
        :return: the outcomes, in the specs' order
        """
        ...


# A worker's queue for its progress reports, set by its initializer (None: nobody listens).
_PROGRESS_QUEUE: Any = None


def _exit_with_driver(lifeline: Any) -> None:
    """Block on the driver's end of a pipe, which it never writes to; when the driver dies (even
    by SIGKILL), the pipe closes, and the worker exits rather than train on for nobody."""
    with contextlib.suppress(EOFError, OSError):
        lifeline.recv()
    os._exit(1)


def _close(*connections: Any) -> None:
    for connection in connections:
        connection.close()


def _init_worker(progress_queue: Any = None, lifeline: Any = None) -> None:
    global _PROGRESS_QUEUE
    torch.set_num_threads(1)
    # Ctrl-C reaches the whole process group. The driver stops the workers itself: a worker that
    # caught it would only abandon its run and start the next one it already holds.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _PROGRESS_QUEUE = progress_queue
    if lifeline is not None:
        threading.Thread(target=_exit_with_driver, args=(lifeline,), daemon=True).start()


def _execute_in_worker(spec: RunSpec) -> RunOutcome:
    """:func:`execute_run` in a pool worker, its steps sent to the driver's progress queue."""
    reports = _PROGRESS_QUEUE
    if reports is None:
        return execute_run(spec)
    return execute_run(spec, progress=lambda steps: reports.put((spec.run_id, steps)))


def _drain(reports: Any, on_progress: OnProgress | None) -> None:
    """Pass every progress report waiting in the queue on to ``on_progress``."""
    if reports is None or on_progress is None:
        return
    while True:
        try:
            run_id, steps = reports.get_nowait()
        except queue.Empty:
            return
        on_progress(run_id, steps)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    # ProcessPoolExecutor.terminate_workers() exists from Python 3.14 on.
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _context() -> Any:
    # Not fork: torch and a forked parent's threads do not mix. The forkserver imports torch and
    # SB3 once, so each worker starts without importing them again.
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        return context
    return multiprocessing.get_context("spawn")


class LocalBackend:
    """Runs specs in a local process pool of ``jobs`` workers (``--backend local``).

    :param jobs: the number of parallel worker processes
    """

    name = "local"

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs

    @classmethod
    def from_config(cls, config: CompareConfig) -> LocalBackend:
        """:param config: the comparison; its ``jobs`` is the pool's size"""
        return cls(config.jobs)

    def run(
        self, specs: Sequence[RunSpec], on_outcome: OnOutcome, on_progress: OnProgress | None = None
    ) -> list[RunOutcome]:
        """:param specs: the runs
        :param on_outcome: called with each outcome as its run ends
        :param on_progress: called with ``(run_id, steps)`` as the workers report their steps
        :return: the outcomes, in the specs' order
        """
        if not specs:
            return []
        outcomes: dict[int, RunOutcome] = {}
        workers = max(1, min(self.jobs, len(specs)))
        context = _context()
        reports = context.Queue() if on_progress is not None else None
        # The workers hold the reading end; this process holds the only writing end, open until
        # the pool is shut down.
        lifeline, keep_alive = context.Pipe(duplex=False)
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(reports, lifeline),
        )
        try:
            futures = {pool.submit(_execute_in_worker, spec): index for index, spec in enumerate(specs)}
            pending: set[Future[RunOutcome]] = set(futures)
            while pending:
                done, pending = wait(pending, timeout=PROGRESS_POLL_SECONDS, return_when=FIRST_COMPLETED)
                _drain(reports, on_progress)
                for future in sorted(done, key=futures.__getitem__):
                    index = futures[future]
                    outcomes[index] = self._outcome(specs[index], future)
                    on_outcome(outcomes[index])
        except BaseException:
            # Ctrl-C: stop the runs under way (they never wrote a result); finished ones are stored.
            _terminate_workers(pool)
            _close(lifeline, keep_alive)
            raise
        pool.shutdown(wait=True)
        # After the workers exited by themselves: they flushed their last reports first.
        _close(lifeline, keep_alive)
        _drain(reports, on_progress)
        return [outcomes[index] for index in range(len(specs))]

    @staticmethod
    def _outcome(spec: RunSpec, future: Future[RunOutcome]) -> RunOutcome:
        try:
            return future.result()
        except Exception as error:  # the worker process itself died (BrokenProcessPool)
            return failure_outcome(spec, error)


BACKENDS: dict[str, Callable[[CompareConfig], Backend]] = {"local": LocalBackend.from_config}
"""Backend factories by ``--backend`` name; each takes the comparison's
:class:`~tabular_sb3.compare.config.CompareConfig` (``jobs``, ``address``)."""
