"""The ``tabular-sb3`` command line (also ``python -m tabular_sb3``).

Each subcommand is one ``add_<name>_parser(subparsers)`` function, listed in :data:`SUBCOMMANDS`:
it adds its parser and sets ``handler``, a function of the parsed arguments that returns the exit
code. Handlers import their modules when they run, so ``tabular-sb3 --help`` stays fast and a
subcommand's optional dependencies are needed only by that subcommand.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import Any

from tabular_sb3.cli.bench import add_bench_parser
from tabular_sb3.cli.compare import add_compare_parser, compare_config
from tabular_sb3.cli.grade import add_grade_parser
from tabular_sb3.cli.tune import add_tune_parser, tune_config
from tabular_sb3.version import __version__

__all__ = [
    "SUBCOMMANDS",
    "add_bench_parser",
    "add_compare_parser",
    "add_grade_parser",
    "add_tune_parser",
    "build_parser",
    "compare_config",
    "main",
    "tune_config",
]

Subparsers = Any  # argparse's _SubParsersAction, which it does not export


SUBCOMMANDS: list[Callable[[Subparsers], argparse.ArgumentParser]] = [
    add_compare_parser,
    add_bench_parser,
    add_tune_parser,
    add_grade_parser,
]
"""The subcommands' ``add_<name>_parser`` functions, in ``--help``'s order."""


def build_parser() -> argparse.ArgumentParser:
    """The ``tabular-sb3`` parser, with every subcommand of :data:`SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="tabular-sb3", description="Tabular Q-learning for Stable-Baselines3."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: the exit code: 0 on success, 1 if some runs failed, 2 for bad arguments
    """
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(arguments)
    args.command_line = shlex.join(["tabular-sb3", *arguments])
    return int(args.handler(args))
