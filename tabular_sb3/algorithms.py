"""The package's tabular algorithms by name, for the command line, compare, tune and the zoo launcher.

Each entry is an SB3 ``BaseAlgorithm`` class sharing TabularQ's constructor, presets, save format and
tools; only its update rule differs. The names are the ones ``--algos`` and ``--algo`` accept.
"""

from __future__ import annotations

from tabular_sb3.double_q import DoubleQ
from tabular_sb3.expected_sarsa import ExpectedSARSA
from tabular_sb3.sarsa import TabularSARSA
from tabular_sb3.tabular_q import TabularQ

TABULAR_ALGORITHMS: dict[str, type[TabularQ]] = {
    algorithm.algorithm_name: algorithm for algorithm in (TabularQ, TabularSARSA, ExpectedSARSA, DoubleQ)
}


def get_algorithm(name: str) -> type[TabularQ]:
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
