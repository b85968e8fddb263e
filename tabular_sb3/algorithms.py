"""The package's tabular algorithms by name, for the command line, compare, tune and the zoo launcher.

Each entry is an SB3 ``BaseAlgorithm`` class sharing TabularQ's constructor, presets, save format and
tools; only its update rule differs. The names are the ones ``--algos`` and ``--algo`` accept.
"""

from __future__ import annotations

import io
import pathlib
from typing import Any

from tabular_sb3.common.archive import InvalidModelFile, read_archive
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.double_q import DoubleQ
from tabular_sb3.dyna_q import DynaQ
from tabular_sb3.expected_sarsa import ExpectedSARSA
from tabular_sb3.n_step_sarsa import NStepSARSA
from tabular_sb3.sarsa import TabularSARSA
from tabular_sb3.tabular_q import TabularQ

TABULAR_ALGORITHMS: dict[str, type[TabularAlgorithm]] = {
    algorithm.algorithm_name: algorithm
    for algorithm in (TabularQ, TabularSARSA, ExpectedSARSA, DoubleQ, NStepSARSA, DynaQ)
}


def get_algorithm(name: str) -> type[TabularAlgorithm]:
    """The algorithm class registered under ``name``.

    :param name: a key of :data:`TABULAR_ALGORITHMS`, e.g. ``"tabular_q"``
    :raises ValueError: for an unknown name, listing the known ones
    """
    if not isinstance(name, str):
        raise TypeError(f"an algorithm name must be a str, got {type(name).__name__}")
    try:
        return TABULAR_ALGORITHMS[name]
    except KeyError:
        known = ", ".join(TABULAR_ALGORITHMS)
        raise ValueError(f"unknown tabular algorithm {name!r}; known: {known}") from None


class _DataRead(Exception):
    """Stops :func:`~tabular_sb3.common.archive.read_archive` once the ``data`` member is checked."""

    def __init__(self, data: dict[str, Any]) -> None:
        super().__init__()
        self.data = data


def file_algorithm_name(path: str | pathlib.Path | io.BufferedIOBase) -> str:
    """The registry name of the algorithm a model file holds, read without reading its arrays.

    :param path: a model file saved by any algorithm of the package
    :raises InvalidModelFile: for a file that is not a valid model file
    """

    def stop(data: dict[str, Any]) -> Any:
        raise _DataRead(data)

    try:
        read_archive(path, "model", stop)
    except _DataRead as read:
        name = "tabular_q" if read.data.get("format_version") == 1 else read.data.get("algorithm")
        if not isinstance(name, str) or name not in TABULAR_ALGORITHMS:
            raise InvalidModelFile(f"'algorithm' names no known algorithm: {name!r}") from None
        return name
    raise InvalidModelFile("the file was read without its data being checked")  # pragma: no cover


def load_model(path: str | pathlib.Path, env: Any = None, **kwargs: Any) -> TabularAlgorithm:
    """Load a model file saved by any algorithm of the package, with the class that saved it.

    :param path: the model file
    :param env: the env to continue on, as in ``load``
    :param kwargs: ``load``'s other arguments
    :return: the model

    >>> import tempfile, pathlib
    >>> from tabular_sb3 import DoubleQ
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "model.zip"
    >>> DoubleQ("FrozenLake-v1", seed=0).save(path)
    >>> type(load_model(path)).__name__
    'DoubleQ'
    """
    return get_algorithm(file_algorithm_name(path)).load(path, env=env, **kwargs)
