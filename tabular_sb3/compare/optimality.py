"""``tabular-sb3 compare``'s distance to the exact optimum, for envs that expose ``P``.

After a tabular run on FrozenLake, Taxi, CliffWalking or any env in Gymnasium's toy-text format,
the final table is measured against Q* (:mod:`tabular_sb3.common.optimum`): the four figures of
:data:`~tabular_sb3.common.optimality.OPTIMALITY_KEYS`, logged to the run's TensorBoard beside
the final evaluation and summarized over seeds in the report. They are computed once, after
training, so that they cost nothing in the runs' timings. DQN has no table: it gets none.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from tabular_sb3.common.optimality import OPTIMALITY_KEYS, optimality_figures
from tabular_sb3.common.optimum import value_iteration

__all__ = ["final_figures", "markdown_lines", "summarize"]

_HEADINGS = ("max abs(Q - Q*)", "mean abs(Q - Q*)", "optimal greedy actions", "value gap to V*")


def final_figures(env_id: str, model: Any) -> dict[str, float] | None:
    """The model's final figures against Q*, also recorded to its logger (None without a table
    or without ``P``, or when the table is not indexed by the env's states).

    :param env_id: the run's env id
    :param model: the trained model
    :return: the figures by key, or None
    """
    if not hasattr(model, "q_table"):
        return None
    env = gym.make(env_id)
    try:
        if getattr(env.unwrapped, "P", None) is None:
            return None
        optimum = value_iteration(env, gamma=model.gamma)
        if np.shape(model.q_table) != optimum.q.shape:
            return None
        figures = optimality_figures(model, optimum)
    except (TypeError, ValueError):
        return None
    finally:
        env.close()
    for key, value in figures.items():
        model.logger.record(key, value)
    return figures


def summarize(runs: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """Each figure's mean, min and max over the runs that have them (non-finite values as None).

    :param runs: the finished runs' results
    :return: the summary by key, or None when no run has the figures
    """
    measured = [run["optimality"] for run in runs if run.get("optimality")]
    if not measured:
        return None
    summary: dict[str, Any] = {"n_runs": len(measured)}
    for key in OPTIMALITY_KEYS:
        values = np.asarray([figures[key] for figures in measured], dtype=np.float64)
        finite = bool(np.all(np.isfinite(values)))
        summary[key] = {
            "mean": float(values.mean()) if finite else None,
            "min": float(values.min()) if finite else None,
            "max": float(values.max()) if finite else None,
        }
    return summary


def _cell(metric: dict[str, Any], percent: bool) -> str:
    if metric["mean"] is None:
        return "not finite"
    scale, unit = (100.0, "%") if percent else (1.0, "")
    low, high = scale * metric["min"], scale * metric["max"]
    return f"{scale * metric['mean']:.3g}{unit} ({low:.3g} to {high:.3g})"


def markdown_lines(summary: dict[str, Any]) -> list[str]:
    """The report's section on the distance to the exact optimum (no lines when no run has it).

    :param summary: the comparison's summary, whose algorithms may hold ``"optimality"``
    :return: the markdown lines
    """
    rows = [
        (entry["label"], entry["optimality"])
        for entry in summary["algorithms"].values()
        if entry.get("optimality")
    ]
    if not rows:
        return []
    lines = [
        "## Distance to the exact optimum",
        "",
        "The final table against Q* from value iteration on the env's `P`: over visited pairs for the "
        "errors, visited states for the greedy actions, and the start states for the value gap. Mean "
        "over seeds (min to max).",
        "",
        "| algorithm | " + " | ".join(_HEADINGS) + " |",
        "|---|" + "---|" * len(_HEADINGS),
    ]
    for label, found in rows:
        cells = [_cell(found[key], key.endswith("rate")) for key in OPTIMALITY_KEYS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return [*lines, ""]
