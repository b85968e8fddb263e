"""``tabular-sb3 tune ENV_ID``: its arguments and its handler."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tabular_sb3.algorithms import TABULAR_ALGORITHMS

Subparsers = Any  # argparse's _SubParsersAction, which it does not export

__all__ = ["add_tune_parser", "tune_config"]


def tune_config(args: argparse.Namespace) -> Any:
    """The :class:`~tabular_sb3.tune.TuneConfig` of parsed ``tune`` arguments.

    :param args: the parsed arguments
    :raises ValueError: naming the argument at fault
    """
    from tabular_sb3.compare.options import check_env_id
    from tabular_sb3.tune import TuneConfig

    env_id = _env_id(args)
    check_env_id(env_id)
    return TuneConfig.create(
        env_id,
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
        algo=args.algo,
        n_jobs=args.n_jobs,
    )


def _env_id(args: argparse.Namespace) -> str:
    """``ENV_ID``, given as the positional or as rl-zoo3's ``--env`` (once, or twice alike)."""
    given = {name for name in (args.env_id, args.env) if name is not None}
    if not given:
        raise ValueError("give the env: tune ENV_ID, or tune --env ENV_ID as in rl-zoo3")
    if len(given) > 1:
        raise ValueError(f"ENV_ID {args.env_id!r} and --env {args.env!r} name two envs: give one")
    return given.pop()


def _tune(args: argparse.Namespace) -> int:
    from tabular_sb3.extras import MissingExtraError
    from tabular_sb3.tune import redact_storage, run_tune

    try:
        config = tune_config(args)
    except ValueError as error:
        args.parser.error(str(error))
    storage = redact_storage(config.storage)
    print(
        f"study {config.study_name!r} in {storage}: "
        f"{config.trials} trials of {config.algo} on {config.env_id}"
    )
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
    lines += [f"  {name}: {value:.4g}" for name, value in best["hyperparameters"].items()]
    return "\n".join(lines)


def add_tune_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``tune ENV_ID``: an Optuna search over a tabular algorithm's representation and hyperparameters.

    :param subparsers: the top-level parser's subparsers
    :return: the subcommand's parser
    """
    parser = subparsers.add_parser(
        "tune",
        help="search a tabular algorithm's representation and hyperparameters with Optuna (TabularQ by "
        "default); workers may share a study",
        description=(
            "Add --n-trials Optuna trials to a study of --algo (TabularQ by default) on ENV_ID: each trains "
            "one model, "
            "reports the mean greedy return of every evaluation to the pruner, and scores the last one. The "
            "flags are rl-zoo3's (--env, --n-trials, --n-startup-trials, -n/--n-timesteps, "
            "--eval-episodes, --n-jobs). The search "
            "covers the grid or tile coding of Box observations, the learning rate, gamma, lambda and the "
            "epsilon schedule. Workers started at once, here or on other machines, share the study in "
            "--storage. The best trial is printed and written as JSON to OUT/STUDY_NAME.best.json."
        ),
    )
    parser.add_argument(
        "env_id", metavar="ENV_ID", nargs="?", default=None, help="a Gymnasium env id, e.g. MountainCar-v0"
    )
    parser.add_argument("--env", default=None, help="ENV_ID as rl-zoo3 spells it (give one of the two)")
    parser.add_argument(
        "--algo",
        default="tabular_q",
        help=f"the algorithm searched, one of {', '.join(TABULAR_ALGORITHMS)} (default: tabular_q)",
    )
    _add_trial_arguments(parser)
    _add_search_arguments(parser)
    parser.set_defaults(handler=_tune, parser=parser)
    return parser


def _add_trial_arguments(parser: argparse.ArgumentParser) -> None:
    """``tune``'s trials, storage and study, and each trial's budget and evaluation."""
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
    parser.add_argument("--study-name", default=None, help="the study's name (default: ALGO-ENV_ID)")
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
        "--n-eval-episodes",
        "--eval-episodes",
        dest="n_eval_episodes",
        metavar="N",
        type=int,
        default=10,
        help="greedy episodes per evaluation (default 10; --eval-episodes is rl-zoo3's name)",
    )
    parser.add_argument(
        "--n-jobs",
        type=int,
        default=1,
        help="trials run at once in this worker, in threads, as rl-zoo3's --n-jobs (default 1); "
        "for speed, start more workers on the same --storage",
    )


def _add_search_arguments(parser: argparse.ArgumentParser) -> None:
    """``tune``'s seed, sampler, pruner and output folder."""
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
