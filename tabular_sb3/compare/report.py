"""The comparison's report, rebuilt from the finished runs of the current configuration:
``results.csv``, ``summary.json``, ``summary.md`` and the learning-curve PNGs.
"""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
import pathlib
import platform
import sys
from collections.abc import Mapping, Sequence
from importlib import metadata
from typing import Any

from tabular_sb3.callbacks import RECORD_SCALARS
from tabular_sb3.compare import optimality, stats
from tabular_sb3.compare.config import (
    EVAL_SEED_OFFSET,
    FINAL_EVAL_SEED_OFFSET,
    LABELS,
    CompareConfig,
    RunSpec,
)
from tabular_sb3.compare.figures import BAND, plot_learning_curves
from tabular_sb3.compare.runner import RunOutcome

__all__ = [
    "CSV_FIELDS",
    "QUICK_NOTICE",
    "build_summary",
    "machine_info",
    "protocol_text",
    "quick_notice",
    "render_markdown",
    "write_report",
    "write_results_csv",
]

CSV_FIELDS = ("algo", "seed", *RECORD_SCALARS)
_VERSIONED = ("tabular-sb3", "stable-baselines3", "gymnasium", "torch", "numpy", "scipy", "matplotlib")
Results = Mapping[str, dict[str, Any]]  # run_id -> result.json content


# ------------------------------------------------------------------------------------- texts
def protocol_text(config: CompareConfig) -> str:
    """The one evaluation protocol of both algorithms, in words, for the summary."""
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
        "algorithm's training env was built (TabularQ: its preset's env, discretizer included; "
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
        "called a range; there is no interval with one seed. Ratios are TabularQ / DQN of those "
        "numbers (final return: the difference of the IQMs); a ratio is null when either side is "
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


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages the comparison uses (None: not installed)."""
    versions: dict[str, str | None] = {}
    for name in _VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


# ---------------------------------------------------------------------------------- summary
def _finite(value: Any) -> Any:
    """JSON has no infinity: +inf (not reached) is written as null."""
    if isinstance(value, float) and math.isinf(value):
        return None
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_finite(item) for item in value]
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
        "label": LABELS[algo],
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
    if not {"tabular_q", "dqn"} <= set(algorithms):
        return None
    tq, dqn = algorithms["tabular_q"], algorithms["dqn"]

    def centre(metric: dict[str, Any] | None, key: str) -> float | None:
        return None if metric is None else metric[key]

    tq_final, dqn_final = centre(tq["final_return"], "iqm"), centre(dqn["final_return"], "iqm")
    return {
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
        "versions": package_versions(),
        "jobs": config.jobs,
        "backend": config.backend,
        "quick": config.quick,
        "notice": quick_notice(config),
        "protocol": {
            "text": protocol_text(config),
            "eval_freq": config.eval_freq,
            "n_eval_episodes": config.n_eval_episodes,
            "final_eval_episodes": config.final_eval_episodes,
            "deterministic": True,
            "threshold": config.threshold,
            "threshold_source": config.threshold_source,
        },
        "statistics": {
            "text": statistics_text(),
            "confidence_level": stats.CONFIDENCE_LEVEL,
            "min_seeds_for_ci": stats.MIN_CI_SEEDS,
            "n_resamples": stats.N_RESAMPLES,
            "method": stats.METHOD,
            "null_means": "in steps/seconds to threshold: not reached (+inf)",
        },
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


# ---------------------------------------------------------------------------------- markdown
def _number(value: float | None, digits: int = 1) -> str:
    if value is None:
        return "n/a"
    if math.isinf(value):
        return "∞" if value > 0 else "-∞"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    return f"{value:.{digits}f}"


def _bound(value: float, digits: int) -> str:
    return "not reached" if math.isinf(value) and value > 0 else _number(value, digits)


def _with_interval(metric: dict[str, Any] | None, key: str, digits: int = 1, unit: str = "") -> str:
    """A centre and its interval: ``12.3 [10.1, 14.2]`` for a 95% CI, ``12.3 (range 9.0 to 15.1)``
    for the range of fewer seeds; an unreached median says how many seeds reached the threshold."""
    if metric is None or metric[key] is None:
        return "n/a"
    centre = metric[key]
    if math.isinf(centre):
        reached, n = metric.get("reached"), metric["n"]
        if reached is None:
            return "not reached"
        if reached == 0:
            return f"not reached (0 of {n} seeds)"
        return f"median not reached ({reached} of {n} seeds reached it)"
    text = f"{_number(centre, digits)}{unit}"
    kind = metric.get("interval")
    if kind == stats.CI:
        text += f" [{_bound(metric['ci_low'], digits)}, {_bound(metric['ci_high'], digits)}]"
    elif kind == stats.RANGE:
        text += f" (range {_bound(metric['min'], digits)} to {_bound(metric['max'], digits)})"
    return text


def _interval_label(metrics: Sequence[dict[str, Any] | None]) -> str:
    """The row label's bracket: ``[95% CI]`` when every interval shown is one; a range says so."""
    kinds = {metric.get("interval") for metric in metrics if metric is not None} - {None}
    if kinds == {stats.CI}:
        return " [95% CI]"
    if stats.CI in kinds:
        return f" [95% CI; a range below {stats.MIN_CI_SEEDS} seeds]"
    return ""


