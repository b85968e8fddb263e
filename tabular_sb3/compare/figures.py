"""Learning-curve figures: mean return over seeds with a 95% bootstrap band, against timesteps and
against training wall-clock.

Figures are drawn on matplotlib's ``Figure`` with the Agg canvas, without pyplot, so the caller's
matplotlib backend is left alone.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tabular_sb3.compare.extras import require
from tabular_sb3.compare.stats import mean_band

__all__ = ["X_AXES", "plot_learning_curves"]

# The x axes: (file name, record field, axis label).
X_AXES = (
    ("learning_curve_timesteps.png", "timestep", "env steps"),
    (
        "learning_curve_wall_clock.png",
        "train_time",
        "training wall-clock, evaluations excluded (s, log scale)",
    ),
)
# Wall-clock on a log axis: the algorithms' speeds differ by orders of magnitude.
_LOG_X = {"train_time"}
BAND = "band: 95% percentile bootstrap CI of the mean over seeds"


def _curve(histories: Sequence[Sequence[dict[str, Any]]], field: str) -> tuple[np.ndarray, ...]:
    """Align the runs by evaluation index: every run of an algorithm has the same eval timesteps.
    On the wall-clock axis, x is the mean over seeds of each evaluation's train_time."""
    points = min(len(history) for history in histories)
    x = np.array([[record[field] for record in history[:points]] for history in histories], dtype=float)
    y = np.array(
        [[record["mean_reward"] for record in history[:points]] for history in histories], dtype=float
    )
    mean, low, high = mean_band(y)
    return x.mean(axis=0), mean, low, high


def plot_learning_curves(
    histories: Mapping[str, Sequence[Sequence[dict[str, Any]]]],
    out: pathlib.Path,
    title: str,
    threshold: float | None = None,
) -> list[pathlib.Path]:
    """Write one PNG per x axis (:data:`X_AXES`).

    :param histories: per algorithm label, the evaluation history of each finished seed
    :param out: the folder to write to
    :param title: the figures' title, e.g. the env id
    :param threshold: drawn as a dashed line when given
    :return: the files written
    """
    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    written = []
    for filename, field, label in X_AXES:
        figure = Figure(figsize=(7, 4.2), dpi=110)
        FigureCanvasAgg(figure)
        axes = figure.add_subplot()
        for name, runs in histories.items():
            runs = [history for history in runs if history]
            if not runs:
                continue
            x, mean, low, high = _curve(runs, field)
            (line,) = axes.plot(x, mean, marker="o", markersize=3, label=f"{name} ({len(runs)} seeds)")
            if len(runs) > 1:
                axes.fill_between(x, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        if threshold is not None:
            axes.axhline(
                threshold, color="black", linestyle="--", linewidth=1, label=f"solved ({threshold:g})"
            )
        if field in _LOG_X:
            axes.set_xscale("log")
        axes.set_xlabel(label)
        axes.set_ylabel("mean evaluation return")
        axes.set_title(f"{title}: greedy evaluation return\n{BAND}", fontsize=10)
        axes.grid(alpha=0.3)
        if axes.get_legend_handles_labels()[0]:
            axes.legend(fontsize=8)
        figure.tight_layout()
        path = out / filename
        figure.savefig(path)
        written.append(path)
    return written
