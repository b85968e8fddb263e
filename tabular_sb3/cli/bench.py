"""``tabular-sb3 bench``: its arguments and its handler."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

Subparsers = Any  # argparse's _SubParsersAction, which it does not export

__all__ = ["add_bench_parser"]


#: The most ``--steps`` and ``--repeats``: far above any useful bench, and a bound a worker can reach
#: (``10**400`` steps would run until killed, and the worker process would outlive the command).
MAX_STEPS = 10**9
MAX_REPEATS = 1_000


def _check_arguments(args: argparse.Namespace) -> tuple[str, ...]:
    """Refuse bad arguments before any work (exit 2); return the registered algorithms asked for."""
    from tabular_sb3.bench import algorithm_names, bench_preset

    parser: argparse.ArgumentParser = args.parser
    for name, most in (("steps", MAX_STEPS), ("repeats", MAX_REPEATS)):
        value = getattr(args, name)
        if not 1 <= value <= most:
            shown = f"{value}" if len(str(value)) < 30 else f"a number of {len(str(value))} digits"
            parser.error(f"--{name} must be a positive int of at most {most:,}, got {shown}")
    for name in args.envs.split(","):
        try:
            bench_preset(name)
        except ValueError as error:
            parser.error(f"--envs: {error}")
    path = pathlib.Path(args.json)
    # Found now, not after the whole run, when the figures would be lost.
    if path.is_dir() and not path.is_symlink():
        parser.error(f"--json {args.json!r} is a folder: give a file path")
    if not path.resolve().parent.is_dir():
        parser.error(f"--json {args.json!r}: its folder {path.parent} does not exist")
    try:
        return algorithm_names(args.algos)
    except ValueError as error:
        parser.error(f"--algos: {error}")


def _bench(args: argparse.Namespace) -> int:
    from tabular_sb3.bench import VECTOR_BENCH_ENVS, format_report, run_bench

    algorithms = _check_arguments(args)
    envs = tuple(args.envs.split(","))
    asked = {name.partition(":")[0] for name in envs}
    report = run_bench(
        envs,
        steps=args.steps,
        repeats=args.repeats,
        json_path=args.json,
        # Only what was asked: the vector path benches the asked envs it covers.
        vector_envs=tuple(env_id for env_id in VECTOR_BENCH_ENVS if env_id in asked),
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
        help="comma-separated ENV_ID or ENV_ID:PRESET names (default: %(default)s); the vector path "
        "benches those of them it covers (CartPole-v1, MountainCar-v0)",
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