def _times(value: float | None, suffix: str = "x") -> str:
    return "n/a" if value is None else f"{value:.3g}{suffix}"


def results_table(summary: dict[str, Any]) -> str:
    """The headline table: one column per algorithm, and TabularQ / DQN."""
    algorithms = summary["algorithms"]
    ratios = summary["ratios"] or {}
    threshold = summary["protocol"]["threshold"]
    with_ratio = bool(summary["ratios"])
    header = ["", *[entry["label"] for entry in algorithms.values()]]
    header += ["TabularQ / DQN"] if with_ratio else []
    rows: list[list[str]] = []

    def row(name: str, cells: list[str], comparison: str = "") -> None:
        rows.append([name, *cells, *([comparison] if with_ratio else [])])

    final_episodes = summary["protocol"]["final_eval_episodes"]
    entries = list(algorithms.values())

    def bracket(name: str) -> str:
        return _interval_label([entry[name] for entry in entries])

    row(
        f"Final return, IQM{bracket('final_return')} ({final_episodes} episodes)",
        [_with_interval(entry["final_return"], "iqm") for entry in entries],
        "n/a"
        if not with_ratio or ratios["final_return_difference"] is None
        else f"{ratios['final_return_difference']:+.1f} (difference)",
    )
    if threshold is not None:
        row(
            f"Seeds reaching {threshold:g}",
            [
                f"{entry['steps_to_threshold']['reached']} / {entry['steps_to_threshold']['n']}"
                for entry in algorithms.values()
            ],
        )
        row(
            f"Steps to {threshold:g}, median{bracket('steps_to_threshold')}",
            [_with_interval(entry["steps_to_threshold"], "median", 0) for entry in algorithms.values()],
            _times(ratios.get("steps_to_threshold")),
        )
        row(
            f"Training time to {threshold:g}, median{bracket('train_seconds_to_threshold')}",
            [
                _with_interval(entry["train_seconds_to_threshold"], "median", 1, " s")
                for entry in algorithms.values()
            ],
            _times(ratios.get("train_seconds_to_threshold")),
        )
    row(
        f"Training steps/s, IQM{bracket('steps_per_second')}",
        [_with_interval(entry["steps_per_second"], "iqm", 0) for entry in algorithms.values()],
        _times(ratios.get("steps_per_second")),
    )
    row(
        "Training time per run, IQM: evaluation excluded / included",
        [
            "n/a"
            if entry["train_seconds"]["iqm"] is None
            else f"{_number(entry['train_seconds']['iqm'])} s / {_number(entry['wall_seconds']['iqm'])} s"
            for entry in algorithms.values()
        ],
    )
    row("Timesteps per run", [f"{entry['timesteps']:,}" for entry in algorithms.values()])
    row(
        "Seeds finished",
        [f"{len(entry['finished_seeds'])} / {len(entry['seeds'])}" for entry in algorithms.values()],
    )
    return _markdown_table(header, rows)


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    return "\n".join(lines)


def per_seed_table(summary: dict[str, Any]) -> str:
    """One row per finished run: the values the statistics are computed from."""
    threshold = summary["protocol"]["threshold"]
    header = ["Algorithm", "Seed", "Final return", "Final success rate"]
    if threshold is not None:
        header += [f"Steps to {threshold:g}", f"Training time to {threshold:g} (s)"]
    header += ["Steps/s", "Training time (s)", "Wall time (s)"]
    rows = []
    for entry in summary["algorithms"].values():
        for seed in entry["finished_seeds"]:
            key = str(seed)
            success = entry["final_success_rate"]["per_seed"][key] if entry["final_success_rate"] else None
            cells = [
                entry["label"],
                key,
                _number(entry["final_return"]["per_seed"][key], 2),
                _number(success, 2),
            ]
            if threshold is not None:
                steps = entry["steps_to_threshold"]["per_seed"][key]
                seconds = entry["train_seconds_to_threshold"]["per_seed"][key]
                cells += [
                    "not reached" if math.isinf(steps) else _number(steps, 0),
                    "not reached" if math.isinf(seconds) else _number(seconds, 1),
                ]
            cells += [
                _number(entry["steps_per_second"]["per_seed"][key], 0),
                _number(entry["train_seconds"]["per_seed"][key]),
                _number(entry["wall_seconds"]["per_seed"][key]),
            ]
            rows.append(cells)
    return _markdown_table(header, rows)


