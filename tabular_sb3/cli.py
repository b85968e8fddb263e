"""The ``tabular-sb3`` command line (also ``python -m tabular_sb3``).

Each subcommand is one ``add_<name>_parser(subparsers)`` function, listed in :data:`SUBCOMMANDS`:
it adds its parser and sets ``handler``, a function of the parsed arguments that returns the exit
code. Handlers import their modules when they run, so ``tabular-sb3 --help`` stays fast and a
subcommand's optional dependencies are needed only by that subcommand.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import Any

from tabular_sb3.version import __version__

__all__ = [
    "SUBCOMMANDS",
    "add_bench_parser",
    "add_compare_parser",
    "add_tune_parser",
    "build_parser",
    "compare_config",
    "main",
    "tune_config",
]

Subparsers = Any  # argparse's _SubParsersAction, which it does not export


def compare_config(args: argparse.Namespace) -> Any:
    """The :class:`~tabular_sb3.compare.CompareConfig` of parsed ``compare`` arguments.

    :param args: the parsed arguments
    :raises ValueError: naming the argument at fault
    """
    from tabular_sb3.compare import BACKENDS, CompareConfig
    from tabular_sb3.compare.config import check_env_id, parse_algos, parse_timesteps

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
    except MissingExtraError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: finished runs are kept; run the same command again to go on", file=sys.stderr)
        return 130
    return done.exit_code


def add_compare_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``compare ENV_ID``: TabularQ against DQN, over seeds.

    :param subparsers: the top-level parser's subparsers
    :return: the subcommand's parser
    """
    parser = subparsers.add_parser(
        "compare",
        help="train TabularQ and SB3's DQN side by side over seeds, and report honest statistics",
        description=(
            "Train TabularQ (its preset) and SB3's DQN (rl-zoo's tuned hyperparameters) on ENV_ID over "
            "seeds, evaluate both by one protocol, and write results.csv, summary.json, summary.md, "
            "learning-curve PNGs and TensorBoard logs to --out. Finished runs are kept: running the "
            "same command again runs only what is missing or changed."
        ),
    )
    parser.add_argument("env_id", metavar="ENV_ID", help="a Gymnasium env id, e.g. MountainCar-v0")
    parser.add_argument(
        "--algos", default="tabular_q,dqn", help="comma-separated: tabular_q, dqn (default: both)"
    )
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
        "the same for TabularQ; --quick: 10000)",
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
    parser.set_defaults(handler=_compare, parser=parser)
    return parser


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
            "For each env: the bare VecEnv loop's steps/s, TabularQ.learn's steps/s on the same kind of "
            "VecEnv and their ratio (interleaved 2,000-step chunks, medians), the discretizer's cost per "
            "observation against the course lab's inline rounding, peak memory, and a per-step breakdown."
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
        "CliffWalking-v1 (default: none)",
    )
    parser.add_argument("--json", default="bench.json", help="write the figures here (default bench.json)")
    parser.set_defaults(handler=_bench, parser=parser)
    return parser


def tune_config(args: argparse.Namespace) -> Any:
    """The :class:`~tabular_sb3.tune.TuneConfig` of parsed ``tune`` arguments.

    :param args: the parsed arguments
    :raises ValueError: naming the argument at fault
    """
    from tabular_sb3.compare.config import check_env_id
    from tabular_sb3.tune import TuneConfig

    check_env_id(args.env_id)
    return TuneConfig.create(
        args.env_id,
        trials=args.trials,
        storage=args.storage,
        study_name=args.study_name,
        out=args.out,
        timesteps=args.timesteps,
        eval_freq=args.eval_freq,
        n_eval_episodes=args.n_eval_episodes,
        seed=args.seed,
        sampler=args.sampler,
        pruner=args.pruner,
        startup_trials=args.startup_trials,
    )


def _tune(args: argparse.Namespace) -> int:
    from tabular_sb3.extras import MissingExtraError
    from tabular_sb3.tune import redact_storage, run_tune

    try:
        config = tune_config(args)
    except ValueError as error:
        args.parser.error(str(error))
    storage = redact_storage(config.storage)
    print(f"study {config.study_name!r} in {storage}: {config.trials} trials of {config.env_id}")
    try:
        result = run_tune(config)
    except (MissingExtraError, ValueError) as error:  # no extra; an env it cannot search; another protocol
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "interrupted: finished trials are in the storage; run the command again to go on", file=sys.stderr
        )
        return 130
    if result.report is None:
        print("no trial has finished (all were pruned or failed): nothing to report", file=sys.stderr)
        return 1
    print(_format_best(result.report))
    print(f"wrote {result.path}")
    return 0


