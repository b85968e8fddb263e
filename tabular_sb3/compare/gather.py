"""Running a spec away from its output folder (:func:`execute_in_scratch`) and writing its files
into the caller's (:func:`store_gathered`), so a cluster backend needs no shared filesystem.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import shutil
import socket
import tempfile
from typing import BinaryIO

from tabular_sb3.common.files import real_folder, write_atomically
from tabular_sb3.compare.config import RunSpec
from tabular_sb3.compare.execute import OnSteps, execute_run, run_folders
from tabular_sb3.compare.results import RESULT_FILE, TRACEBACK_FILE, RunOutcome, relocate_result, write_result
from tabular_sb3.compare.settings import package_versions

__all__ = ["Files", "check_versions", "execute_in_scratch", "store_gathered"]

Files = dict[str, bytes]
"""A run's files: POSIX paths relative to the output folder, to their contents."""


def check_versions(spec: RunSpec) -> None:
    """Refuse to run on a worker whose packages differ from the caller's: a run's key hashes the
    caller's versions, so its result would be stored under a configuration it did not run.

    :param spec: the run, with the caller's :func:`~tabular_sb3.compare.settings.package_versions`
    :raises RuntimeError: naming the packages that differ
    """
    here = package_versions()
    if here != spec.versions:
        differences = ", ".join(
            f"{name} {here.get(name)} (the caller has {spec.versions.get(name)})"
            for name in sorted(set(here) | set(spec.versions))
            if here.get(name) != spec.versions.get(name)
        )
        raise RuntimeError(
            f"the worker on {socket.gethostname()} has {differences}: install the same environment, "
            "tabular-sb3 included, on every node"
        )


def _collect(spec: RunSpec) -> Files:
    root = pathlib.Path(spec.out)
    files: Files = {}
    for folder in (spec.run_dir, spec.tensorboard_dir):
        for path in sorted(folder.rglob("*")):
            # result.json is left out: it names the scratch folder; the caller writes its own.
            if path.is_file() and path != spec.run_dir / RESULT_FILE:
                files[path.relative_to(root).as_posix()] = path.read_bytes()
    return files


def execute_in_scratch(spec: RunSpec, progress: OnSteps | None = None) -> tuple[RunOutcome, Files]:
    """Execute a run in a temporary folder on this machine; return its outcome and files.

    :param spec: the run, with the caller's output folder
    :param progress: passed to :func:`~tabular_sb3.compare.execute.execute_run`
    :return: the outcome (its paths in the scratch folder, which is gone) and the run's files
    :raises RuntimeError: if this machine's packages differ from the caller's (:func:`check_versions`)
    """
    check_versions(spec)
    with tempfile.TemporaryDirectory(prefix="tabular-sb3-run-") as scratch:
        # The key does not depend on the folder, so the run id and its subfolders are the same.
        local = dataclasses.replace(spec, out=scratch)
        outcome = execute_run(local, progress)
        files = _collect(local)
    return outcome, files


def _write_bytes(file: BinaryIO, content: bytes) -> None:
    file.write(content)


def store_gathered(spec: RunSpec, outcome: RunOutcome, files: Files) -> RunOutcome:
    """Write a run's gathered files into ``spec.out``, then its result, as a local run leaves them.

    :param spec: the run, with the caller's output folder
    :param outcome: the outcome :func:`execute_in_scratch` returned
    :param files: the files it returned
    :return: the outcome, with its result and traceback paths in ``spec.out``
    :raises ValueError: if a file would land outside the run's two folders, or a folder on its way
        is a link
    """
    root = pathlib.Path(spec.out)
    # As execute_run does: this attempt's logs and traceback replace an earlier attempt's.
    if spec.tensorboard_dir.is_symlink():  # planted: removed, never followed
        spec.tensorboard_dir.unlink()
    shutil.rmtree(spec.tensorboard_dir, ignore_errors=True)
    (spec.run_dir / TRACEBACK_FILE).unlink(missing_ok=True)
    for name, data in files.items():
        relative = pathlib.PurePosixPath(name)
        path = root / relative
        inside = any(path.is_relative_to(folder) for folder in (spec.run_dir, spec.tensorboard_dir))
        if relative.is_absolute() or ".." in relative.parts or not inside:
            raise ValueError(f"a gathered file of {spec.run_id} lies outside its folders: {name}")
        real_folder(path.parent, root)
        write_atomically(path, functools.partial(_write_bytes, content=data))
    run_folders(spec)
    result = None if outcome.result is None else relocate_result(outcome.result, spec)
    if result is not None:
        # Last, and atomically: a stored result means that the run's files are all in place.
        write_result(spec.run_dir, result)
    traceback_path = None if outcome.traceback_path is None else str(spec.run_dir / TRACEBACK_FILE)
    return RunOutcome(spec, outcome.status, result=result, error=outcome.error, traceback_path=traceback_path)
