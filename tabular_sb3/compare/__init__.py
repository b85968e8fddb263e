"""``tabular-sb3 compare``: TabularQ against SB3's DQN over seeds, under one evaluation protocol.

Needs the ``compare`` extra (matplotlib, scipy) for the report: ``pip install "tabular-sb3[compare]"``;
``--backend ray`` needs the ``ray`` extra too: ``pip install "tabular-sb3[ray]"``.
"""

from tabular_sb3.compare.command import CompareRun, run_compare
from tabular_sb3.compare.config import (
    ALGORITHMS,
    QUICK,
    SOLVED_THRESHOLDS,
    CompareConfig,
    RunSpec,
    parse_algos,
    parse_timesteps,
)
from tabular_sb3.compare.extras import INSTALL_HINT, MissingExtraError
from tabular_sb3.compare.ray_backend import RayBackend  # registers "ray" in BACKENDS; imports no ray
from tabular_sb3.compare.runner import BACKENDS, Backend, LocalBackend, RunOutcome, execute_run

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
    "execute_run",
    "parse_algos",
    "parse_timesteps",
    "run_compare",
]
