"""``summary.md``: the headline and per-seed tables, the protocol, the statistics, the setup."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import tabular_sb3.compare.optimality as optimality
import tabular_sb3.compare.stats as stats

__all__ = ["per_seed_table", "render_markdown", "results_table"]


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


Row = tuple[str, list[str], str]  # a label, one cell per algorithm, the ratio column's cell


def _bracket(entries: list[dict[str, Any]], name: str) -> str:
    return _interval_label([entry[name] for entry in entries])


def _threshold_rows(entries: list[dict[str, Any]], threshold: float, ratios: dict[str, Any]) -> list[Row]:
    return [
        (
            f"Seeds reaching {threshold:g}",
            [
                f"{entry['steps_to_threshold']['reached']} / {entry['steps_to_threshold']['n']}"
                for entry in entries
            ],
            "",
        ),
        (
            f"Steps to {threshold:g}, median{_bracket(entries, 'steps_to_threshold')}",
            [_with_interval(entry["steps_to_threshold"], "median", 0) for entry in entries],
            _times(ratios.get("steps_to_threshold")),
        ),
        (
            f"Training time to {threshold:g}, median{_bracket(entries, 'train_seconds_to_threshold')}",
            [_with_interval(entry["train_seconds_to_threshold"], "median", 1, " s") for entry in entries],
            _times(ratios.get("train_seconds_to_threshold")),
        ),
    ]


def _pictures(metric: dict[str, Any]) -> str:
    """The pictures' seconds, or "none" for an algorithm that draws none (DQN has no table)."""
    if metric["iqm"] is None:
        return "n/a"
    return f"{_number(metric['iqm'])} s" if metric["iqm"] > 0 else "none"


def _training_rows(entries: list[dict[str, Any]], ratios: dict[str, Any]) -> list[Row]:
    return [
        (
            f"Training steps/s, IQM{_bracket(entries, 'steps_per_second')}",
            [_with_interval(entry["steps_per_second"], "iqm", 0) for entry in entries],
            _times(ratios.get("steps_per_second")),
        ),
        (
            "Training time per run, IQM: evaluation excluded / included",
            [
                "n/a"
                if entry["train_seconds"]["iqm"] is None
                else f"{_number(entry['train_seconds']['iqm'])} s / {_number(entry['wall_seconds']['iqm'])} s"
                for entry in entries
            ],
            "",
        ),
        (
            "TensorBoard pictures per run, IQM (after the above)",
            [_pictures(entry["figure_seconds"]) for entry in entries],
            "",
        ),
        ("Timesteps per run", [f"{entry['timesteps']:,}" for entry in entries], ""),
        (
            "Seeds finished",
            [f"{len(entry['finished_seeds'])} / {len(entry['seeds'])}" for entry in entries],
            "",
        ),
    ]


def results_table(summary: dict[str, Any]) -> str:
    """The headline table: one column per algorithm, and the ratios' (e.g. ``TabularQ / DQN``).

    :param summary: :func:`~tabular_sb3.compare.summary.build_summary`'s dict
    """
    entries = list(summary["algorithms"].values())
    ratios = summary["ratios"] or {}
    threshold = summary["protocol"]["threshold"]
    difference = ratios.get("final_return_difference")
    rows: list[Row] = [
        (
            f"Final return, IQM{_bracket(entries, 'final_return')} "
            f"({summary['protocol']['final_eval_episodes']} episodes)",
            [_with_interval(entry["final_return"], "iqm") for entry in entries],
            "n/a" if difference is None else f"{difference:+.1f} (difference)",
        )
    ]
    if threshold is not None:
        rows += _threshold_rows(entries, threshold, ratios)
    rows += _training_rows(entries, ratios)
    header = ["", *[entry["label"] for entry in entries]]
    if not ratios:
        return _markdown_table(header, [[name, *cells] for name, cells, _ in rows])
    tabular = summary["algorithms"].get(ratios.get("algo"), {}).get("label", "TabularQ")
    return _markdown_table(
        [*header, f"{tabular} / DQN"], [[name, *cells, ratio] for name, cells, ratio in rows]
    )


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    return "\n".join(lines)


def per_seed_table(summary: dict[str, Any]) -> str:
    """One row per finished run: the values the statistics are computed from.

    :param summary: :func:`~tabular_sb3.compare.summary.build_summary`'s dict
    """
    threshold = summary["protocol"]["threshold"]
    header = ["Algorithm", "Seed", "Final return", "Final success rate"]
    if threshold is not None:
        header += [f"Steps to {threshold:g}", f"Training time to {threshold:g} (s)"]
    header += ["Steps/s", "Training time (s)", "Wall time (s)", "Pictures (s)"]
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
                _number(entry["figure_seconds"]["per_seed"][key]),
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


def _setup_line(summary: dict[str, Any]) -> str:
    """When the report and its runs were made, on what machine, under what load."""
    machine = summary["machine"]
    return (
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
        + f"; {summary['jobs']} parallel runs ({summary['backend']} backend)."
    )


def render_markdown(summary: dict[str, Any]) -> str:
    """``summary.md``: the tables, the protocol, the statistics, the setup and any failures.

    :param summary: :func:`~tabular_sb3.compare.summary.build_summary`'s dict
    """
    versions = ", ".join(f"{name} {version}" for name, version in summary["versions"].items() if version)
    notice = summary.get("notice")
    lines = [
        f"# {' vs '.join(entry['label'] for entry in summary['algorithms'].values())} on {summary['env_id']}"
        + (": quick check, not a comparison" if notice else ""),
        "",
        *([f"> **{notice}**", ""] if notice else []),
        _setup_line(summary),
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
