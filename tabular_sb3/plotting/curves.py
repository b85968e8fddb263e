"""Learning curves: greedy tests and training returns, and the success rate of the tests."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from tabular_sb3.plotting.grid import (
    _axes,
)

__all__ = ["plot_learning_curve", "plot_success_rate"]


def _x_values(history: Sequence[Mapping[str, Any]], x: str) -> list[float]:
    if x not in ("episode", "timestep"):
        raise ValueError(f"x must be 'episode' or 'timestep', got {x!r}")
    return [float(record[x]) for record in history]


def _draw_blocks(ax: Axes, episode_returns: Sequence[float], window: int, prefix: str) -> None:
    """The mean of each block of ``window`` training returns, at the block's last episode."""
    returns = np.asarray(episode_returns, dtype=np.float64)
    n_blocks = math.ceil(len(returns) / window)
    ends = [min((k + 1) * window, len(returns)) for k in range(n_blocks)]
    means = [float(returns[k * window : ends[k]].mean()) for k in range(n_blocks)]
    ax.plot(ends, means, label=f"{prefix}training, mean of each {window} episodes")


def _draw_tests(ax: Axes, history: Sequence[Mapping[str, Any]], x: str, prefix: str) -> None:
    """Each greedy test's mean return, its middle half of episodes shaded."""
    xs = _x_values(history, x)
    means = [float(record["mean_reward"]) for record in history]
    low = [float(np.percentile(record["episode_rewards"], 25)) for record in history]
    high = [float(np.percentile(record["episode_rewards"], 75)) for record in history]
    (line,) = ax.plot(xs, means, marker="o", label=f"{prefix}greedy tests, mean")
    band = f"{prefix}25th-75th percentile"
    ax.fill_between(xs, low, high, color=line.get_color(), alpha=0.2, label=band)


def plot_learning_curve(
    history: Sequence[Mapping[str, Any]] | None = None,
    episode_returns: Sequence[float] | None = None,
    *,
    window: int = 100,
    x: str = "episode",
    ax: Axes | None = None,
    label: str | None = None,
    title: str | None = "Learning curve",
) -> Figure:
    """Returns against training progress: greedy tests, training episodes, or both on one axes.

    ``history`` (the records of :class:`~tabular_sb3.common.eval_callback.PeriodicEvalCallback`) is
    drawn as the mean return of each test, with the range of its middle half of episodes (25th to 75th
    percentile) shaded: a mean alone hides whether every episode did about as well, or some
    failed and others did very well. ``episode_returns`` (the training episodes' returns, in order)
    are drawn as the course lab's "Average Reward vs Episodes": the mean of each block of ``window``
    episodes, at the block's last episode.

    :param history: evaluation records, each with ``episode``, ``timestep``, ``mean_reward`` and
        ``episode_rewards``
    :param episode_returns: training returns, one per episode
    :param window: episodes per block of ``episode_returns``
    :param x: the x axis of ``history``: ``"episode"`` or ``"timestep"`` (``episode_returns`` are
        always drawn against episodes)
    :param ax: the axes to draw into (default: a new figure)
    :param label: a prefix for the legend entries
    :param title: the axes title (None: none)
    :return: the figure

    >>> figure = plot_learning_curve(episode_returns=[-200.0] * 150 + [-150.0] * 50, window=100)
    >>> figure.axes[0].lines[0].get_xydata().tolist()
    [[100.0, -200.0], [200.0, -175.0]]
    """
    if history is None and episode_returns is None:
        raise ValueError("give history, episode_returns or both")
    if history is not None and episode_returns is not None and x != "episode":
        raise ValueError("with both history and episode_returns, x must be 'episode' (their common axis)")
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise ValueError(f"window must be a positive int, got {window!r}")
    figure, ax = _axes(ax)
    prefix = f"{label}: " if label else ""
    if episode_returns is not None:
        _draw_blocks(ax, episode_returns, window, prefix)
    if history:
        _draw_tests(ax, history, x, prefix)
    ax.set_xlabel("training episodes" if x == "episode" else "training steps")
    ax.set_ylabel("return")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    if title:
        ax.set_title(title)
    return figure


def plot_success_rate(
    history: Sequence[Mapping[str, Any]],
    *,
    x: str = "episode",
    ax: Axes | None = None,
    label: str | None = None,
    title: str | None = "Successful test episodes",
) -> Figure:
    """The success rate of each greedy test of a
    :class:`~tabular_sb3.common.eval_callback.PeriodicEvalCallback`.

    :param history: evaluation records with ``success_rate`` (records where it is None are skipped)
    :param x: ``"episode"`` or ``"timestep"``
    :param ax: the axes to draw into (default: a new figure)
    :param label: the legend entry
    :param title: the axes title (None: none)
    :return: the figure

    >>> records = [{"episode": 100, "timestep": 20_000, "success_rate": 0.25}]
    >>> plot_success_rate(records).axes[0].lines[0].get_xydata().tolist()
    [[100.0, 25.0]]
    """
    known = [record for record in history if record.get("success_rate") is not None]
    figure, ax = _axes(ax)
    ax.plot(_x_values(known, x), [100.0 * float(r["success_rate"]) for r in known], marker="o", label=label)
    ax.set_ylim(-5, 105)
    ax.set_xlabel("training episodes" if x == "episode" else "training steps")
    ax.set_ylabel("successful episodes (%)")
    if label:
        ax.legend()
    if title:
        ax.set_title(title)
    return figure
