"""Pictures of a tabular model: value and greedy-policy maps, state visits and learning curves.

This module needs matplotlib, the ``plot`` extra: ``pip install "tabular-sb3[plot]"``. The rest of the
package never imports it, so training runs without matplotlib.

Every function draws into ``ax`` when one is given (to put several plots in one figure) and otherwise
into a new figure, and returns the figure. Figures are :class:`matplotlib.figure.Figure` objects made
without pyplot, so they work headless and never pile up in pyplot's list of open figures; save one
with ``fig.savefig("value.png")``.

The maps are drawn over the model's grid (``model.discretizer``) with the real axis values: each cell
spans its bin's bounds. Q-values are read through ``model.q_values`` at the cell centres, so a model
that represents its values some other way (tile coding, say) can be drawn over any grid given as
``discretizer=``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Figure as LoggerFigure
from stable_baselines3.common.logger import TensorBoardOutputFormat

from tabular_sb3.tile_coding import TileCoder
from tabular_sb3.wrappers import Discretizer

try:
    from matplotlib.axes import Axes
    from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm, Normalize
    from matplotlib.figure import Figure
except ImportError as error:
    raise ModuleNotFoundError(
        'tabular_sb3.plotting needs matplotlib, which the "plot" extra installs: '
        'pip install "tabular-sb3[plot]"',
        name="matplotlib",
    ) from error

__all__ = [
    "TabularFigureCallback",
    "grid_q_values",
    "plot_learning_curve",
    "plot_policy_map",
    "plot_success_rate",
    "plot_value_map",
    "plot_visit_map",
]

# Names for the axes and actions of the envs the labs use; other envs get "dimension 0", "action 0".
_DIMENSION_NAMES = {
    "MountainCar-v0": ("position", "velocity"),
    "CartPole-v0": ("cart position", "cart velocity", "pole angle", "pole angular velocity"),
    "CartPole-v1": ("cart position", "cart velocity", "pole angle", "pole angular velocity"),
}
_ACTION_NAMES = {
    "MountainCar-v0": ("push left", "no push", "push right"),
    "CartPole-v0": ("push left", "push right"),
    "CartPole-v1": ("push left", "push right"),
}
_PLOTS = ("value", "policy", "visits")


# ------------------------------------------------------------------------------------ the grid
# A tile-coded model is drawn over a grid this much finer than one tiling's tiles.
_TILE_PLOT_RESOLUTION = 4


def _grid_of(model: Any, discretizer: Discretizer | None) -> Discretizer:
    grid = discretizer if discretizer is not None else getattr(model, "discretizer", None)
    coder = getattr(model, "tile_coder", None)
    if grid is None and coder is not None:
        # Tiles overlap: draw the continuous plane on a grid finer than the tilings' offsets.
        grid = Discretizer([n * _TILE_PLOT_RESOLUTION for n in coder.tiles], coder.low, coder.high)
    if grid is None:
        raise ValueError(
            "the model has no discretizer (it was not trained through DiscretizeObservation or "
            "TileCoding): pass the grid to draw over as discretizer="
        )
    if not isinstance(grid, Discretizer):
        raise TypeError(f"discretizer must be a tabular_sb3.Discretizer, got {type(grid).__name__}")
    return grid


def _cell_bounds(grid: Discretizer) -> list[np.ndarray]:
    """Per dimension, the ``bins + 1`` cell boundaries ``[low, *edges, high]``."""
    return [
        np.concatenate(([grid.low[d]], grid.edges[d], [grid.high[d]])).astype(np.float64)
        for d in range(grid.n_dims)
    ]


def _cell_centres(grid: Discretizer) -> np.ndarray:
    """The centre of every cell, shape ``(n_states, n_dims)``, in the grid's row-major order."""
    mids = [(bounds[:-1] + bounds[1:]) / 2.0 for bounds in _cell_bounds(grid)]
    mesh = np.meshgrid(*mids, indexing="ij")
    return np.stack([axis.reshape(-1) for axis in mesh], axis=1)


