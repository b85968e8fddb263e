"""The grid: :class:`Discretizer` maps a box observation to its cell, one at a time or by batch."""

from __future__ import annotations

import math
import operator
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from tabular_sb3.common import kernels
from tabular_sb3.common.checks import shown
from tabular_sb3.common.grid import (
    MAX_STATES,
    SPACING_DTYPES,
    box_bounds,
    build_grid,
    check_cell,
    is_sequence,
    parse_bounds,
    scale_from_spacing,
)
from tabular_sb3.common.grid_batch import (
    batch_columns,
    float_batch,
    kernel_grid,
    nan_in_batch,
    searched_edges,
)
from tabular_sb3.common.grid_config import CONFIG_FORMAT, CONFIG_VERSION, check_config

__all__ = ["Discretizer"]

_INTP_IS_INT64 = np.dtype(np.intp) == np.dtype(np.int64)  # searchsorted returns intp


class Discretizer:
    """A rectangular grid over a box: maps an observation to per-dimension bin indices.

    It holds no environment, so a wrapper, a vectorized env or a policy can share it. The grid is
    given by one of ``bins`` (uniform bins over ``[low, high]``, edges in float64), ``edges``
    (interior edges per dimension) or ``spacing`` (the course lab's rounding grid,
    ``round_half_even((x - low) * (1 / spacing))`` with ``x - low`` in ``dtype``, equal to the
    course lab's arithmetic bit for bit). Bins are half-open ``[e_k, e_{k+1})`` and ``high`` belongs
    to the last bin; values outside ``[low, high]`` (``±inf`` too) clip to the edge bins and are
    counted in ``clip_counts``; NaN raises ``ValueError``. Flat indices are row-major, as in
    ``numpy.ravel_multi_index``. :doc:`/guide/discretization` has the details.

    :param bins: number of uniform bins, an int or one int per dimension; may be ``None`` when
        ``edges`` or ``spacing`` is given (if given too, it must match them).
    :param low: finite lower bound of each dimension.
    :param high: finite upper bound of each dimension, ``high[d] > low[d]``.
    :param edges: per-dimension interior edges, instead of uniform bins.
    :param spacing: per-dimension cell width of the course lab's rounding grid (a scalar applies to all).
    :param dtype: ``"float32"`` or ``"float64"``, the precision of ``x - low`` in the ``spacing``
        grid (default ``"float64"``); only valid with ``spacing``.

    Example, the course lab's MountainCar grid (19 x 15 cells):

    >>> import gymnasium as gym
    >>> space = gym.make("MountainCar-v0").observation_space
    >>> grid = Discretizer.from_box(space, spacing=(0.1, 0.01))
    >>> grid.bins, grid.n_states
    ((19, 15), 285)
    >>> grid.indices(np.array([-0.5, 0.0], dtype=np.float32))
    (7, 7)
    >>> grid.index(np.array([-0.5, 0.0], dtype=np.float32))
    112
    >>> grid.index_batch(np.array([[-0.5, 0.0], [0.6, 0.07]], dtype=np.float32)).tolist()
    [112, 284]
    >>> grid == Discretizer.from_config(grid.config())
    True
    """

    def __init__(
        self,
        bins: int | Sequence[int] | None,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        *,
        edges: Sequence[Sequence[float]] | None = None,
        spacing: float | Sequence[float] | None = None,
        dtype: str | None = None,
    ) -> None:
        parts = build_grid(bins, *parse_bounds(low, high), edges=edges, spacing=spacing, dtype=dtype)
        self._mode, self._spacing, self._dtype = parts.mode, parts.spacing, parts.dtype
        self._finish(parts.lows, parts.highs, parts.counts, parts.edges)

    def _finish(
        self, lows: list[float], highs: list[float], counts: list[int], edges: list[list[float]]
    ) -> None:
        if math.prod(counts) > MAX_STATES:
            raise ValueError(f"bins {counts} give {math.prod(counts)} states, more than an int64 can index")
        self._low, self._high = tuple(lows), tuple(highs)
        self._bins = tuple(counts)
        self._n_states = math.prod(counts)
        self._edge_lists = tuple(edges)
        self._edge_arrays = tuple(np.array(e, dtype=np.float64) for e in edges)
        for array in self._edge_arrays:
            array.flags.writeable = False
        self._low_array = np.array(lows, dtype=np.float64)
        self._high_array = np.array(highs, dtype=np.float64)
        # Each dimension's position, edges, bounds and bin count, as the per-observation loop reads them.
        self._dims = tuple(zip(range(len(counts)), edges, lows, highs, counts, strict=True))
        self._searched_dims, self._searched_dims32 = searched_edges(self._edge_arrays)
        self._strides = tuple(math.prod(counts[d + 1 :]) for d in range(len(counts)))
        self._kernel_grid = kernel_grid(
            self._strides, self._edge_arrays, lows, highs, self._mode == "uniform"
        )
        self.clip_counts = np.zeros(len(counts), dtype=np.int64)

    @classmethod
    def from_box(
        cls,
        box: spaces.Space[Any],
        bins: int | Sequence[int] | None = None,
        *,
        low: float | Sequence[float | None] | np.ndarray | None = None,
        high: float | Sequence[float | None] | np.ndarray | None = None,
        edges: Sequence[Sequence[float]] | None = None,
        spacing: float | Sequence[float] | None = None,
    ) -> Discretizer:
        """Build the grid of a (flattened) Box space.

        :param box: a ``gymnasium.spaces.Box``; a multi-dimensional box is flattened row-major.
        :param bins: uniform bins, an int or one per dimension (``None`` with ``edges``/``spacing``).
        :param low: bounds replacing the box's, a scalar or one value per dimension; an entry of
            ``None`` keeps the box's bound. Needed wherever the box is unbounded.
        :param high: as ``low``, for the upper bounds.
        :param edges: per-dimension interior edges (see :class:`Discretizer`).
        :param spacing: the course lab's rounding grid; its arithmetic uses the box's dtype when that is
            float32 or float64, else float64.

        >>> import gymnasium as gym
        >>> space = gym.make("CartPole-v1").observation_space
        >>> grid = Discretizer.from_box(space, 20, low=[None, -4.0, None, -4.0], high=[None, 4.0, None, 4.0])
        >>> grid.bins, grid.low
        ((20, 20, 20, 20), (-4.800000190734863, -4.0, -0.41887903213500977, -4.0))
        """
        if not isinstance(box, spaces.Box):
            raise TypeError(
                f"box must be a gymnasium.spaces.Box, got {type(box).__name__}; only continuous Box "
                "observations can be discretized"
            )
        box_low = np.ravel(box.low).astype(np.float64).tolist()
        box_high = np.ravel(box.high).astype(np.float64).tolist()
        lows, highs = box_bounds(box_low, box_high, low, high)
        dtype = None
        if spacing is not None:
            dtype = (
                box.dtype.name if box.dtype is not None and box.dtype.name in SPACING_DTYPES else "float64"
            )
        return cls(bins, lows, highs, edges=edges, spacing=spacing, dtype=dtype)

    @property
    def mode(self) -> str:
        """``"uniform"``, ``"edges"`` or ``"spacing"``."""
        return self._mode

    @property
    def n_dims(self) -> int:
        """Number of dimensions."""
        return len(self._bins)

    @property
    def bins(self) -> tuple[int, ...]:
        """Number of bins per dimension."""
        return self._bins

    @property
    def n_states(self) -> int:
        """Number of grid cells, ``prod(bins)``."""
        return self._n_states

    @property
    def low(self) -> tuple[float, ...]:
        """The finite lower bound of each dimension, as used (float64)."""
        return self._low

    @property
    def high(self) -> tuple[float, ...]:
        """The finite upper bound of each dimension, as used (float64)."""
        return self._high

    @property
    def edges(self) -> tuple[np.ndarray, ...]:
        """Interior edges per dimension (read-only float64 arrays; bin ``k`` starts at ``edges[d][k-1]``)."""
        return self._edge_arrays

    @property
    def scale(self) -> tuple[float, ...] | None:
        """The multipliers of the ``spacing`` grid (``(10.0, 100.0)`` for the course lab), else ``None``."""
        return None if self._spacing is None else tuple(scale_from_spacing(s) for s in self._spacing)

    def _values(self, obs: Any) -> list[Any]:
        if type(obs) is np.ndarray:
            values = obs.tolist() if obs.ndim == 1 else obs.ravel().tolist()
        else:
            values = np.ravel(np.asarray(obs, dtype=np.float64)).tolist()
        if len(values) != len(self._bins):
            raise ValueError(f"observation has {len(values)} values, expected {len(self._bins)}")
        return values

    def _checked_indices(self, values: list[Any]) -> list[int]:
        """The slow path, taken only when some value is outside [low, high] or NaN."""
        for d, x in enumerate(values):
            if x != x:
                raise ValueError(f"observation[{d}] is NaN")
        out = []
        for d, edges, lo, hi, _ in self._dims:
            x = values[d]
            if x < lo or x > hi:
                self.clip_counts[d] += 1
            out.append(bisect_right(edges, x))
        return out

    def index(self, obs: Any) -> int:
        """Flat row-major index of one observation (an array or sequence with ``n_dims`` values).

        :param obs: the observation; values outside ``[low, high]`` are clipped and counted.
        :raises ValueError: if a value is NaN or the size is wrong.
        """
        values = self._values(obs)
        flat = 0
        for d, edges, lo, hi, n in self._dims:
            x = values[d]
            if not lo <= x <= hi:  # also true for NaN
                flat = 0
                for k, n_bins in zip(self._checked_indices(values), self._bins, strict=True):
                    flat = flat * n_bins + k
                return flat
            flat = flat * n + bisect_right(edges, x)
        return flat

    def indices(self, obs: Any) -> tuple[int, ...]:
        """Per-dimension bin indices of one observation, usable as ``table[grid.indices(obs)]``.

        :param obs: the observation; values outside ``[low, high]`` are clipped and counted.
        :raises ValueError: if a value is NaN or the size is wrong.
        """
        values = self._values(obs)
        out = []
        for d, edges, lo, hi, _ in self._dims:
            x = values[d]
            if not lo <= x <= hi:
                return tuple(self._checked_indices(values))
            out.append(bisect_right(edges, x))
        return tuple(out)

    def _batch_columns(self, obs_batch: Any) -> np.ndarray:
        return batch_columns(
            obs_batch, self._low, self._high, self._low_array, self._high_array, self.clip_counts
        )

    def indices_batch(self, obs_batch: Any) -> np.ndarray:
        """Per-dimension indices of a batch, shape ``(N, n_dims)``, int64; equals :meth:`indices` per row.

        :param obs_batch: array-like of shape ``(N, n_dims)``.
        :raises ValueError: if a value is NaN or the shape is wrong.
        """
        columns = self._batch_columns(obs_batch)
        out = np.zeros(columns.shape[::-1], dtype=np.int64)
        for d, edges in self._searched_dims32 if columns.dtype.char == "f" else self._searched_dims:
            out[:, d] = edges.searchsorted(columns[d], side="right")
        return out

    def index_batch(self, obs_batch: Any) -> np.ndarray:
        """Flat row-major indices of a batch, shape ``(N,)``, int64; equals :meth:`index` per row.

        :param obs_batch: array-like of shape ``(N, n_dims)``.
        :raises ValueError: if a value is NaN or the shape is wrong.
        """
        if kernels.AVAILABLE:
            return self._index_batch_compiled(float_batch(obs_batch, len(self._bins)))
        columns = self._batch_columns(obs_batch)
        flat: np.ndarray | None = None
        for d, edges in self._searched_dims32 if columns.dtype.char == "f" else self._searched_dims:
            index = edges.searchsorted(columns[d], side="right")
            if not _INTP_IS_INT64:
                index = index.astype(np.int64)
            stride = self._strides[d]
            if stride != 1:
                index *= stride
            flat = index if flat is None else np.add(flat, index, out=flat)
        return np.zeros(columns.shape[1], dtype=np.int64) if flat is None else flat

    def _index_batch_compiled(self, batch: np.ndarray) -> np.ndarray:
        """:meth:`index_batch` through :func:`~tabular_sb3.common.kernels.grid_index`."""
        index = np.empty(len(batch), dtype=np.int64)
        nan_at = kernels.grid_index(
            batch, self._low_array, self._high_array, *self._kernel_grid, index, self.clip_counts
        )
        if nan_at >= 0:
            raise nan_in_batch(*divmod(nan_at, len(self._bins)))
        return index

    def unravel(self, index: Any) -> tuple[int, ...]:
        """Per-dimension indices of a flat index (the inverse of the flattening in :meth:`index`).

        :param index: a flat index in ``[0, n_states)``.
        """
        try:
            flat = operator.index(index)
        except TypeError:
            raise TypeError(f"index must be an int, got {shown(index)}") from None
        if not 0 <= flat < self._n_states:
            raise ValueError(f"index must be in [0, {self._n_states}), got {flat}")
        out = []
        for n in reversed(self._bins):
            flat, k = divmod(flat, n)
            out.append(k)
        return tuple(reversed(out))

    def revert(self, index: Any) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of a bin: ``(lows, highs)`` float64 arrays, one value per dimension.

        The first and last bins report ``low`` and ``high`` (the finite bounds given), although they
        also hold the clipped values beyond them.

        :param index: a flat index, or a sequence of per-dimension indices.
        """
        per_dim = self._per_dim_index(index)
        lows, highs = [], []
        for (_, edges, lo, hi, n), k in zip(self._dims, per_dim, strict=True):
            lows.append(lo if k == 0 else edges[k - 1])
            highs.append(hi if k == n - 1 else edges[k])
        return np.array(lows, dtype=np.float64), np.array(highs, dtype=np.float64)

    def _per_dim_index(self, index: Any) -> tuple[int, ...]:
        if not is_sequence(index) or (isinstance(index, np.ndarray) and index.ndim == 0):
            return self.unravel(index)
        return check_cell(index, self._bins)

    def reset_clip_counts(self) -> None:
        """Set every clip count back to zero."""
        self.clip_counts[:] = 0

    def config(self) -> dict[str, Any]:
        """A plain-JSON description (numbers, strings and lists only) that :meth:`from_config` rebuilds."""
        config: dict[str, Any] = {
            "format": CONFIG_FORMAT,
            "version": CONFIG_VERSION,
            "mode": self._mode,
            "bins": list(self._bins),
            "low": list(self._low),
            "high": list(self._high),
        }
        if self._mode == "edges":
            config["edges"] = [list(e) for e in self._edge_lists]
        elif self._mode == "spacing":
            config["spacing"] = list(self._spacing or ())
            config["dtype"] = self._dtype
        return config

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> Discretizer:
        """Rebuild a grid from :meth:`config`, validating every field.

        :param config: the mapping produced by :meth:`config` (for instance after a JSON round trip).
        :raises ValueError: naming the field that is missing, unknown or invalid.
        """
        check_config(config)
        try:
            return cls(
                config["bins"],
                config["low"],
                config["high"],
                edges=config.get("edges"),
                spacing=config.get("spacing"),
                dtype=config.get("dtype"),
            )
        except (TypeError, ValueError) as error:
            raise ValueError(f"invalid Discretizer config: {error}") from error

    def __getstate__(self) -> dict[str, Any]:
        # Pickle the validated description, not the private lookup tables, so pickles survive
        # internal changes and are as small as the config.
        return {"config": self.config(), "clip_counts": self.clip_counts.tolist()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(Discretizer.from_config(state["config"]).__dict__)
        self.clip_counts = np.array(state["clip_counts"], dtype=np.int64)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Discretizer):
            return NotImplemented
        return self.config() == other.config()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Discretizer(mode={self._mode!r}, bins={self._bins}, low={self._low}, high={self._high})"
