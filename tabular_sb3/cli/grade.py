"""``tabular-sb3 grade SUBMISSION... --env ENV_ID``: its arguments and its handler."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

Subparsers = Any  # argparse's _SubParsersAction, which it does not export

__all__ = ["add_grade_parser"]


def _grade(args: argparse.Namespace) -> int:
    from tabular_sb3.grade import grade

    out = pathlib.Path(args.out) if args.out is not None else pathlib.Path("grades") / args.env_id
    try:
        records = grade(
            args.submissions,
            args.env_id,
            preset=args.preset,
            out=out,
            episodes=args.episodes,
            seed=args.seed,
            pictures=not args.no_pictures,
        )
    except (ValueError, TypeError) as error:
        args.parser.error(str(error))
    refused = sum(not record.graded for record in records)
    print(f"graded {len(records) - refused}, refused {refused}: {out / 'grades.csv'}, {out / 'report.md'}")
    return 0


def add_grade_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``grade SUBMISSION... --env ENV_ID``: grade students' tables against the exact optimum.

    :param subparsers: the top-level parser's subparsers
    :return: the subcommand's parser
    """
    parser = subparsers.add_parser(
        "grade",
        help="grade students' Q-tables and model files: returns, success rate and, where the env "
        "has an exact optimum, the value gap; with pictures",
        description=(
            "Grade each SUBMISSION (a .npy Q-table, a model file saved by any tabular algorithm of "
            "the package, or a folder of them, one level) on ENV_ID: the greedy policy's mean return "
            "and success rate over the same seeded episodes for every submission, and, for envs "
            "with an exact optimum (FrozenLake, Taxi, CliffWalking), its optimal-action rate and "
            "value gap by exact policy evaluation. Writes grades.csv, report.md and a picture per "
            "submission to --out. Broken or hostile files are refused rows, never run; the command "
            "exits 0 whenever it ran."
        ),
    )
    parser.add_argument("submissions", nargs="+", metavar="SUBMISSION", help="a file or a folder of files")
    parser.add_argument("--env", dest="env_id", required=True, metavar="ENV_ID", help="e.g. Taxi-v4")
    parser.add_argument(
        "--preset",
        default=None,
        help="the preset the tables were learned under (default: the env's default), e.g. lab for "
        "the course lab's MountainCar table",
    )
    parser.add_argument("--out", default=None, help="output folder (default: grades/ENV_ID)")
    parser.add_argument(
        "--episodes", type=int, default=100, help="greedy episodes per submission (default 100)"
    )
    parser.add_argument("--seed", type=int, default=0, help="episode i resets with seed S + i (default 0)")
    parser.add_argument("--no-pictures", action="store_true", help="write no pictures (faster)")
    parser.set_defaults(handler=_grade, parser=parser)
    return parser
