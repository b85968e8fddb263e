"""Learning-curve figures: mean return over seeds with a band (a 95% bootstrap CI of the mean from
5 seeds on, the seeds' range below), against timesteps and against training wall-clock. They are
drawn from the evaluations' raw values, never smoothed.

Figures are drawn on matplotlib's ``Figure`` with the Agg canvas, without pyplot, so the caller's
matplotlib backend is left alone.
"""

from __future__ import annotations

import functools
import io
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any, BinaryIO

import numpy as np

from tabular_sb3.common.files import write_atomically
from tabular_sb3.compare.extras import require
from tabular_sb3.compare.stats import CI, MIN_CI_SEEDS, RANGE, band

__all__ = ["BAND", "QUICK_MARK", "X_AXES", "learning_curve_figure", "plot_learning_curves"]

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
BAND = (
    f"bands: 95% percentile bootstrap CI of the mean over seeds from {MIN_CI_SEEDS} seeds on, "
    "the seeds' range (lowest to highest) below"
)
QUICK_MARK = "--quick: a quick check, not a comparison"
# The title's second line, by the kinds of band drawn; the legend names each algorithm's.
_BAND_LINES = {
    frozenset({CI}): "band: 95% percentile bootstrap CI of the mean over seeds",
    frozenset({RANGE}): f"band: the seeds' range (lowest to highest): no CI below {MIN_CI_SEEDS} seeds",
    frozenset({CI, RANGE}): (
        f"bands: 95% bootstrap CI of the mean ({MIN_CI_SEEDS}+ seeds), else the seeds' range"
    ),
}
_BAND_NAMES = {CI: "95% CI", RANGE: "range"}


def _curve(
    histories: Sequence[Sequence[dict[str, Any]]], field: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str | None]:
    """Align the runs by evaluation index: every run of an algorithm has the same eval timesteps.
    On the wall-clock axis, x is the mean over seeds of each evaluation's train_time."""
    points = min(len(history) for history in histories)
    x = np.array([[record[field] for record in history[:points]] for history in histories], dtype=float)
    y = np.array(
        [[record["mean_reward"] for record in history[:points]] for history in histories], dtype=float
    )
    mean, low, high, kind = band(y)
    return x.mean(axis=0), mean, low, high, kind


def learning_curve_figure(
    histories: Mapping[str, Sequence[Sequence[dict[str, Any]]]],
    field: str,
    title: str,
    threshold: float | None = None,
    quick: bool = False,
) -> Any:
    """One learning-curve figure: the mean return over seeds against ``field``, with its band.

    :param histories: per algorithm label, the evaluation history of each finished seed
    :param field: the x axis, a field of :data:`X_AXES`
    :param title: the figure's title, e.g. the env id
    :param threshold: drawn as a dashed line when given
    :param quick: mark the figure as a quick check (:data:`QUICK_MARK`), as ``--quick`` runs are
    :return: a matplotlib ``Figure`` on the Agg canvas
    """
    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    axis_label = {name: label for _, name, label in X_AXES}[field]
    figure = Figure(figsize=(7, 4.2), dpi=110)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    kinds: set[str] = set()
    for name, runs in histories.items():
        runs = [history for history in runs if history]
        if not runs:
            continue
        x, mean, low, high, kind = _curve(runs, field)
        seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
        legend = f"{name} ({seeds}" + (f"; band: {_BAND_NAMES[kind]})" if kind else ")")
        (line,) = axes.plot(x, mean, marker="o", markersize=3, label=legend)
        if kind is not None:
            kinds.add(kind)
            axes.fill_between(x, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    if threshold is not None:
        axes.axhline(threshold, color="black", linestyle="--", linewidth=1, label=f"solved ({threshold:g})")
    if field in _LOG_X:
        axes.set_xscale("log")
    axes.set_xlabel(axis_label)
    axes.set_ylabel("mean evaluation return")
    band_line = _BAND_LINES.get(frozenset(kinds), "one seed: no band")
    axes.set_title(f"{title}: greedy evaluation return\n{band_line}", fontsize=10)
    if quick:
        # Above the plot, in red: a --quick figure is read at a glance, and misread as a result.
        figure.suptitle(QUICK_MARK, color="firebrick", fontsize=11, fontweight="bold")
    axes.grid(alpha=0.3)
    if axes.get_legend_handles_labels()[0]:
        axes.legend(fontsize=8)
    figure.tight_layout()
    return figure


def _write_bytes(file: BinaryIO, content: bytes) -> None:
    file.write(content)


def plot_learning_curves(
    histories: Mapping[str, Sequence[Sequence[dict[str, Any]]]],
    out: pathlib.Path,
    title: str,
    threshold: float | None = None,
    quick: bool = False,
) -> list[pathlib.Path]:
    """Write one PNG per x axis (:data:`X_AXES`), by :func:`learning_curve_figure`.

    :param histories: per algorithm label, the evaluation history of each finished seed
    :param out: the folder to write to
    :param title: the figures' title, e.g. the env id
    :param threshold: drawn as a dashed line when given
    :param quick: mark the figures as a quick check (:data:`QUICK_MARK`)
    :return: the files written
    """
    written = []
    for filename, field, _ in X_AXES:
        figure = learning_curve_figure(histories, field, title, threshold, quick)
        path = out / filename
        # savefig(path) would write through a link planted there: the atomic writer replaces it.
        image = io.BytesIO()
        figure.savefig(image, format="png")
        write_atomically(path, functools.partial(_write_bytes, content=image.getvalue()))
        written.append(path)
    return written