def _hyperparameter_lines(entry: dict[str, Any]) -> list[str]:
    settings = entry["settings"] or {}
    lines = [f"### {entry['label']}", "", f"Source: {settings.get('source')}."]
    if settings.get("description"):
        lines += ["", f"Preset description: {settings['description']}"]
    given = json.dumps(settings.get("hyperparameters", {}), sort_keys=True)
    lines += ["", f"Given: `{given}`" if given != "{}" else "Given: none (the defaults)."]
    if entry["effective_hyperparameters"] is not None:
        effective = json.dumps(entry["effective_hyperparameters"], sort_keys=True)
        lines += ["", f"As the model had them: `{effective}`"]
    return [*lines, ""]


def render_markdown(summary: dict[str, Any]) -> str:
    """``summary.md``: the tables, the protocol, the statistics, the setup and any failures."""
    machine = summary["machine"]
    versions = ", ".join(f"{name} {version}" for name, version in summary["versions"].items() if version)
    notice = summary.get("notice")
    lines = [
        f"# TabularQ vs DQN on {summary['env_id']}" + (": quick check, not a comparison" if notice else ""),
        "",
        *([f"> **{notice}**", ""] if notice else []),
        f"Report written {summary['created']}; "
        + (
            f"runs from {summary['runs_started']} to {summary['runs_finished']}"
            if summary["runs_started"]
            else "no run finished"
        )
        + f". Machine: {machine['platform']}, {machine['cpu']}, "
        f"{machine['cpu_count']} CPUs, Python {machine['python']}"
        + (
            f", 1-minute load average {machine['load_average'][0]} when the report was written"
            if "load_average" in machine
            else ""
        )
        + (
            f" and from {summary['runs_load_average'][0]} to {summary['runs_load_average'][1]} as "
            "the runs ended"
            if summary.get("runs_load_average")
            else ""
        )
        + f"; {summary['jobs']} parallel runs ({summary['backend']} backend).",
        "",
        f"Versions: {versions}.",
        "",
        f"Command: `{summary['command']}`",
        "",
        "## Results",
        "",
        results_table(summary),
        "",
        "## Per seed",
        "",
        per_seed_table(summary),
        "",
        *optimality.markdown_lines(summary),
        "## Evaluation protocol",
        "",
        summary["protocol"]["text"],
        "",
        "## Statistics",
        "",
        summary["statistics"]["text"],
        "",
        "## Hyperparameters",
        "",
    ]
    for entry in summary["algorithms"].values():
        lines += _hyperparameter_lines(entry)
    if summary["failed_runs"]:
        lines += ["## Failed runs", "", "The numbers above cover the finished runs only.", ""]
        lines += [
            f"- {failure['algo']} seed {failure['seed']}: {failure['error']} "
            f"(traceback: {failure['traceback']})"
            for failure in summary["failed_runs"]
        ]
        lines.append("")
    lines += [
        "## Files",
        "",
        "`results.csv` (one row per evaluation), `summary.json`, `learning_curve_timesteps.png`, "
        "`learning_curve_wall_clock.png`, `tb/` (TensorBoard: `tensorboard --logdir tb`), `runs/` (each "
        "run's result.json, evaluations.csv and log).",
        "",
    ]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ writing
def write_results_csv(path: pathlib.Path, specs: Sequence[RunSpec], results: Results) -> int:
    """One row per evaluation point of every finished run.

    :return: the number of rows
    """
    count = 0
    with open(path, "w", newline="", encoding="utf-8") as file:
        writer = csv.DictWriter(file, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        for spec in specs:
            result = results.get(spec.run_id)
            for record in result["history"] if result else ():
                writer.writerow({"algo": spec.algo, "seed": spec.seed, **record})
                count += 1
    return count


def _write_text(path: pathlib.Path, text: str) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, path)


def write_report(
    config: CompareConfig,
    specs: Sequence[RunSpec],
    results: Results,
    failures: Sequence[RunOutcome],
    command: str,
) -> dict[str, Any]:
    """Write ``results.csv``, ``summary.json``, ``summary.md`` and the figures into ``config.out``.

    :return: the summary (as in ``summary.json``, with ``inf`` not yet turned into null)
    """
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    summary = build_summary(config, specs, results, failures, command)
    write_results_csv(out / "results.csv", specs, results)
    _write_text(out / "summary.json", json.dumps(_finite(summary), indent=2, allow_nan=False) + "\n")
    _write_text(out / "summary.md", render_markdown(summary))
    histories = {
        LABELS[algo]: [
            results[spec.run_id]["history"] for spec in specs if spec.algo == algo and spec.run_id in results
        ]
        for algo in config.algos
    }
    plot_learning_curves(histories, out, config.env_id, config.threshold, quick=config.quick)
    return summary
