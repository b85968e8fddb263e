"""``--backend ray``: each run is a Ray task whose files come back to the caller (the ``ray``
extra, imported only when the backend is built; ``docs/guide/compare.md`` describes it).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from tabular_sb3.compare.config import CompareConfig, RunSpec
from tabular_sb3.compare.execute import failure_outcome
from tabular_sb3.compare.extras import require
from tabular_sb3.compare.gather import Files, execute_in_scratch, store_gathered
from tabular_sb3.compare.results import RunOutcome
from tabular_sb3.compare.runner import BACKENDS, PROGRESS_POLL_SECONDS, OnOutcome, OnProgress

__all__ = ["LOCAL_OBJECT_STORE_BYTES", "RayBackend", "run_task"]

# A local instance holds the specs and the runs' files only (kilobytes to megabytes each): a
# small object store rather than Ray's default, 30% of the machine's memory.
LOCAL_OBJECT_STORE_BYTES = 256 * 2**20
CANCEL_GRACE_SECONDS = 10.0


def run_task(spec: dict[str, Any], reports: Any = None) -> tuple[RunOutcome, Files]:
    """The Ray task of one run (executed on a worker node).

    :param spec: the run, as :meth:`~tabular_sb3.compare.config.RunSpec.to_json`
    :param reports: a ``ray.util.queue.Queue`` for the run's progress reports, or None
    :return: its outcome and files, from :func:`~tabular_sb3.compare.gather.execute_in_scratch`
    """
    run = RunSpec.from_json(spec)
    if reports is None:
        return execute_in_scratch(run)
    return execute_in_scratch(run, progress=lambda steps: reports.put_nowait((run.run_id, steps)))


class RayBackend:
    """Runs specs as Ray tasks of one CPU each, at most ``jobs`` at once (``--backend ray``).

    :param jobs: the most runs in flight at once; without ``address``, also the local instance's CPUs
    :param address: the cluster to connect to, as :func:`ray.init` takes it (``"auto"``,
        ``"HEAD_IP:6379"``); None starts a local instance for the runs and stops it at the end.
        If this process is already connected (``ray.init`` was called), that connection is used
        and left open.
    :raises MissingExtraError: if ray is not installed
    """

    name = "ray"

    def __init__(self, jobs: int, address: str | None = None) -> None:
        self.ray = require("ray", "ray")
        self.jobs = jobs
        self.address = address

    @classmethod
    def from_config(cls, config: CompareConfig) -> RayBackend:
        """:param config: the comparison: its ``jobs`` and ``address``"""
        return cls(config.jobs, config.address)

    def _connect(self) -> bool:
        """Connect to the cluster, or start a local instance.

        :return: whether this backend started the connection, and so closes it
        """
        if self.ray.is_initialized():
            return False
        if self.address is None:
            # "local" starts a new instance: plain ray.init() would join a cluster that anyone
            # started on this machine with `ray start`.
            self.ray.init(
                address="local",
                num_cpus=self.jobs,
                include_dashboard=False,
                object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                logging_level=logging.WARNING,
            )
        else:
            self.ray.init(address=self.address, logging_level=logging.WARNING)
        return True

    def run(
        self, specs: Sequence[RunSpec], on_outcome: OnOutcome, on_progress: OnProgress | None = None
    ) -> list[RunOutcome]:
        """:param specs: the runs
        :param on_outcome: called with each outcome as its run ends, after its files are stored
        :param on_progress: called with ``(run_id, steps)`` as the tasks report their steps
        :return: the outcomes, in the specs' order
        """
        if not specs:
            return []
        owned = self._connect()
        reports = None
        try:
            if on_progress is not None:
                # An actor that holds no CPU, so that it never takes a run's place.
                reports = require("ray.util.queue", "ray").Queue(actor_options={"num_cpus": 0})
            return self._run(specs, on_outcome, on_progress, reports)
        finally:
            if reports is not None:
                reports.shutdown()
            if owned:
                self.ray.shutdown()

    def _drain(self, reports: Any, on_progress: OnProgress | None) -> None:
        if reports is None or on_progress is None:
            return
        size = reports.qsize()
        for run_id, steps in reports.get_nowait_batch(size) if size else ():
            on_progress(run_id, steps)

    def _run(
        self, specs: Sequence[RunSpec], on_outcome: OnOutcome, on_progress: OnProgress | None, reports: Any
    ) -> list[RunOutcome]:
        # One CPU per run, as a local worker has. No retries: a run that kills its worker is
        # reported as failed, as it is locally, rather than run again behind the caller's back.
        task = self.ray.remote(num_cpus=1, max_retries=0)(run_task)
        waiting = iter(range(len(specs)))
        pending: dict[Any, int] = {}  # ObjectRef -> index of its spec

        def submit() -> None:
            index = next(waiting, None)
            if index is not None:
                pending[task.remote(specs[index].to_json(), reports)] = index

        outcomes: dict[int, RunOutcome] = {}
        try:
            for _ in range(self.jobs):
                submit()
            while pending:
                ready, _ = self.ray.wait(list(pending), num_returns=1, timeout=PROGRESS_POLL_SECONDS)
                self._drain(reports, on_progress)
                if not ready:
                    continue
                (ref,) = ready
                index = pending.pop(ref)
                submit()
                outcomes[index] = self._gather(specs[index], ref)
                on_outcome(outcomes[index])
            # A task's reports are in the queue before its result is: the last ones are read now.
            self._drain(reports, on_progress)
        except BaseException:
            # Ctrl-C: stop the runs under way (they never stored a result); finished ones are stored.
            # Not by force: a task stopped by a KeyboardInterrupt removes its temporary folder, and
            # is given a few seconds to, before an instance of this backend's own is shut down.
            for ref in pending:
                self.ray.cancel(ref, force=False)
            if pending:
                self.ray.wait(list(pending), num_returns=len(pending), timeout=CANCEL_GRACE_SECONDS)
            raise
        return [outcomes[index] for index in range(len(specs))]

    def _gather(self, spec: RunSpec, ref: Any) -> RunOutcome:
        try:
            outcome, files = self.ray.get(ref)
        except Exception as error:
            # The task raised outside execute_run (a worker with other versions: RayTaskError), or
            # its worker or node died (WorkerCrashedError, NodeDiedError, OutOfMemoryError).
            cause = getattr(error, "cause", None)
            if isinstance(cause, Exception):  # a RayTaskError's text holds the worker's traceback
                return failure_outcome(spec, cause, text=str(error))
            return failure_outcome(spec, error)
        return store_gathered(spec, outcome, files)


BACKENDS["ray"] = RayBackend.from_config