def _format_best(report: dict[str, Any]) -> str:
    best, trials = report["best"], report["trials"]
    lines = [
        f"{trials['total']} trials in the study ({trials['complete']} complete, {trials['pruned']} pruned, "
        f"{trials['fail']} failed, {trials['running']} running)",
        f"best trial: #{best['number']}, mean greedy return {best['value']:.4g} at the last evaluation",
        f"  representation: {best['representation']} {best['wrapper'] or ''}".rstrip(),
    ]
    lines += [f"  {name}: {value:.4g}" for name, value in best["tabular_q"].items()]
    return "\n".join(lines)


def add_tune_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``tune ENV_ID``: an Optuna search over TabularQ's representation and hyperparameters.

    :param subparsers: the top-level parser's subparsers
    :return: the subcommand's parser
    """
    parser = subparsers.add_parser(
        "tune",
        help="search TabularQ's representation and hyperparameters with Optuna; workers may share a study",
        description=(
            "Add --n-trials Optuna trials to a study of TabularQ on ENV_ID: each trains one TabularQ, "
            "reports the mean greedy return of every evaluation to the pruner, and scores the last one. The "
            "flags are rl-zoo's (--n-trials, --n-startup-trials, -n/--n-timesteps). The search "
            "covers the grid or tile coding of Box observations, the learning rate, gamma, lambda and the "
            "epsilon schedule. Workers started at once, here or on other machines, share the study in "
            "--storage. The best trial is printed and written as JSON to OUT/STUDY_NAME.best.json."
        ),
    )
    parser.add_argument("env_id", metavar="ENV_ID", help="a Gymnasium env id, e.g. MountainCar-v0")
    # rl-zoo's names first (its train.py has --n-trials, --n-startup-trials, -n/--n-timesteps); the
    # earlier names stay as aliases, so existing scripts keep working.
    parser.add_argument(
        "--n-trials",
        "--trials",
        dest="trials",
        metavar="N",
        type=int,
        default=20,
        help="trials this worker adds to the study (default 20; --trials is an alias)",
    )
    parser.add_argument(
        "--storage",
        default=None,
        help="an Optuna RDB URL (sqlite:///study.db for one machine, postgresql://... for many), or a "
        "journal file path (default: OUT/journal.log)",
    )
    parser.add_argument("--study-name", default=None, help="the study's name (default: tabular_q-ENV_ID)")
    parser.add_argument(
        "-n",
        "--n-timesteps",
        "--timesteps",
        dest="timesteps",
        metavar="N",
        type=int,
        default=50_000,
        help="training steps per trial (default 50000; --timesteps is an alias)",
    )
    parser.add_argument(
        "--eval-freq",
        type=int,
        default=None,
        help="evaluate every N steps (default: a tenth of --n-timesteps)",
    )
    parser.add_argument(
        "--n-eval-episodes", type=int, default=10, help="greedy episodes per evaluation (default 10)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seeds the sampler, and trial N's model with SEED + N (default: an unseeded sampler). Give "
        "each worker of a study its own seed: workers with one seed sample the same points",
    )
    parser.add_argument("--sampler", default="tpe", help="tpe (default) or random")
    parser.add_argument("--pruner", default="median", help="median (default: Optuna's MedianPruner) or none")
    parser.add_argument(
        "--n-startup-trials",
        "--startup-trials",
        dest="startup_trials",
        metavar="N",
        type=int,
        default=5,
        help="trials sampled at random, and never pruned, before TPE and the pruner start (default 5; "
        "--startup-trials is an alias)",
    )
    parser.add_argument(
        "--out", default=None, help="folder of the best-trial JSON (default: runs/tune/ENV_ID)"
    )
    parser.set_defaults(handler=_tune, parser=parser)
    return parser


SUBCOMMANDS: list[Callable[[Subparsers], argparse.ArgumentParser]] = [
    add_compare_parser,
    add_bench_parser,
    add_tune_parser,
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
