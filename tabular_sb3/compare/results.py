"""A run's stored result: ``result.json`` in the run's folder, written atomically, read back checked."""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

from tabular_sb3.common.files import read_regular_file, write_atomically
from tabular_sb3.compare.config import RunSpec
from tabular_sb3.compare.validate import result_problem

__all__ = [
    "LOG_FILE",
    "MAX_RESULT_BYTES",
    "RESULT_FILE",
    "RESULT_FORMAT",
    "TRACEBACK_FILE",
    "RunOutcome",
    "load_result",
    "read_result",
    "relocate_result",
    "write_result",
]

RESULT_FILE = "result.json"
TRACEBACK_FILE = "traceback.txt"
LOG_FILE = "run.log"
RESULT_FORMAT = 1
# A result holds a few hundred evaluations at most: a file larger than this is not one.
MAX_RESULT_BYTES = 16 * 2**20


@dataclasses.dataclass
class RunOutcome:
    """What became of one run.

    :param spec: the run
    :param status: ``"finished"`` or ``"failed"``
    :param result: the stored result (``result.json``'s content) when finished
    :param error: ``"ErrorType: message"`` when failed
    :param traceback_path: where a failure's traceback was written
    """

    spec: RunSpec
    status: str
    result: dict[str, Any] | None = None
    error: str | None = None
    traceback_path: str | None = None


def write_result(run_dir: pathlib.Path, result: dict[str, Any]) -> pathlib.Path:
    """Write ``result.json`` atomically: a temporary file, then a rename, so that an interrupted
    write never leaves a half result that a later invocation would take as finished.

    :param run_dir: the run's folder
    :param result: the result
    :return: the file's path
    """
    path = run_dir / RESULT_FILE
    text = json.dumps(result, indent=1, allow_nan=False)
    write_atomically(path, lambda file: file.write(text.encode("utf-8")))
    return path


def relocate_result(result: dict[str, Any], spec: RunSpec) -> dict[str, Any]:
    """A result computed under another output folder (a remote worker's scratch folder), with its
    paths moved under ``spec.out``: the result a run in ``spec.out`` itself would have stored.

    :param result: the result, whose ``spec`` differs from ``spec`` by ``out`` only
    :param spec: the run, with the caller's output folder
    :return: a new result
    """
    runs = [pathlib.Path(path).name for path in result["tensorboard"]]
    return {
        **result,
        "spec": spec.to_json(),
        "tensorboard": [str(spec.tensorboard_root / run) for run in runs],
    }


def read_result(spec: RunSpec) -> tuple[dict[str, Any] | None, str | None]:
    """The stored result of a run with exactly this configuration, or why there is none.

    :param spec: the run
    :return: ``(result, None)``; ``(None, None)`` when the run has stored none; ``(None, reason)``
        when its ``result.json`` is damaged (:func:`~tabular_sb3.compare.validate.result_problem`),
        or is no regular file of a sensible size (a FIFO, a device, a folder): never read unbounded
    """
    path = spec.run_dir / RESULT_FILE
    try:
        text = read_regular_file(path, MAX_RESULT_BYTES).decode("utf-8")
    except FileNotFoundError:
        return None, None
    except (OSError, ValueError) as error:  # ValueError: a special file, too large, not UTF-8
        return None, f"it cannot be read: {error}"
    try:
        result = json.loads(text)
    except ValueError as error:
        return None, f"it is not JSON: {error}"
    problem = result_problem(result, spec.key, RESULT_FORMAT)
    return (None, problem) if problem is not None else (result, None)


def load_result(spec: RunSpec) -> dict[str, Any] | None:
    """The stored result of a run with exactly this configuration, or None (none, or damaged).

    :param spec: the run
    """
    return read_result(spec)[0]
