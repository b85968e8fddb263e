"""The comparison's numbers over seeds, per algorithm, as ``summary.json`` holds them."""

from __future__ import annotations

import datetime
import math
from collections.abc import Mapping, Sequence
from typing import Any

import tabular_sb3.compare.optimality as optimality
import tabular_sb3.compare.stats as stats
from tabular_sb3.compare.config import CompareConfig, RunSpec
from tabular_sb3.compare.results import RunOutcome
from tabular_sb3.compare.settings import DQN, algorithm_label, is_tabular
from tabular_sb3.compare.texts import (
    installed_versions,
    machine_info,
    protocol_text,
    quick_notice,
    statistics_text,
)

__all__ = ["Results", "algorithm_summary", "build_summary", "finite"]

Results = Mapping[str, dict[str, Any]]  # run_id -> result.json content


def finite(value: Any) -> Any:
    """JSON has no infinity: +inf (not reached) is written as null.

    :param value: a summary, or a part of it
    """
    if isinstance(value, float) and math.isinf(value):
        return None
    if isinstance(value, dict):
        return {key: finite(item) for key, item in value.items()}
    if isinstance(value, list):
        return [finite(item) for item in value]
    return value


def _per_seed(seeds: Sequence[int], values: Sequence[float]) -> dict[str, float]:
    return {str(seed): value for seed, value in zip(seeds, values, strict=True)}


def _threshold_metric(seeds: list[int], runs: list[dict[str, Any]], threshold: float, field: str):
    values = [stats.first_reaching(run["history"], threshold, field) for run in runs]
    return {**stats.median_summary(values), "per_seed": _per_seed(seeds, values)}


def _iqm_metric(seeds: list[int], values: list[float]) -> dict[str, Any]:
    return {**stats.iqm_summary(values), "per_seed": _per_seed(seeds, values)}


def algorithm_summary(
    config: CompareConfig, algo: str, specs: Sequence[RunSpec], results: Results
) -> dict[str, Any]:
    """One algorithm's numbers over its finished seeds.

    :param config: the comparison
    :param algo: the algorithm
    :param specs: all run specs of the comparison
    :param results: the finished runs' results, by run id
    """
    own = [spec for spec in specs if spec.algo == algo]
    finished = [spec for spec in own if spec.run_id in results]
    seeds = [spec.seed for spec in finished]
    runs = [results[spec.run_id] for spec in finished]
    summary: dict[str, Any] = {
        "label": algorithm_label(algo),
        "timesteps": config.timesteps[algo],
        "settings": own[0].settings if own else None,
        "effective_hyperparameters": runs[0]["effective_hyperparameters"] if runs else None,
        "seeds": [spec.seed for spec in own],
        "finished_seeds": seeds,
        "failed_seeds": [spec.seed for spec in own if spec.run_id not in results],
        "runs": {str(spec.seed): spec.run_id for spec in finished},
        "final_return": _iqm_metric(seeds, [run["final"]["mean_reward"] for run in runs]),
        "steps_per_second": _iqm_metric(seeds, [run["steps_per_second"] for run in runs]),
        "train_seconds": _iqm_metric(seeds, [run["train_seconds"] for run in runs]),
        "wall_seconds": _iqm_metric(seeds, [run["wall_seconds"] for run in runs]),
        # Drawing TabularQ's table for TensorBoard, outside both (results before it count none).
        "figure_seconds": _iqm_metric(seeds, [run.get("figure_seconds", 0.0) for run in runs]),
        "optimality": optimality.summarize(runs),
    }
    successes = [run["final"]["success_rate"] for run in runs]
    summary["final_success_rate"] = _iqm_metric(seeds, successes) if runs and None not in successes else None
    for name, field in (("steps_to_threshold", "timestep"), ("train_seconds_to_threshold", "train_time")):
        summary[name] = (
            None if config.threshold is None else _threshold_metric(seeds, runs, config.threshold, field)
        )
    return summary


def _ratios(algorithms: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """The first tabular algorithm of ``--algos`` over DQN, or None without both."""
    tabular = next((algo for algo in algorithms if is_tabular(algo)), None)
    if tabular is None or DQN not in algorithms:
        return None
    tq, dqn = algorithms[tabular], algorithms[DQN]

    def centre(metric: dict[str, Any] | None, key: str) -> float | None:
        return None if metric is None else metric[key]

    tq_final, dqn_final = centre(tq["final_return"], "iqm"), centre(dqn["final_return"], "iqm")
    return {
        "algo": tabular,
        "steps_to_threshold": stats.ratio(
            centre(tq["steps_to_threshold"], "median"), centre(dqn["steps_to_threshold"], "median")
        ),
        "train_seconds_to_threshold": stats.ratio(
            centre(tq["train_seconds_to_threshold"], "median"),
            centre(dqn["train_seconds_to_threshold"], "median"),
        ),
        "steps_per_second": stats.ratio(
            centre(tq["steps_per_second"], "iqm"), centre(dqn["steps_per_second"], "iqm")
        ),
        "final_return_difference": (None if tq_final is None or dqn_final is None else tq_final - dqn_final),
    }


def _protocol(config: CompareConfig) -> dict[str, Any]:
    return {
        "text": protocol_text(config),
        "eval_freq": config.eval_freq,
        "n_eval_episodes": config.n_eval_episodes,
        "final_eval_episodes": config.final_eval_episodes,
        "deterministic": True,
        "threshold": config.threshold,
        "threshold_source": config.threshold_source,
    }


def _statistics() -> dict[str, Any]:
    return {
        "text": statistics_text(),
        "confidence_level": stats.CONFIDENCE_LEVEL,
        "min_seeds_for_ci": stats.MIN_CI_SEEDS,
        "n_resamples": stats.N_RESAMPLES,
        "method": stats.METHOD,
        "null_means": "in steps/seconds to threshold: not reached (+inf)",
    }


def build_summary(
    config: CompareConfig,
    specs: Sequence[RunSpec],
    results: Results,
    failures: Sequence[RunOutcome],
    command: str,
) -> dict[str, Any]:
    """Everything ``summary.json`` holds (with ``inf`` still as ``inf``).

    :param config: the comparison
    :param specs: its run specs
    :param results: the finished runs' results, by run id
    :param failures: the runs that failed in this invocation
    :param command: the command line, for the record
    """
    algorithms = {algo: algorithm_summary(config, algo, specs, results) for algo in config.algos}
    loads = [result["worker"].get("load_average") for result in results.values()]
    loads = [load for load in loads if load is not None]
    started = sorted(result["started"] for result in results.values())
    finished = sorted(result["finished"] for result in results.values())
    return {
        "env_id": config.env_id,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "runs_started": started[0] if started else None,
        "runs_finished": finished[-1] if finished else None,
        "command": command,
        "machine": machine_info(),
        "runs_load_average": [round(min(loads), 2), round(max(loads), 2)] if loads else None,
        "versions": installed_versions(),
        "jobs": config.jobs,
        "backend": config.backend,
        "quick": config.quick,
        "notice": quick_notice(config),
        "protocol": _protocol(config),
        "statistics": _statistics(),
        "algorithms": algorithms,
        "ratios": _ratios(algorithms),
        "failed_runs": [
            {
                "algo": outcome.spec.algo,
                "seed": outcome.spec.seed,
                "run_id": outcome.spec.run_id,
                "error": outcome.error,
                "traceback": outcome.traceback_path,
            }
            for outcome in failures
        ],
    }
