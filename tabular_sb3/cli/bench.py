"""``tabular-sb3 bench``: its arguments and its handler."""

from __future__ import annotations

import argparse
from typing import Any

Subparsers = Any  # argparse's _SubParsersAction, which it does not export

__all__ = ["add_bench_parser"]


def _bench(args: argparse.Namespace) -> int:
    from tabular_sb3.bench import algorithm_names, bench_preset, format_report, run_bench

    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            args.parser.error(f"--{name} must be a positive int, got {getattr(args, name)}")
    for name in args.envs.split(","):
        try:
            bench_preset(name)
        except ValueError as error:
            args.parser.error(f"--envs: {error}")
    try:
        algorithms = algorithm_names(args.algos)
    except ValueError as error:
        args.parser.error(f"--algos: {error}")
    report = run_bench(
        tuple(args.envs.split(",")),
        steps=args.steps,
        repeats=args.repeats,
        json_path=args.json,
        algorithms=algorithms,
    )
    print(format_report(report))
    if args.json:
        print(f"\nwrote {args.json}")
    return 0


def add_bench_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``bench``: TabularQ.learn against the bare env loop, measured in one run.

    :param subparsers: the top-level parser's subparsers
    :return: the subcommand's parser
    """
    from tabular_sb3.bench import BENCH_ENVS

    parser = subparsers.add_parser(
        "bench",
        help="measure TabularQ.learn's steps/s against the bare env loop, the discretizer and memory",
        description=(
            "For each env: TabularQ.learn's steps/s, the bare loop's (an identical VecEnv stepped "
            "through learn's actions) and their ratio (interleaved 2,000-step chunks, medians), the "
            "discretizer's cost per observation against the course lab's inline rounding, peak memory, "
            "and a per-step breakdown."
        ),
    )
    parser.add_argument(
        "--envs",
        default=",".join(BENCH_ENVS),
        help="comma-separated ENV_ID or ENV_ID:PRESET names (default: %(default)s)",
    )
    parser.add_argument("--steps", type=int, default=50_000, help="env steps per run (default 50000)")
    parser.add_argument(
        "--repeats", type=int, default=5, help="runs per env, fresh envs and model each (default 5)"
    )
    parser.add_argument(
        "--algos",
        default="",
        help="comma-separated registered algorithms (or 'all') to add rows for, on Taxi-v4 and "
        "CliffWalking-v1, each env's benched together with TabularQ's row (default: none)",
    )
    parser.add_argument("--json", default="bench.json", help="write the figures here (default bench.json)")
    parser.set_defaults(handler=_bench, parser=parser)
    return parser
