"""Maps over a 2-D grid: the state values, the greedy policy, the state visits."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm, Normalize
from matplotlib.figure import Figure

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.plotting.grid import (
    _ACTION_NAMES,
    _axes,
    _cell_bounds,
    _dimension_names,
    _grey_unvisited,
    _grid_of,
    _label_axes,
    _names,
    _two_dims,
    _unvisited,
    _visits,
    grid_q_values,
)
from tabular_sb3.plotting.toy_text_maps import model_layout, toy_text_map

__all__ = ["plot_policy_map", "plot_value_map", "plot_visit_map"]


def plot_value_map(
    model: Any,
    *,
    discretizer: Discretizer | None = None,
    ax: Axes | None = None,
    dim_names: Sequence[str] | None = None,
    mask_unvisited: bool | None = None,
    cmap: str = "viridis",
    title: str | None = "Value: max over actions of Q",
) -> Figure:
    """A heatmap of the state values ``max_a Q(s, a)`` over a 2-D grid, with the real axis values.

    :param model: a model with ``q_values`` (see :func:`grid_q_values`)
    :param discretizer: the 2-D grid (default: ``model.discretizer``)
    :param ax: the axes to draw into (default: a new figure)
    :param dim_names: the two axis labels (default: known names for the env, else "dimension d")
    :param mask_unvisited: grey out the cells whose state was never visited while learning (they
        still hold their initial values): True needs ``model.policy.visits``; None (the default)
        does it when the model has them; False draws every cell's value
    :param cmap: a matplotlib colormap name
    :param title: the axes title (None: none)
    :return: the figure

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("MountainCar-v0", preset="lab", seed=0).learn(1_000)
    >>> figure = plot_value_map(model)  # cells never visited are grey
    >>> figure.axes[0].get_xlabel(), figure.axes[0].get_ylabel()
    ('position', 'velocity')
    """
    if discretizer is None and (layout := model_layout(model)) is not None:
        return toy_text_map(
            model, layout, "value", ax=ax, mask_unvisited=mask_unvisited, cmap=cmap, title=title
        )
    grid = _grid_of(model, discretizer)
    _two_dims(grid, "value map")
    unvisited = _unvisited(model, grid, mask_unvisited)
    values = grid_q_values(model, grid).max(axis=-1)
    shown = values if unvisited is None else np.ma.masked_where(unvisited, values)
    figure, ax = _axes(ax)
    x, y = _cell_bounds(grid)
    mesh = ax.pcolormesh(x, y, np.ma.asarray(shown).T, cmap=cmap, shading="flat")
    _grey_unvisited(ax, figure.colorbar(mesh, ax=ax, label="max_a Q(s, a)"), unvisited)
    _label_axes(ax, _dimension_names(model, grid, dim_names), (0, 1))
    if title:
        ax.set_title(title)
    return figure


def plot_policy_map(
    model: Any,
    *,
    discretizer: Discretizer | None = None,
    ax: Axes | None = None,
    dim_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    mask_unvisited: bool | None = None,
    title: str | None = "Greedy policy",
) -> Figure:
    """A map of the greedy action (argmax of Q, ties to the lowest index) over a 2-D grid.

    :param model: a model with ``q_values`` (see :func:`grid_q_values`)
    :param discretizer: the 2-D grid (default: ``model.discretizer``)
    :param ax: the axes to draw into (default: a new figure)
    :param dim_names: the two axis labels (default: known names for the env, else "dimension d")
    :param action_names: one label per action (default: known names for the env, else "action a")
    :param mask_unvisited: grey out the cells whose state was never visited while learning (their
        greedy action comes from the initial values): True needs ``model.policy.visits``; None (the
        default) does it when the model has them; False draws every cell's action
    :param title: the axes title (None: none)
    :return: the figure

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("MountainCar-v0", preset="lab", seed=0).learn(1_000)
    >>> figure = plot_policy_map(model)
    >>> [label.get_text() for label in figure.axes[1].get_yticklabels()]
    ['push left', 'no push', 'push right']
    """
    if discretizer is None and (layout := model_layout(model)) is not None:
        return toy_text_map(model, layout, "policy", ax=ax, mask_unvisited=mask_unvisited, title=title)
    grid = _grid_of(model, discretizer)
    _two_dims(grid, "policy map")
    values = grid_q_values(model, grid)
    n_actions = values.shape[-1]
    names = _names(model, _ACTION_NAMES, action_names)
    if names is None or len(names) != n_actions:
        if action_names is not None:
            raise ValueError(f"action_names has {len(action_names)} names but there are {n_actions} actions")
        names = [f"action {a}" for a in range(n_actions)]
    greedy = values.argmax(axis=-1)
    unvisited = _unvisited(model, grid, mask_unvisited)
    shown = greedy if unvisited is None else np.ma.masked_where(unvisited, greedy)
    figure, ax = _axes(ax)
    x, y = _cell_bounds(grid)
    colours = ListedColormap([f"C{a % 10}" for a in range(n_actions)])
    norm = BoundaryNorm(np.arange(n_actions + 1) - 0.5, n_actions)
    mesh = ax.pcolormesh(x, y, np.ma.asarray(shown).T, cmap=colours, norm=norm, shading="flat")
    colourbar = figure.colorbar(mesh, ax=ax, ticks=np.arange(n_actions))
    colourbar.ax.set_yticklabels(names)
    _grey_unvisited(ax, colourbar, unvisited)
    _label_axes(ax, _dimension_names(model, grid, dim_names), (0, 1))
    if title:
        ax.set_title(title)
    return figure


def plot_visit_map(
    model: Any,
    *,
    dims: tuple[int, int] | None = None,
    discretizer: Discretizer | None = None,
    ax: Axes | None = None,
    dim_names: Sequence[str] | None = None,
    log_scale: bool = True,
    vmax: float | None = None,
    title: str | None = "State visits while learning",
) -> Figure:
    """How often each state was visited while learning: ``model.policy.visits`` summed over actions.

    On a grid of more than two dimensions, the visits are summed over all but ``dims``.

    :param model: a :class:`~tabular_sb3.TabularQ` (anything with ``policy.visits``)
    :param dims: the two grid dimensions to show (default ``(0, 1)``, the only choice on a 2-D grid)
    :param discretizer: the grid (default: ``model.discretizer``)
    :param ax: the axes to draw into (default: a new figure)
    :param dim_names: one label per grid dimension (default: known names for the env)
    :param log_scale: colour by the logarithm of the count (never-visited cells are grey)
    :param vmax: the count at the top of the colour scale (default: the largest count shown); give
        maps drawn side by side the same ``vmax`` to colour them on one scale
    :param title: the axes title (None: none)
    :return: the figure

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("CartPole-v0", preset="lab", seed=0).learn(500)
    >>> figure = plot_visit_map(model, dims=(2, 3))
    >>> figure.axes[0].get_xlabel(), figure.axes[0].get_ylabel()
    ('pole angle', 'pole angular velocity')
    """
    if discretizer is None and (layout := model_layout(model)) is not None:
        return toy_text_map(model, layout, "visits", ax=ax, title=title)
    grid = _grid_of(model, discretizer)
    chosen = (0, 1) if dims is None else tuple(int(d) for d in dims)
    if len(chosen) != 2 or chosen[0] == chosen[1] or not all(0 <= d < grid.n_dims for d in chosen):
        raise ValueError(f"dims must name two different dimensions of the {grid.n_dims}-D grid, got {dims}")
    if dims is None and grid.n_dims != 2:
        raise ValueError(f"the grid has {grid.n_dims} dimensions: choose two with dims=(i, j)")
    if vmax is not None and (
        isinstance(vmax, bool) or not isinstance(vmax, numbers.Real) or not math.isfinite(vmax) or vmax <= 0
    ):
        raise ValueError(f"vmax must be a positive number, got {vmax!r}")
    counts = _visits(model, grid)
    others = tuple(d for d in range(grid.n_dims) if d not in chosen)
    counts = counts.sum(axis=others) if others else counts
    if chosen[0] > chosen[1]:
        counts = counts.T
    figure, ax = _axes(ax)
    bounds = _cell_bounds(grid)
    shown = np.ma.masked_where(counts == 0, counts)
    top = float(vmax) if vmax is not None else float(counts.max())
    norm = LogNorm(vmin=1, vmax=max(top, 2.0)) if log_scale else Normalize(vmin=0, vmax=max(top, 1.0))
    mesh = ax.pcolormesh(bounds[chosen[0]], bounds[chosen[1]], shown.T, cmap="magma", norm=norm)
    colourbar = figure.colorbar(mesh, ax=ax, label="visits (log scale)" if log_scale else "visits")
    _grey_unvisited(ax, colourbar, counts == 0)
    _label_axes(ax, _dimension_names(model, grid, dim_names), (chosen[0], chosen[1]))
    ax.set_title(title or "")
    return figure