def _env_id(model: Any) -> str | None:
    """The Gymnasium id of the model's env: from its preset spec, else from its (first) env."""
    spec = getattr(model, "env_spec", None)
    if spec is not None:
        return spec.env_id
    env = getattr(model, "env", None)
    try:
        env_spec = env.get_attr("spec", indices=[0])[0] if env is not None else None
    except (AttributeError, IndexError):
        return None
    return getattr(env_spec, "id", None)


def _names(model: Any, table: Mapping[str, tuple[str, ...]], given: Sequence[str] | None) -> Any:
    if given is not None:
        return list(given)
    return table.get(_env_id(model) or "", None)


def _dimension_names(model: Any, grid: Discretizer, given: Sequence[str] | None) -> list[str]:
    names = _names(model, _DIMENSION_NAMES, given)
    if names is None or len(names) != grid.n_dims:
        if given is not None:
            raise ValueError(f"dim_names has {len(given)} names but the grid has {grid.n_dims} dimensions")
        return [f"dimension {d}" for d in range(grid.n_dims)]
    return list(names)


def grid_q_values(model: Any, discretizer: Discretizer | None = None) -> np.ndarray:
    """The action values at the centre of every grid cell, shaped ``(*bins, n_actions)``.

    The centres go to ``model.q_values`` in the observation form the model takes: flat cell indices
    for a ``Discrete`` observation space, per-dimension indices for a ``MultiDiscrete`` one, and the
    centres themselves for a ``Box`` (a model with its own function approximation).

    :param model: a model with ``q_values(batch)``, e.g. a :class:`~tabular_sb3.TabularQ` trained
        through :class:`~tabular_sb3.DiscretizeObservation`
    :param discretizer: the grid (default: ``model.discretizer``)
    :return: the values, one row of ``n_actions`` per cell

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("MountainCar-v0", preset="lab", seed=0)
    >>> values = grid_q_values(model)
    >>> values.shape
    (19, 15, 3)
    >>> bool((values == model.q_table.reshape(19, 15, 3)).all())
    True
    """
    grid = _grid_of(model, discretizer)
    centres = _cell_centres(grid)
    space = getattr(model, "observation_space", None)
    observations: np.ndarray
    coder = getattr(model, "tile_coder", None)
    if coder is not None:
        # A copy of the coder, so that these lookups never add to the model's clip counts.
        observations = TileCoder.from_config(coder.config()).encode_batch(centres)
    elif isinstance(space, spaces.Discrete):
        # A copy of the grid, so that these lookups never add to the model's clip counts.
        observations = Discretizer.from_config(grid.config()).index_batch(centres) + int(space.start)
    elif isinstance(space, spaces.MultiDiscrete):
        observations = Discretizer.from_config(grid.config()).indices_batch(centres) + space.start
    else:
        observations = centres.astype(np.float32 if space is None else space.dtype)
    values = np.asarray(model.q_values(observations), dtype=np.float64)
    return values.reshape(*grid.bins, values.shape[-1])


def _visits(model: Any, grid: Discretizer) -> np.ndarray:
    """State visits (summed over actions), shaped like the grid."""
    visits = getattr(getattr(model, "policy", None), "visits", None)
    if visits is None:
        raise ValueError("the model has no visit counts (model.policy.visits)")
    coder = getattr(model, "tile_coder", None)
    if coder is not None:
        # Under tile coding a point's visits are those of its active tiles, averaged over tilings.
        tiles = TileCoder.from_config(coder.config()).encode_batch(_cell_centres(grid))
        per_tile = np.asarray(visits).sum(axis=-1)  # (n_tilings, tiles_per_tiling)
        counts = per_tile[np.arange(coder.n_tilings), tiles].mean(axis=1)
        return counts.reshape(grid.bins)
    per_state = np.asarray(visits).sum(axis=-1)
    if per_state.size != grid.n_states:
        raise ValueError(f"the model's table has {per_state.size} states but the grid {grid.n_states}")
    return per_state.reshape(grid.bins)


# Cells never visited while learning are drawn in this grey, outside every colour map used here.
_UNVISITED = "0.82"


def _unvisited(model: Any, grid: Discretizer, mask_unvisited: bool | None) -> np.ndarray | None:
    """Where the cells were never visited, or None when nothing is to be masked.

    ``None`` masks when the model counts its visits (``model.policy.visits``), as TabularQ does: a
    never-visited cell still holds its initial value, which says nothing about the task.
    """
    if mask_unvisited is not None and not isinstance(mask_unvisited, bool):
        raise TypeError(f"mask_unvisited must be True, False or None, got {mask_unvisited!r}")
    if mask_unvisited is False:
        return None
    if mask_unvisited is None and getattr(getattr(model, "policy", None), "visits", None) is None:
        return None
    return _visits(model, grid) == 0


def _grey_unvisited(ax: Axes, colourbar: Any, unvisited: np.ndarray | None) -> None:
    """Show masked cells in grey, and say so on the colour bar, when any cell is masked."""
    if unvisited is None or not unvisited.any():
        return
    ax.set_facecolor(_UNVISITED)
    label = colourbar.ax.get_ylabel()
    colourbar.set_label(f"{label}\n(grey: never visited)" if label else "grey: never visited")


def _two_dims(grid: Discretizer, what: str) -> None:
    if grid.n_dims != 2:
        raise ValueError(
            f"a {what} needs a 2-D grid, and this one has {grid.n_dims} dimensions; "
            "plot_visit_map(model, dims=(i, j)) sums the visits over the other dimensions"
        )


def _axes(ax: Axes | None, size: tuple[float, float] = (6.4, 4.8)) -> tuple[Figure, Axes]:
    if ax is not None:
        figure = ax.figure
        # An axes in a SubFigure: return the figure that holds it, the one to save.
        while not isinstance(figure, Figure):
            figure = figure.figure
        return figure, ax
    figure = Figure(figsize=size, layout="constrained")
    return figure, figure.add_subplot()


def _label_axes(ax: Axes, names: list[str], dims: tuple[int, int]) -> None:
    ax.set_xlabel(names[dims[0]])
    ax.set_ylabel(names[dims[1]])


# ------------------------------------------------------------------------------------- the maps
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
    if title:
        ax.set_title(title)
    return figure


