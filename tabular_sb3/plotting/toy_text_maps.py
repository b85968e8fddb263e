"""The maps of a toy-text model (FrozenLake, CliffWalking, Taxi) and its policy beside the optimal one.

:func:`~tabular_sb3.plotting.plot_policy_map`, :func:`~tabular_sb3.plotting.plot_value_map` and
:func:`~tabular_sb3.plotting.plot_visit_map` draw these (:func:`toy_text_map`) for a model whose
env has a toy-text layout (:func:`model_layout`); :func:`plot_policy_comparison` puts its greedy
policy beside the optimal one, as the grading report shows it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from tabular_sb3.common.optimum import Optimum
from tabular_sb3.common.toy_text import ToyTextLayout, toy_text_layout
from tabular_sb3.plotting.grid import _axes, _masks_unvisited
from tabular_sb3.plotting.toy_text import VALUE_CMAP, draw_toy_text, is_small, toy_text_axes

__all__ = [
    "draw_greedy_side",
    "draw_optimal_side",
    "greedy_mask",
    "model_layout",
    "plot_policy_comparison",
    "toy_text_map",
]


def model_layout(model: Any) -> ToyTextLayout | None:
    """The toy-text layout of a model's env, or None when the model is not a table of one.

    Read from the model's env (so a FrozenLake of another map has its own layout), else from its
    preset's env id; a model with a discretizer or tile coder, or a table that does not have one
    row per state of the env, has none.

    :param model: a tabular model
    """
    if getattr(model, "discretizer", None) is not None or getattr(model, "tile_coder", None) is not None:
        return None
    env = model.get_env() if hasattr(model, "get_env") else None
    layout = None
    if env is not None:
        try:
            layout = toy_text_layout(env.get_attr("unwrapped", [0])[0])
        except (AttributeError, TypeError, NotImplementedError):
            layout = None
    spec = getattr(model, "env_spec", None)
    if layout is None and spec is not None:
        layout = toy_text_layout(spec.env_id)
    rows = np.shape(getattr(model, "q_table", ()))
    if layout is None or rows[:-1] != (layout.n_states,):
        return None
    return layout


def greedy_mask(q_values: np.ndarray) -> np.ndarray:
    """The greedy action of each row as a mask (ties to the lowest index, as ``predict``)."""
    mask = np.zeros(q_values.shape, dtype=bool)
    mask[np.arange(q_values.shape[0]), q_values.argmax(axis=1)] = True
    return mask


def plot_policy_comparison(
    model: Any,
    optimum: Optimum,
    *,
    layout: ToyTextLayout | None = None,
    title: str | None = None,
    scale: float = 1.0,
) -> Figure:
    """A model's greedy policy beside the optimal one, the states where they differ outlined.

    Left, the greedy action of every state over its value ``max_a Q(s, a)``; a state is outlined
    in blue where an episode can be (:meth:`~tabular_sb3.common.optimum.Optimum.decision_states`)
    and the greedy action is not optimal. Right, every optimal action of each state over V*.

    :param model: a tabular model of a FrozenLake, CliffWalking or Taxi env (``q_values``)
    :param optimum: the env's optimum (:func:`~tabular_sb3.common.optimum.value_iteration`)
    :param layout: the env's layout (default: the model's)
    :param title: the figure's title (None: none)
    :param scale: a factor on the figure's size
    :return: the figure

    >>> import gymnasium as gym
    >>> from tabular_sb3 import TabularQ
    >>> from tabular_sb3.common.optimum import value_iteration
    >>> model = TabularQ("FrozenLake-v1", seed=0)
    >>> figure = plot_policy_comparison(model, value_iteration(gym.make("FrozenLake-v1"), gamma=0.99))
    >>> [ax.get_title() for ax in figure.axes[::2]]
    ['Greedy policy: 7 states not optimal (outlined)', 'Optimal actions']
    """
    layout = layout if layout is not None else model_layout(model)
    if layout is None:
        raise ValueError("plot_policy_comparison needs a table of a FrozenLake, CliffWalking or Taxi env")
    if optimum.q.shape[0] != layout.n_states:
        raise ValueError(f"the optimum has {optimum.q.shape[0]} states and the env {layout.n_states}")
    q_values = np.asarray(model.q_values(np.arange(layout.n_states)), dtype=np.float64)
    figure, ((left, left_bar), (right, right_bar)) = toy_text_axes(layout, 2, scale, suptitle=bool(title))
    draw_greedy_side(left, left_bar, layout, q_values, optimum)
    draw_optimal_side(right, right_bar, layout, optimum)
    if title:
        figure.suptitle(title, y=1.0 - 0.08 / figure.get_figheight(), va="top")
    return figure


def draw_greedy_side(
    ax: Axes, cax: Axes, layout: ToyTextLayout, q_values: np.ndarray, optimum: Optimum
) -> None:
    """The left of :func:`plot_policy_comparison`: greedy arrows over ``max_a Q``, the states where
    the greedy action is not optimal outlined.

    :param ax: the map's axes
    :param cax: its colour bar's axes
    :param layout: the env's layout
    :param q_values: the table, one row per state
    :param optimum: the env's optimum
    """
    differs = optimum.suboptimal_states(q_values.argmax(axis=1))
    values, arrows = q_values.max(axis=1), greedy_mask(q_values)
    draw_toy_text(ax, layout, values, arrows=arrows, highlight=differs, colour_label="max_a Q(s, a)", cax=cax)
    count = int(differs.sum())
    ax.set_title(f"Greedy policy: {count} state{'s' * (count != 1)} not optimal (outlined)", fontsize=10)


def draw_optimal_side(ax: Axes, cax: Axes, layout: ToyTextLayout, optimum: Optimum) -> None:
    """The right of :func:`plot_policy_comparison`: every optimal action over V*.

    :param ax: the map's axes
    :param cax: its colour bar's axes
    :param layout: the env's layout
    :param optimum: the env's optimum
    """
    draw_toy_text(ax, layout, optimum.v, arrows=optimum.optimal, colour_label="V*(s)", cax=cax)
    ax.set_title("Optimal actions", fontsize=10)


def visit_norm(counts: np.ndarray) -> LogNorm:
    """A log colour scale for visit counts (never-visited states are greyed out instead)."""
    return LogNorm(vmin=1, vmax=max(float(np.max(counts, initial=1.0)), 2.0))


def _state_visits(model: Any) -> np.ndarray:
    visits = getattr(getattr(model, "policy", None), "visits", None)
    if visits is None:
        raise ValueError("the model has no visit counts (model.policy.visits)")
    return np.asarray(visits).sum(axis=-1).reshape(-1)


def toy_text_map(
    model: Any,
    layout: ToyTextLayout,
    what: str,
    *,
    ax: Axes | None = None,
    mask_unvisited: bool | None = None,
    cmap: str | None = None,
    title: str | None = None,
) -> Figure:
    """The value, policy or visit map of a toy-text model, as ``plot_*_map`` draw it.

    :param model: a tabular model with ``q_values`` (and ``policy.visits``)
    :param layout: its env's layout
    :param what: ``"value"`` (the state values, written in the cells of a single panel),
        ``"policy"`` (the greedy action's arrow over the state value) or ``"visits"``
    :param ax: the axes to draw into (all of Taxi's panels go into it); default: a new figure
    :param mask_unvisited: as in :func:`~tabular_sb3.plotting.plot_value_map`
    :param cmap: the colormap (default: red to green for values, magma for visits)
    :param title: the title (None: none)
    :return: the figure
    """
    cax = None
    if ax is None:
        _, ((ax, cax),) = toy_text_axes(layout)
    figure = _axes(ax)[0]
    q_values = np.asarray(model.q_values(np.arange(layout.n_states)), dtype=np.float64)
    grey = _state_visits(model) == 0 if _masks_unvisited(model, mask_unvisited) else None
    label = "max_a Q(s, a)" + ("\n(grey: never visited)" if grey is not None and grey.any() else "")
    if what == "visits":
        counts = _state_visits(model)
        options: dict[str, Any] = {"norm": visit_norm(counts), "grey": counts == 0, "cmap": cmap or "magma"}
        draw_toy_text(ax, layout, counts, colour_label="visits (log scale)", cax=cax, **options)
    else:
        values, cmap = q_values.max(axis=1), cmap or VALUE_CMAP
        arrows = None if what == "value" else greedy_mask(q_values)
        numbers = what == "value" and not is_small(layout)
        draw_toy_text(
            ax,
            layout,
            values,
            grey=grey,
            arrows=arrows,
            numbers=numbers,
            colour_label=label,
            cmap=cmap,
            cax=cax,
        )
    if title:
        ax.set_title(title)
    return figure
