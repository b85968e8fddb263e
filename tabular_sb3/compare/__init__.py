"""``tabular-sb3 compare``: TabularQ (or any algorithm of the registry,
:data:`tabular_sb3.algorithms.TABULAR_ALGORITHMS`) against SB3's DQN over seeds, under one
evaluation protocol.

The modules: :mod:`~tabular_sb3.compare.settings` (the algorithms and their hyperparameters),
:mod:`~tabular_sb3.compare.options` (the option checks), :mod:`~tabular_sb3.compare.config` (the
comparison and its run specs), :mod:`~tabular_sb3.compare.execute` (one run),
:mod:`~tabular_sb3.compare.results` (its stored result), :mod:`~tabular_sb3.compare.runner` and
:mod:`~tabular_sb3.compare.ray_backend` (the backends), :mod:`~tabular_sb3.compare.summary`,
:mod:`~tabular_sb3.compare.texts`, :mod:`~tabular_sb3.compare.markdown`,
:mod:`~tabular_sb3.compare.figures` and :mod:`~tabular_sb3.compare.report` (the report), and
:mod:`~tabular_sb3.compare.command` (the command's driver).

Needs the ``compare`` extra (matplotlib, scipy) for the report: ``pip install "tabular-sb3[compare]"``;
``--backend ray`` needs the ``ray`` extra too: ``pip install "tabular-sb3[ray]"``.
"""

from tabular_sb3.compare.command import CompareRun, run_compare
from tabular_sb3.compare.config import QUICK, SOLVED_THRESHOLDS, CompareConfig, RunSpec
from tabular_sb3.compare.execute import execute_run
from tabular_sb3.compare.extras import INSTALL_HINT
from tabular_sb3.compare.options import parse_algos, parse_timesteps
from tabular_sb3.compare.ray_backend import RayBackend  # registers "ray" in BACKENDS; imports no ray
from tabular_sb3.compare.results import RunOutcome
from tabular_sb3.compare.runner import BACKENDS, Backend, LocalBackend
from tabular_sb3.compare.settings import ALGORITHMS, algorithm_label, known_algorithms
from tabular_sb3.extras import MissingExtraError

__all__ = [
    "ALGORITHMS",
    "BACKENDS",
    "INSTALL_HINT",
    "QUICK",
    "SOLVED_THRESHOLDS",
    "Backend",
    "CompareConfig",
    "CompareRun",
    "LocalBackend",
    "MissingExtraError",
    "RayBackend",
    "RunOutcome",
    "RunSpec",
    "algorithm_label",
    "execute_run",
    "known_algorithms",
    "parse_algos",
    "parse_timesteps",
    "run_compare",
]
