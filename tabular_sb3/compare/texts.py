"""The words of a comparison's report: its protocol, its statistics, the ``--quick`` notice and the
machine it ran on."""

from __future__ import annotations

import os
import pathlib
import platform
import sys
from importlib import metadata
from typing import Any

import tabular_sb3.compare.stats as stats
from tabular_sb3.compare.config import EVAL_SEED_OFFSET, FINAL_EVAL_SEED_OFFSET, CompareConfig
from tabular_sb3.compare.figures import BAND

__all__ = [
    "QUICK_NOTICE",
    "installed_versions",
    "machine_info",
    "protocol_text",
    "quick_notice",
    "statistics_text",
]

_VERSIONED = ("tabular-sb3", "stable-baselines3", "gymnasium", "torch", "numpy", "scipy", "matplotlib")


def protocol_text(config: CompareConfig) -> str:
    """The one evaluation protocol of every algorithm, in words, for the summary.

    :param config: the comparison
    """
    threshold = (
        "No solved threshold"
        if config.threshold is None
        else (
            f"Solved threshold {config.threshold:g} ({config.threshold_source}): a run reaches it at its "
            "first periodic evaluation with a mean return >= the threshold (the callback's solved_at "
            f"rule), so steps to it are known to within {config.eval_freq} steps"
        )
    )
    return (
        f"Every algorithm is evaluated by one protocol. PeriodicEvalCallback evaluates the greedy "
        f"policy (deterministic=True) every {config.eval_freq} env steps of training, for "
        f"{config.n_eval_episodes} episodes, on an eval env it builds from the env id as the "
        "algorithm's training env was built (a tabular algorithm: its preset's env, discretizer included; "
        "DQN: gym.make). The eval env is seeded with the run's seed + "
        f"{EVAL_SEED_OFFSET} when training starts, so every algorithm of a seed is evaluated from "
        f"the same start states. After training, a final evaluation of {config.final_eval_episodes} "
        "episodes by the same callback and rule (evaluate_once; eval env reseeded with seed + "
        f"{FINAL_EVAL_SEED_OFFSET}) gives the final return. Returns are undiscounted sums of the "
        "eval env's rewards. Training wall-clock is reported excluding evaluation (train_time) and "
        "including it (wall_time), as the callback measures them; steps/s = the steps taken / train "
        "time (DQN collects train_freq steps per rollout, so it may take up to train_freq - 1 steps "
        "more than its budget). "
        "Each run is one process with torch.set_num_threads(1), at most --jobs at once, so timings "
        f"depend on the machine's load. {threshold}."
    )


def statistics_text() -> str:
    """How the numbers over seeds are computed, in words."""
    return (
        "Over seeds: final return, steps/s and training times are given as interquartile means "
        "(IQM: scipy.stats.trim_mean with 25% cut at each end; with fewer than 4 seeds it cuts "
        "nothing and is the plain mean). Steps and training time to the threshold are given as "
        "medians, a seed that never reached the threshold counting as +inf (written null in "
        "summary.json): the median is finite while at least half the seeds reach it, and an "
        "interval bound may be infinite. Intervals are 95% percentile bootstrap intervals over "
        f"seeds (scipy.stats.bootstrap, {stats.N_RESAMPLES} resamples, fixed generator) from "
        f"{stats.MIN_CI_SEEDS} finished seeds on; with 2 to {stats.MIN_CI_SEEDS - 1} seeds a bootstrap "
        "only restates the few values, so the range (lowest to highest seed) is given instead, and "
        "called a range; there is no interval with one seed. Ratios are the first tabular algorithm's "
        "over DQN's numbers (final return: the difference of the IQMs); a ratio is null when either side is "
        f"missing or infinite. Figures: mean over seeds; {BAND}."
    )


QUICK_NOTICE = (
    "Quick check, not a comparison: --quick trains {budget} over {seeds} seeds, a smoke test of the "
    "setup. DQN's rl-zoo schedule, tuned for the zoo's budget (its exploration lasts a fraction of "
    "it), is squeezed into this one, where it may not learn at all{few}. Run the command without "
    "--quick for the comparison."
)


def quick_notice(config: CompareConfig) -> str | None:
    """What heads a ``--quick`` report (None otherwise): that it is a smoke test, and why.

    :param config: the comparison
    """
    if not config.quick:
        return None
    budgets = sorted(set(config.timesteps.values()))
    budget = " / ".join(f"{steps:,}" for steps in budgets) + " steps"
    few = (
        f", and {config.seeds} seeds give ranges, not confidence intervals"
        if config.seeds < stats.MIN_CI_SEEDS
        else ""
    )
    return QUICK_NOTICE.format(budget=budget, seeds=config.seeds, few=few)


def machine_info() -> dict[str, Any]:
    """Platform, CPU model and count, Python, and the load average when the report was written."""
    cpu_model = platform.processor() or None
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu_model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu_model,
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
    }
    if hasattr(os, "getloadavg"):
        info["load_average"] = [round(value, 2) for value in os.getloadavg()]
    return info


def installed_versions() -> dict[str, str | None]:
    """Installed versions of the packages the comparison uses (None: not installed)."""
    versions: dict[str, str | None] = {}
    for name in _VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions
