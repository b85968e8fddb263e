"""Reading a submission into a table, or refusing it with a reason.

A submission is a ``.npy`` Q-table or a model file saved by any algorithm of the package. Nothing
in it is unpickled, imported or run, and every read is bounded: the ``.npy`` reader
(:func:`~tabular_sb3.common.archive.read_npy_file`) reads at most the target table's bytes and
refuses any dtype but floats before numpy allocates anything; a model file goes through the
package's pickle-free loader (:func:`~tabular_sb3.algorithms.load_model`). A FIFO or a device is
refused before anything is read from it. Each problem is a :class:`Refused` with the reason the
grades show.
"""

from __future__ import annotations

import pathlib
from collections.abc import Iterable
from typing import Any

import numpy as np

from tabular_sb3.common.archive import NPY_HEADER_SLACK, read_npy_file
from tabular_sb3.common.files import open_regular_file
from tabular_sb3.grade.target import GradingTarget, encoding_of

__all__ = ["Refused", "Submission", "expand_submissions", "read_submission"]

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK"
_INVALID_PREFIX = "not a valid TabularQ model file: "


class Refused(Exception):
    """A submission that is not graded, and why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Submission:
    """A submission's path and the name the grades give it (the path as the caller wrote it).

    :param path: the file
    """

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        self.name = str(path)

    def __repr__(self) -> str:
        return f"Submission({self.name!r})"


def expand_submissions(paths: Iterable[Any]) -> list[Submission]:
    """The submissions of ``paths``, in order: a file as it is, a folder as its entries, sorted by
    name (one level; hidden entries such as ``.DS_Store`` are skipped).

    :param paths: files and folders (str or ``os.PathLike``)
    :raises TypeError: for a path that is neither
    :raises ValueError: when there is no path at all
    """
    found: list[Submission] = []
    for given in paths:
        if not isinstance(given, (str, pathlib.PurePath)) and not hasattr(given, "__fspath__"):
            raise TypeError(f"submissions must be paths (str or os.PathLike), got {type(given).__name__}")
        path = pathlib.Path(given)
        if path.is_dir():
            entries = sorted(entry for entry in path.iterdir() if not entry.name.startswith("."))
            found.extend(Submission(entry) for entry in entries)
        else:
            found.append(Submission(path))
    if not found:
        raise ValueError("submissions: no file to grade (empty list, or only empty folders)")
    return found


def read_submission(submission: Submission, target: GradingTarget) -> tuple[np.ndarray, str]:
    """The submission's table, shaped as the target's, and what it was (``"table"`` or the
    algorithm's name).

    :param submission: the submission
    :param target: what it is graded against
    :raises Refused: for anything that is not a finite table of this env
    """
    kind = _file_kind(submission.path)
    if kind == "npy":
        return _npy_table(submission.path, target), "table"
    return _model_table(submission.path, target)


def _file_kind(path: pathlib.Path) -> str:
    """``"npy"`` or ``"zip"`` from the file's first bytes, read from a regular file only."""
    try:
        with open_regular_file(path) as file:
            start = file.read(len(_NPY_MAGIC))
    except FileNotFoundError:
        raise Refused("no such file") from None
    except IsADirectoryError:
        raise Refused("a folder inside a folder: only one level of a folder is graded") from None
    except (ValueError, OSError) as error:
        raise Refused(_reason(error)) from None
    if not start:
        raise Refused("the file is empty")
    if start.startswith(_NPY_MAGIC):
        return "npy"
    if start.startswith(_ZIP_MAGIC):
        return "zip"
    raise Refused("neither a .npy array nor a model file saved by tabular_sb3 (its first bytes say so)")


def _npy_table(path: pathlib.Path, target: GradingTarget) -> np.ndarray:
    try:
        table = read_npy_file(path, target.max_table_bytes + NPY_HEADER_SLACK)
    except (ValueError, OSError) as error:
        raise Refused(_reason(error)) from None
    return _checked(table, target, "the table")


def _model_table(path: pathlib.Path, target: GradingTarget) -> tuple[np.ndarray, str]:
    from tabular_sb3.algorithms import file_algorithm_name, load_model

    try:
        algorithm = file_algorithm_name(path)
        model = load_model(path)
    except (ValueError, TypeError, OSError) as error:
        raise Refused(_reason(error)) from None
    spec = getattr(model, "env_spec", None)
    if spec is not None and spec.env_id != target.env_id:
        raise Refused(f"a model of {spec.env_id}, not of {target.env_id}")
    if encoding_of(model) != target.encoding():
        raise Refused(
            "a model whose observations become table rows otherwise than under the preset "
            f"{target.preset!r} (another discretizer or tile coder)"
        )
    return _checked(np.asarray(model.q_table), target, "the model's table"), algorithm


def _checked(table: np.ndarray, target: GradingTarget, what: str) -> np.ndarray:
    """The table reshaped to the target's, if its shape is accepted and all its values finite."""
    accepted = target.accepted_shapes
    if table.shape not in accepted:
        shapes = " or ".join(str(shape) for shape in accepted)
        raise Refused(f"{what} has shape {table.shape}; {target.env_id} needs {shapes}")
    if not np.issubdtype(table.dtype, np.floating):
        raise Refused(f"{what} has dtype {table.dtype}, not floating point")
    bad = int(np.count_nonzero(~np.isfinite(table)))
    if bad:
        raise Refused(f"{what} holds {bad} NaN or infinite values")
    return np.asarray(table, dtype=np.float64).reshape(target.table_shape)


def _reason(error: BaseException) -> str:
    """An error's message as a reason, without the model loader's generic prefix."""
    text = str(error).removeprefix(_INVALID_PREFIX)
    return text or type(error).__name__
