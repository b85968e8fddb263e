"""The grid a model is drawn over, the values and visits read at its cells, and shared axes helpers."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.tile_coding import TileCoder

__all__ = ["grid_q_values"]

# Names for the axes and actions of the course lab's envs; other envs get "dimension 0", "action 0".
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


def _masks_unvisited(model: Any, mask_unvisited: bool | None) -> bool:
    """Whether to grey out what was never visited: ``None`` does when the model counts its visits
    (``model.policy.visits``), as TabularQ does, since a never-visited cell still holds its initial
    value, which says nothing about the task."""
    if mask_unvisited is not None and not isinstance(mask_unvisited, bool):
        raise TypeError(f"mask_unvisited must be True, False or None, got {mask_unvisited!r}")
    if mask_unvisited is None:
        return getattr(getattr(model, "policy", None), "visits", None) is not None
    return mask_unvisited


def _unvisited(model: Any, grid: Discretizer, mask_unvisited: bool | None) -> np.ndarray | None:
    """Where the cells were never visited, or None when nothing is to be masked."""
    return _visits(model, grid) == 0 if _masks_unvisited(model, mask_unvisited) else None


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