# ------------------------------------------------------------------------------ learning curves
def _x_values(history: Sequence[Mapping[str, Any]], x: str) -> list[float]:
    if x not in ("episode", "timestep"):
        raise ValueError(f"x must be 'episode' or 'timestep', got {x!r}")
    return [float(record[x]) for record in history]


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

    ``history`` (the records of :class:`~tabular_sb3.callbacks.PeriodicEvalCallback`) is drawn as the
    mean return of each test, with the range of its middle half of episodes (25th to 75th
    percentile) shaded: a mean alone hides whether every episode did about as well, or some
    failed and others did very well. ``episode_returns`` (the training episodes' returns, in order)
    are drawn as the lab's "Average Reward vs Episodes": the mean of each block of ``window``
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
        returns = np.asarray(episode_returns, dtype=np.float64)
        n_blocks = math.ceil(len(returns) / window)
        ends = [min((k + 1) * window, len(returns)) for k in range(n_blocks)]
        means = [float(returns[k * window : ends[k]].mean()) for k in range(n_blocks)]
        ax.plot(ends, means, label=f"{prefix}training, mean of each {window} episodes")
    if history:
        xs = _x_values(history, x)
        means = [float(record["mean_reward"]) for record in history]
        low = [float(np.percentile(record["episode_rewards"], 25)) for record in history]
        high = [float(np.percentile(record["episode_rewards"], 75)) for record in history]
        (line,) = ax.plot(xs, means, marker="o", label=f"{prefix}greedy tests, mean")
        band = f"{prefix}25th-75th percentile"
        ax.fill_between(xs, low, high, color=line.get_color(), alpha=0.2, label=band)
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
    """The success rate of each greedy test of :class:`~tabular_sb3.callbacks.PeriodicEvalCallback`.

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


# ---------------------------------------------------------------------------------- TensorBoard
class TabularFigureCallback(BaseCallback):
    """Log the value, policy and visit maps to TensorBoard as images, every ``every_dumps`` dumps.

    The figures are recorded just before the logger writes (it is wrapped while training), so they
    share the step of the scalars of that dump and appear under TensorBoard's Images tab as
    ``tabular/value``, ``tabular/policy`` and ``tabular/visits``. They go to TensorBoard only
    (SB3's ``Figure``, excluded from stdout, log, json and csv), and are not drawn at all when the
    logger has no TensorBoard output. The model dumps every ``log_interval`` episodes (``learn``'s
    argument), so the maps are logged every ``every_dumps * log_interval`` episodes.

    :param every_dumps: log the figures at every ``every_dumps``-th dump of the logger
    :param plots: which maps to log, among ``"value"``, ``"policy"`` and ``"visits"`` (default: all
        three on a 2-D grid, the visits over the first two dimensions otherwise)
    :param plot_kwargs: keyword arguments per map, e.g. ``{"visits": {"dims": (2, 3)}}``
    :param discretizer: the grid to draw over (default: the model's)
    :param verbose: verbosity

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("MountainCar-v0", preset="lab", seed=0, tensorboard_log="runs")
    >>> callback = TabularFigureCallback(every_dumps=2)
    >>> model = model.learn(1_000, callback=callback, log_interval=1)  # 5 episodes, 5 dumps
    >>> callback.n_dumps, callback.n_logged
    (5, 2)
    """

    def __init__(
        self,
        every_dumps: int = 10,
        plots: Sequence[str] | None = None,
        plot_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
        discretizer: Discretizer | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if isinstance(every_dumps, bool) or not isinstance(every_dumps, int) or every_dumps < 1:
            raise ValueError(f"every_dumps must be a positive int, got {every_dumps!r}")
        unknown = sorted(set(plots or ()) - set(_PLOTS)) + sorted(set(plot_kwargs or {}) - set(_PLOTS))
        if unknown:
            raise ValueError(f"unknown plots {unknown}: choose among {list(_PLOTS)}")
        self.every_dumps = every_dumps
        self.plots = None if plots is None else tuple(plots)
        self.plot_kwargs = {name: dict(kwargs) for name, kwargs in (plot_kwargs or {}).items()}
        self.discretizer = discretizer
        self.n_dumps = 0
        self.n_logged = 0
        self._chosen: tuple[str, ...] = ()
        self._wrapped: Any = None

    def _on_training_start(self) -> None:
        grid = _grid_of(self.model, self.discretizer)  # fail now, not at the first dump
        self._chosen = self.plots if self.plots is not None else (_PLOTS if grid.n_dims == 2 else ("visits",))
        logger = self.logger
        original = logger.dump

        def dump(step: int = 0) -> None:
            self.n_dumps += 1
            if self.n_dumps % self.every_dumps == 0:
                self._record_figures(grid)
            original(step)

        # An instance attribute shadows the method for this logger only; removed when training ends.
        logger.dump = dump  # type: ignore[method-assign]
        self._wrapped = logger

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self._wrapped is not None:
            del self._wrapped.dump
            self._wrapped = None

    def _record_figures(self, grid: Discretizer) -> None:
        if not any(isinstance(output, TensorBoardOutputFormat) for output in self.logger.output_formats):
            return  # nowhere to show them: do not spend time drawing
        draw: dict[str, Callable[..., Figure]] = {
            "value": plot_value_map,
            "policy": plot_policy_map,
            "visits": plot_visit_map,
        }
        for name in self._chosen:
            kwargs: dict[str, Any] = {"discretizer": grid, **self.plot_kwargs.get(name, {})}
            if name == "visits" and grid.n_dims != 2:
                kwargs.setdefault("dims", (0, 1))
            figure = draw[name](self.model, **kwargs)
            self.logger.record(
                f"tabular/{name}",
                LoggerFigure(figure, close=True),
                exclude=("stdout", "log", "json", "csv"),
            )
        self.n_logged += 1
