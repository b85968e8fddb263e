"""``tabular-sb3 compare ENV_ID``: its arguments and its handler."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from tabular_sb3.algorithms import TABULAR_ALGORITHMS

Subparsers = Any  # argparse's _SubParsersAction, which it does not export

__all__ = ["add_compare_parser", "compare_config"]


def compare_config(args: argparse.Namespace) -> Any:
    """The :class:`~tabular_sb3.compare.CompareConfig` of parsed ``compare`` arguments.

    :param args: the parsed arguments
    :raises ValueError: naming the argument at fault
    """
    from tabular_sb3.compare import BACKENDS, CompareConfig
    from tabular_sb3.compare.options import check_env_id, parse_algos, parse_timesteps

    check_env_id(args.env_id)
    if args.backend not in BACKENDS:
        raise ValueError(f"--backend: unknown {args.backend!r}; choose from {', '.join(sorted(BACKENDS))}")
    if args.threshold is not None and not math.isfinite(args.threshold):
        raise ValueError(f"--threshold must be finite, got {args.threshold}")
    return CompareConfig.create(
        args.env_id,
        algos=parse_algos(args.algos),
        seeds=args.seeds,
        timesteps=None if args.timesteps is None else parse_timesteps(args.timesteps),
        eval_freq=args.eval_freq,
        n_eval_episodes=args.n_eval_episodes,
        final_eval_episodes=args.final_eval_episodes,
        threshold=args.threshold,
        out=args.out,
        jobs=args.jobs,
        backend=args.backend,
        quick=args.quick,
        address=args.address,
    )


def _compare(args: argparse.Namespace) -> int:
    from tabular_sb3.compare import MissingExtraError, run_compare

    try:
        config = compare_config(args)
    except ValueError as error:
        args.parser.error(str(error))
    try:
        done = run_compare(config, command=args.command_line)
    except (MissingExtraError, ValueError) as error:  # no extra, a link in --out, a refused env
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: finished runs are kept; run the same command again to go on", file=sys.stderr)
        return 130
    return done.exit_code


def add_compare_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``compare ENV_ID``: tabular algorithms (TabularQ by default) against DQN, over seeds.

    :param subparsers: the top-level parser's subparsers
    :return: the subcommand's parser
    """
    parser = subparsers.add_parser(
        "compare",
        help="train TabularQ (or another tabular algorithm) and SB3's DQN side by side over seeds, and "
        "report honest statistics",
        description=(
            "Train TabularQ (its preset; any tabular algorithm of --algos takes the same preset) and "
            "SB3's DQN (rl-zoo's tuned hyperparameters) on ENV_ID over seeds, evaluate all by one "
            "protocol, and write results.csv, summary.json, summary.md, learning-curve PNGs and "
            "TensorBoard logs to --out. Finished runs are kept: running the same command again runs "
            "only what is missing or changed."
        ),
    )
    parser.add_argument("env_id", metavar="ENV_ID", help="a Gymnasium env id, e.g. MountainCar-v0")
    parser.add_argument(
        "--algos",
        default="tabular_q,dqn",
        help=f"comma-separated, from {', '.join((*TABULAR_ALGORITHMS, 'dqn'))} (default: tabular_q,dqn)",
    )
    _add_budget_arguments(parser)
    _add_output_arguments(parser)
    parser.set_defaults(handler=_compare, parser=parser)
    return parser


def _add_budget_arguments(parser: argparse.ArgumentParser) -> None:
    """``compare``'s seeds, budgets, evaluations and threshold."""
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="number of seeds, 0 to N-1 (default 5; --quick: 2). The interquartile mean cuts a "
        "quarter at each end only from 4 seeds on: over 3 seeds it is a plain mean",
    )
    parser.add_argument(
        "--timesteps",
        default=None,
        help="training steps: one number for every algorithm, or per algorithm as "
        "tabular_q=300000,dqn=120000 (default: DQN's rl-zoo budget for the env, 100000 without one, "
        "the same for the tabular algorithms; --quick: 10000)",
    )
    parser.add_argument(
        "--eval-freq", type=int, default=None, help="evaluate every N env steps (default 5000; --quick: 2000)"
    )
    parser.add_argument(
        "--n-eval-episodes", type=int, default=None, help="episodes per evaluation (default 20; --quick: 5)"
    )
    parser.add_argument(
        "--final-eval-episodes",
        type=int,
        default=None,
        help="episodes of the final evaluation (default 100; --quick: 20)",
    )
    parser.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="the mean return that counts as solved (default: MountainCar-v0 -110, CartPole-v1 475, "
        "CartPole-v0 195, Acrobot-v1 -100; none for other envs)",
    )


def _add_output_arguments(parser: argparse.ArgumentParser) -> None:
    """``compare``'s output folder, parallelism, backend and ``--quick``."""
    parser.add_argument("--out", default=None, help="output folder (default: runs/compare/ENV_ID)")
    parser.add_argument("--jobs", type=int, default=None, help="parallel runs (default: the number of cores)")
    parser.add_argument(
        "--backend",
        default="local",
        help="where runs execute: local (the default: a process pool on this machine) or ray (a task "
        "per run on a Ray cluster, from the 'ray' extra); --jobs caps the runs at once on either",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="--backend ray: the cluster to run on, as ray.init takes it (e.g. auto, or HEAD_IP:6379); "
        "without it, a local Ray instance of --jobs CPUs is started and stopped at the end",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a first look in about a minute: 2 seeds, 10000 steps, an evaluation every 2000 steps "
        "of 5 episodes, a final one of 20; options given explicitly win",
    )
