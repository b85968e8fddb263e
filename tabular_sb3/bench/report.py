"""The bench's report as Markdown tables, as ``tabular-sb3 bench`` prints them and the docs show them."""

from __future__ import annotations

from typing import Any

from tabular_sb3.bench.breakdown import WHOLE
from tabular_sb3.tabular_q.tabular_q import TabularQ

__all__ = ["format_report"]


def format_report(report: dict[str, Any]) -> str:
    """The report as Markdown tables, as printed by ``tabular-sb3 bench`` and shown in the docs."""
    lines = [
        f"tabular-sb3 bench, {report['date']}, {report['machine']['platform']}, "
        f"{report['machine']['cpus']} CPUs",
        "",
        "| env | bare loop steps/s | TabularQ.learn steps/s | ratio | discretizer / lab rounding "
        "| peak RSS |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for result in report["envs"]:
        discretizer = result["discretizer"]
        cost = (
            f"{discretizer['ours_ns']:.0f} / {discretizer['lab_rounding_ns']:.0f} ns "
            f"= {discretizer['ratio']:.2f}"
            if discretizer
            else "n/a (discrete)"
        )
        if discretizer and "tile_coding_ns" in discretizer:
            cost += f" (preset's tile coding: {discretizer['tile_coding_ns']:.0f} ns)"
        lines.append(
            f"| {_row_label(result)} | {result['bare_steps_per_second']:,.0f} "
            f"| {result['learn_steps_per_second']:,.0f} "
            f"| {result['ratio']:.2f} | {cost} | {result['peak_rss_bytes'] / 2**20:.0f} MiB |"
        )
    lines += _format_family(report["envs"])
    lines += ["", *_format_breakdown(report["envs"])]
    if report.get("vector"):
        lines += ["", *_format_vector(report["vector"])]
    return "\n".join(lines)


def _format_breakdown(results: list[dict[str, Any]]) -> list[str]:
    """The parts of a learn step, their sum, and the whole they account for, one column per row."""
    columns = [{**result["breakdown_us"], **result.get("breakdown_whole_us", {})} for result in results]
    names = [name for name in columns[0] if name != WHOLE]
    for column in columns[1:]:
        names += [name for name in column if name not in names and name != WHOLE]
    lines = [
        "Per-step cost of the learn loop's parts (microseconds; each timed on its own, the env step "
        "inside learn and the whole measured in interleaved chunks):",
        "",
        "| part | " + " | ".join(_row_label(result) for result in results) + " |",
        "|---|" + "---:|" * len(results),
    ]
    for name in names:
        cells = [f"{column[name]:.2f}" if name in column else "" for column in columns]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    sums = [sum(us for name, us in column.items() if name != WHOLE) for column in columns]
    wholes = [column.get(WHOLE, float("nan")) for column in columns]
    shares = [f"{part / whole:.0%}" if whole > 0 else "n/a" for part, whole in zip(sums, wholes, strict=True)]
    per_step = [1e6 / result["bare_steps_per_second"] for result in results]
    lines += [
        "| (sum of the parts) | " + " | ".join(f"{us:.2f}" for us in sums) + " |",
        f"| {WHOLE} | " + " | ".join(f"{us:.2f}" for us in wholes) + " |",
        "| (parts / whole) | " + " | ".join(shares) + " |",
        "| (bare env step, for scale) | " + " | ".join(f"{us:.2f}" for us in per_step) + " |",
    ]
    return lines


def _format_family(results: list[dict[str, Any]]) -> list[str]:
    """Each ``--algos`` row against the TabularQ row benched beside it (same process, chunks
    taking turns), with the bytes of its tables; nothing without such rows."""
    family = [result for result in results if "table_bytes" in result]
    reference = {
        result["name"]: result for result in family if result["algorithm"] == TabularQ.algorithm_name
    }
    lines = []
    for result in family:
        base = reference.get(result["name"])
        if base is None or result is base:
            continue
        lines.append(
            f"| {result['name']} | {_algorithm(result)} | {result['ratio']:.3f} | {base['ratio']:.3f} "
            f"| {result['ratio'] - base['ratio']:+.3f} | {result['table_bytes'] / 2**10:,.1f} KiB "
            f"(TabularQ: {base['table_bytes'] / 2**10:,.1f} KiB) |"
        )
    if not lines:
        return []
    return [
        "",
        "The family against TabularQ, benched together on each env (ratio: learn / bare loop):",
        "",
        "| env | algorithm | ratio | TabularQ's ratio | difference | tables |",
        "|---|---|---:|---:|---:|---:|",
        *lines,
    ]


def _row_label(result: dict[str, Any]) -> str:
    """``MountainCar-v0 (grid)``, or the bare env id for a default preset; then the algorithm, if
    not TabularQ (``Taxi-v4, sarsa``)."""
    preset = result.get("preset", "default")
    label = result["env_id"] if preset == "default" else f"{result['env_id']} ({preset})"
    algorithm = result.get("algorithm", "tabular_q")
    return label if algorithm == "tabular_q" else f"{label}, {_algorithm(result)}"


def _algorithm(result: dict[str, Any]) -> str:
    """The row's algorithm, with its variant's arguments (``dyna_q planning_steps=5``)."""
    arguments = " ".join(f"{key}={value}" for key, value in result.get("arguments", {}).items())
    return f"{result['algorithm']} {arguments}" if arguments else result["algorithm"]


def _format_vector(results: list[dict[str, Any]]) -> list[str]:
    sizes = sorted({result["n_envs"] for result in results})
    code = "compiled kernels (numba)"
    if not all(result.get("kernels") for result in results):
        code = 'numpy code (pip install "tabular-sb3[fast]" to compile it)'
    lines = [
        f"vector path, N={', '.join(str(n) for n in sizes)}, {code} "
        "(steps/s; ratio = TabularQ.learn / bare loop; SB3 callbacks: CheckpointCallback and "
        "StopTrainingOnMaxEpisodes; + infos: and a callback that reads SB3's per-env info dicts):",
        "",
        "| env | clock | bare vector loop | + discretizer | TabularQ.learn | ratio | with SB3 callbacks "
        "| ratio | + infos | ratio | load average (1 min) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for result in results:
        load = result["load_average"]
        for clock, figures in (("wall", result), ("CPU", result["cpu"])):
            rates = " | ".join(
                f"{figures[key]:,.0f}" for key in ("bare_steps_per_second", "discretized_steps_per_second")
            )
            learned = " | ".join(
                f"{figures[f'learn{suffix}_steps_per_second']:,.0f} | {figures[f'ratio{suffix}']:.2f}"
                for suffix in ("", "_callbacks", "_infos")
            )
            lines.append(
                f"| {result['env_id']} | {clock} | {rates} | {learned} "
                f"| {load['before'][0]:.1f} -> {load['after'][0]:.1f} |"
            )
    lines += [
        "",
        "Cost of each part of a vector step (CPU microseconds per step of all envs, each timed on its own):",
        "",
    ]
    names = list(results[0]["breakdown_us"])
    lines.append("| part | " + " | ".join(result["env_id"] for result in results) + " |")
    lines.append("|---|" + "---:|" * len(results))
    for name in names:
        cells = [f"{result['breakdown_us'].get(name, float('nan')):.1f}" for result in results]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    # The default callback reads no locals, so the default loop builds no SB3 info dicts.
    sums = [
        sum(us for name, us in result["breakdown_us"].items() if "info dicts" not in name)
        for result in results
    ]
    measured = [1e6 * result["n_envs"] / result["cpu"]["learn_steps_per_second"] for result in results]
    lines.append("| (sum, default callback) | " + " | ".join(f"{us:.1f}" for us in sums) + " |")
    lines.append("| (TabularQ.learn, per CPU second) | " + " | ".join(f"{us:.1f}" for us in measured) + " |")
    return lines
