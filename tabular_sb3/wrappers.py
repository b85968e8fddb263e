"""Observation discretization for tabular agents, and the course lab's CartPole reward shaping.

:class:`DiscretizeObservation` deliberately shadows :class:`gymnasium.wrappers.DiscretizeObservation`:
it takes the same positional arguments (``env, bins, multidiscrete``), produces the same spaces
(``Discrete(prod(bins))`` with row-major flattening, or ``MultiDiscrete(bins)``), keeps
``revert_observation`` with the same return convention and the attributes ``bins``, ``low``, ``high``,
``n_dims``, ``bin_edges`` and ``multidiscrete``. Where the two differ:

* Infinite bounds (CartPole's velocities) are accepted when finite ``low=``/``high=`` are given for
  those dimensions; without them the error names the dimensions and says what to pass. Gymnasium
  refuses such spaces outright.
* NaN raises ``ValueError`` naming the dimension; Gymnasium silently puts it in the top bin.
* Out-of-range values, ``+inf`` and ``-inf`` clip to the edge bins, as in Gymnasium, but every clip is
  counted per dimension in ``clip_counts`` so that a too-narrow grid shows up.
* Bins are half-open, ``[e_k, e_{k+1})``, and ``high`` belongs to the last bin exactly. Gymnasium
  clips to ``high - 1e-8``, which sends a whole range narrower than ``1e-8`` to one bin
  (Gymnasium issue #1716). Edges here are computed in float64, and a range too narrow for float64 to
  separate the edges is refused with an error.
* Besides uniform bins there are explicit per-dimension ``edges=`` and the course lab's rounding grid
  ``spacing=``, which reproduces ``np.round((obs - low) * np.array([10, 100])).astype(int)`` on
  MountainCar bit for bit.
* The grid lives in an env-free :class:`Discretizer` with a plain-JSON ``config()``, so a model file
  can record it and a vectorized env can reuse it.
* ``observation()`` is several times cheaper than Gymnasium's, and than the lab's own inline numpy
  rounding, for 2-4 dimensions: per-call numpy overhead dominates at that size, so one observation
  goes through ``tolist()`` and ``bisect`` on per-dimension Python lists of edges (the batch methods
  use numpy and agree exactly). See ``benchmarks/discretizer.py``.

:class:`EarlyTerminationPenalty` replaces the reward of a terminating step by a fixed penalty, as the
lab's CartPole code does with ``if done and steps < 200: reward = -375``.
"""

from __future__ import annotations

import itertools
import math
import operator
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ActType, ObsType

from tabular_sb3.common import kernels
from tabular_sb3.common.checks import is_int, is_real, shown

__all__ = [
    "DiscretizeObservation",
    "Discretizer",
    "EarlyTerminationPenalty",
    "describe_grid_difference",
    "find_discretizer",
    "find_wrapper_attribute",
]

_CONFIG_FORMAT = "tabular_sb3.Discretizer"
_CONFIG_VERSION = 1
_SPACING_DTYPES = ("float32", "float64")
# A typo such as spacing=1e-9 would otherwise try to allocate billions of edges before failing.
_MAX_BINS_PER_DIM = 2**20
_MAX_STATES = 2**63 - 1  # flat indices are int64 in index_batch
_INTP_IS_INT64 = np.dtype(np.intp) == np.dtype(np.int64)  # searchsorted returns intp


def _is_sequence(value: object) -> bool:
    return isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, (str, bytes))


def _float_list(value: object, name: str) -> list[float]:
    """A 1-D sequence of real numbers as Python floats (range checks are the caller's)."""
    if isinstance(value, np.ndarray) and value.ndim != 1:
        raise TypeError(f"{name} must be a 1-D sequence of numbers, got an array of shape {value.shape}")
    if not _is_sequence(value):
        raise TypeError(f"{name} must be a 1-D sequence of numbers, got {type(value).__name__}")
    out: list[float] = []
    item: Any
    for i, item in enumerate(value):  # type: ignore[arg-type]
        if not is_real(item):
            raise TypeError(f"{name}[{i}] must be a real number, got {shown(item)}")
        out.append(_float(item, f"{name}[{i}]"))
    return out


def _float(value: Any, name: str) -> float:
    """A real number as a float; an int too large for one (``10**400``) is a ``ValueError``."""
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name} = {shown(value)} is too large for a float") from None


def _per_dim(value: object, n_dims: int, name: str, element_ok: Any, kind: str) -> list[Any]:
    """Broadcast a scalar, or check a sequence has one entry per dimension."""
    items = [value] * n_dims if not _is_sequence(value) else list(value)  # type: ignore[call-overload]
    if len(items) != n_dims:
        raise ValueError(f"{name} has {len(items)} values but there are {n_dims} dimensions")
    for i, item in enumerate(items):
        if not element_ok(item):
            where = name if not _is_sequence(value) else f"{name}[{i}]"
            raise TypeError(f"{where} must be {kind}, got {shown(item)}")
    return items


def _check_finite(values: list[float], name: str) -> None:
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ValueError(f"{name}[{i}] must be finite, got {v}")


def _uniform_edges(lo: float, hi: float, n: int, dim: int) -> list[float]:
    width = hi - lo
    if not math.isfinite(width):
        raise ValueError(f"the range of dimension {dim}, [{lo!r}, {hi!r}], overflows float64")
    edges = (lo + np.arange(1, n, dtype=np.float64) * width / n).tolist()
    bounded = [lo, *edges, hi]
    if any(a >= b for a, b in itertools.pairwise(bounded)):
        raise ValueError(
            f"the range of dimension {dim}, [{lo!r}, {hi!r}] (width {width:.3g}), is too narrow for "
            f"{n} bins: their float64 edges would coincide; use fewer bins or a wider low/high"
        )
    return edges


def _explicit_edges(value: object, lo: float, hi: float, dim: int) -> list[float]:
    name = f"edges[{dim}]"
    edges = _float_list(value, name)
    _check_finite(edges, name)
    for k in range(1, len(edges)):
        if edges[k] <= edges[k - 1]:
            raise ValueError(
                f"{name} must be strictly increasing (no duplicates), but {name}[{k - 1}] = "
                f"{edges[k - 1]!r} and {name}[{k}] = {edges[k]!r}"
            )
    if edges and not lo < edges[0] <= edges[-1] < hi:
        raise ValueError(f"{name} must lie strictly inside (low[{dim}], high[{dim}]) = ({lo!r}, {hi!r})")
    return edges


def _scale_from_spacing(spacing: float) -> float:
    # The lab multiplies by the integer 10, never divides by 0.1; when 1/spacing is an integer up to
    # rounding, multiplying by that exact integer reproduces its arithmetic bit for bit.
    scale = 1.0 / spacing
    nearest = round(scale)
    return float(nearest) if nearest >= 1 and math.isclose(scale, nearest, rel_tol=1e-12) else scale


_FLOAT_BITS = {"float32": (np.int32, np.uint32, 31), "float64": (np.int64, np.uint64, 63)}


def _nan_in_batch(row: int, dim: int) -> ValueError:
    return ValueError(f"observation[{dim}] is NaN (row {row} of obs_batch)")


def _float32_ceiling(values: np.ndarray) -> np.ndarray:
    """The smallest float32 at or above each float64 value (read-only)."""
    with np.errstate(over="ignore"):
        rounded = values.astype(np.float32)
    below = rounded.astype(np.float64) < values
    rounded[below] = np.nextafter(rounded[below], np.float32(np.inf))
    rounded.flags.writeable = False
    return rounded


def _to_keys(values: np.ndarray, dtype: str) -> np.ndarray:
    """Map floats of ``dtype`` to int64 keys that sort like the floats (adjacent floats: adjacent keys)."""
    signed, _, sign_bit = _FLOAT_BITS[dtype]
    bits = values.astype(dtype).view(signed).astype(np.int64)
    magnitude = bits & ((1 << sign_bit) - 1)
    return np.where(bits >= 0, bits, -magnitude - 1)


def _from_keys(keys: np.ndarray, dtype: str) -> np.ndarray:
    _, unsigned, sign_bit = _FLOAT_BITS[dtype]
    negative = keys < 0
    magnitude = np.where(negative, -(keys + 1), keys).astype(unsigned)
    bits = np.where(negative, magnitude | unsigned(1 << sign_bit), magnitude)
    return bits.astype(unsigned).view(dtype)


def _spacing_level(x: np.ndarray, lo: np.floating, scale: float) -> np.ndarray:
    # Same operation order and precision as the lab: subtract in the observation dtype, then scale
    # in float64, then round half to even.
    return np.round((x - lo).astype(np.float64) * scale)


def _spacing_grid(lo: float, hi: float, spacing: float, dtype: str, dim: int) -> tuple[int, list[float]]:
    """Number of cells and the exact thresholds of the lab's rounding grid for one dimension.

    The lab's index ``round((x - low) * scale)`` is non-decreasing in ``x``, so cell ``k`` starts at
    the smallest value of ``dtype`` whose index is ``k``. Finding those thresholds by bisection over
    the ordered float values turns the grid into ordinary edges whose bisect lookup equals the lab's
    arithmetic for every value of ``dtype``.
    """
    ftype = np.dtype(dtype).type
    lo_v, hi_v = ftype(lo), ftype(hi)
    scale = _scale_from_spacing(spacing)
    with np.errstate(over="ignore", invalid="ignore"):
        top = float(_spacing_level(np.array([hi_v]), lo_v, scale)[0])
    if not math.isfinite(top) or top + 1 > _MAX_BINS_PER_DIM:
        raise ValueError(
            f"spacing[{dim}] = {spacing!r} gives {top + 1:.3g} cells over [{lo!r}, {hi!r}], more than "
            f"the limit of {_MAX_BINS_PER_DIM}"
        )
    n = int(top) + 1
    low_key = _to_keys(np.array([lo_v]), dtype)[0]
    below = np.full(n - 1, low_key, dtype=np.int64)  # index(below) < k
    above = np.full(n - 1, _to_keys(np.array([hi_v]), dtype)[0], dtype=np.int64)  # index(above) >= k
    wanted = np.arange(1, n, dtype=np.float64)
    while True:
        active = above > below + 1
        if not active.any():
            break
        # Overflow-free floor((below + above) / 2) for int64 keys of any sign.
        mid = (below >> 1) + (above >> 1) + (below & above & 1)
        reached = _spacing_level(_from_keys(mid, dtype), lo_v, scale) >= wanted
        above = np.where(active & reached, mid, above)
        below = np.where(active & ~reached, mid, below)
    thresholds = (_from_keys(above, dtype).astype(np.float64) + 0.0).tolist()  # + 0.0 turns -0.0 into 0.0
    if any(a >= b for a, b in itertools.pairwise(thresholds)):
        raise ValueError(
            f"spacing[{dim}] = {spacing!r} is finer than {dtype} can resolve over [{lo!r}, {hi!r}]: "
            "some cells would hold no value"
        )
    return n, thresholds


class Discretizer:
    """A rectangular grid over a box: maps an observation to per-dimension bin indices.

    It holds no environment, so a wrapper, a vectorized env or a policy can share it. Three ways to
    define the grid, one per keyword:

    * ``bins`` (an int or one int per dimension): uniform bins over ``[low, high]``, edges computed as
      ``low + k * (high - low) / bins`` in float64;
    * ``edges``: one strictly increasing sequence of interior edges per dimension, strictly inside
      ``(low, high)``; a dimension then has ``len(edges[d]) + 1`` bins;
    * ``spacing``: the course lab's rounding grid, index ``round_half_even((x - low) * (1 / spacing))``
      with ``x - low`` computed in ``dtype`` (the lab's float32) and ``round((high - low) / spacing) + 1``
      cells. The index equals the lab's expression bit for bit for every value of ``dtype``
      (``1 / spacing`` is snapped to the integer it rounds to, because the lab multiplies by 10 and
      100 rather than dividing by 0.1 and 0.01).

    Bins are half-open ``[e_k, e_{k+1})``: a value on an interior edge goes to the upper bin, and
    ``high`` itself belongs to the last bin. The one exception is the ``spacing`` grid, which, like
    the lab's ``np.round``, sends an exact ``.5`` to the even index. Values outside ``[low, high]``
    (``±inf`` included) are clipped to the edge bins and counted in ``clip_counts``; NaN raises
    ``ValueError``.

    Flat indices are row-major (the last dimension varies fastest), as in Gymnasium's wrapper and
    in ``numpy.ravel_multi_index``.

    :param bins: number of uniform bins, an int or one int per dimension; may be ``None`` when
        ``edges`` or ``spacing`` is given (if given too, it must match them).
    :param low: finite lower bound of each dimension.
    :param high: finite upper bound of each dimension, ``high[d] > low[d]``.
    :param edges: per-dimension interior edges, instead of uniform bins.
    :param spacing: per-dimension cell width of the lab's rounding grid (a scalar applies to all).
    :param dtype: ``"float32"`` or ``"float64"``, the precision of ``x - low`` in the ``spacing``
        grid (default ``"float64"``); only valid with ``spacing``.

    Example, the lab's MountainCar grid (19 x 15 cells):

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
        lows, highs = self._parse_bounds(low, high)
        n_dims = len(lows)
        if edges is not None and spacing is not None:
            raise ValueError("pass at most one of edges= and spacing=")
        if dtype is not None and spacing is None:
            raise ValueError("dtype= only applies to the spacing= grid")

        self._spacing: list[float] | None = None
        self._dtype: str | None = None
        if edges is not None:
            self._mode = "edges"
            per_dim_edges = self._parse_edges(edges, lows, highs)
            counts = [len(e) + 1 for e in per_dim_edges]
        elif spacing is not None:
            self._mode = "spacing"
            self._dtype = self._parse_dtype(dtype)
            self._spacing = self._parse_spacing(spacing, n_dims)
            ftype = np.dtype(self._dtype).type
            # Bounds in the arithmetic's own precision, so the config records what is really used.
            lows = [float(ftype(v)) for v in lows]
            highs = [float(ftype(v)) for v in highs]
            self._check_order(lows, highs, f" after conversion to {self._dtype}")
            grids = [
                _spacing_grid(lows[d], highs[d], self._spacing[d], self._dtype, d) for d in range(n_dims)
            ]
            counts = [n for n, _ in grids]
            per_dim_edges = [t for _, t in grids]
        else:
            if bins is None:
                raise ValueError("bins is required unless edges= or spacing= is given")
            self._mode = "uniform"
            counts = self._parse_bins(bins, n_dims)
            per_dim_edges = [_uniform_edges(lows[d], highs[d], counts[d], d) for d in range(n_dims)]
        if bins is not None and self._mode != "uniform" and self._parse_bins(bins, n_dims) != counts:
            raise ValueError(
                f"bins = {shown(bins)} does not match the {self._mode}= grid, which has {counts} bins"
            )
        self._finish(lows, highs, counts, per_dim_edges)

    # ----------------------------------------------------------------------------------- parsing
    @staticmethod
    def _parse_bounds(low: object, high: object) -> tuple[list[float], list[float]]:
        lows, highs = _float_list(low, "low"), _float_list(high, "high")
        if not lows:
            raise ValueError("low must have at least one dimension")
        if len(highs) != len(lows):
            raise ValueError(f"high has {len(highs)} values but low has {len(lows)}: give one per dimension")
        for name, values in (("low", lows), ("high", highs)):
            for d, v in enumerate(values):
                if math.isnan(v):
                    raise ValueError(f"{name}[{d}] is NaN")
                if math.isinf(v):
                    raise ValueError(f"{name}[{d}] is infinite; a grid needs finite bounds")
        Discretizer._check_order(lows, highs, "")
        return lows, highs

    @staticmethod
    def _check_order(lows: list[float], highs: list[float], context: str) -> None:
        for d, (lo, hi) in enumerate(zip(lows, highs, strict=True)):
            if not lo < hi:
                raise ValueError(f"low[{d}] = {lo!r} must be less than high[{d}] = {hi!r}{context}")

    @staticmethod
    def _parse_bins(bins: object, n_dims: int) -> list[int]:
        if not (is_int(bins) or _is_sequence(bins)):
            raise TypeError(f"bins must be an int or a sequence of ints, got {shown(bins)}")
        counts = [int(b) for b in _per_dim(bins, n_dims, "bins", is_int, "an int")]
        for d, n in enumerate(counts):
            if n < 1:
                raise ValueError(f"bins[{d}] must be >= 1, got {n}")
            if n > _MAX_BINS_PER_DIM:
                raise ValueError(
                    f"bins[{d}] = {n} exceeds the limit of {_MAX_BINS_PER_DIM} bins per dimension"
                )
        return counts

    @staticmethod
    def _parse_edges(edges: object, lows: list[float], highs: list[float]) -> list[list[float]]:
        if not _is_sequence(edges):
            raise TypeError(
                f"edges must be a sequence of per-dimension sequences, got {type(edges).__name__}"
            )
        per_dim = list(edges)  # type: ignore[call-overload]
        if len(per_dim) != len(lows):
            raise ValueError(f"edges has {len(per_dim)} entries but there are {len(lows)} dimensions")
        out = [_explicit_edges(e, lows[d], highs[d], d) for d, e in enumerate(per_dim)]
        for d, e in enumerate(out):
            if len(e) + 1 > _MAX_BINS_PER_DIM:
                raise ValueError(f"edges[{d}] gives more than {_MAX_BINS_PER_DIM} bins")
        return out

    @staticmethod
    def _parse_spacing(spacing: object, n_dims: int) -> list[float]:
        given = _per_dim(spacing, n_dims, "spacing", is_real, "a real number")
        values = [_float(s, f"spacing[{d}]") for d, s in enumerate(given)]
        for d, s in enumerate(values):
            if not (math.isfinite(s) and s > 0):
                raise ValueError(f"spacing[{d}] must be a finite number > 0, got {s}")
        return values

    @staticmethod
    def _parse_dtype(dtype: object) -> str:
        name = "float64" if dtype is None else dtype
        if isinstance(name, (type, np.dtype)):
            name = np.dtype(name).name
        if name not in _SPACING_DTYPES:
            raise ValueError(f"dtype must be one of {_SPACING_DTYPES}, got {shown(dtype)}")
        return str(name)

    def _finish(
        self, lows: list[float], highs: list[float], counts: list[int], edges: list[list[float]]
    ) -> None:
        if math.prod(counts) > _MAX_STATES:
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
        # One tuple per dimension keeps the per-observation loop down to local-variable lookups.
        self._dims = tuple(zip(range(len(counts)), edges, lows, highs, counts, strict=True))
        # The batch methods search only dimensions with more than one bin (a single bin is index
        # 0 for every value), and flatten with row-major strides. float32 batches are searched in
        # float32 edges rounded up (the smallest float32 >= each edge): a float32 value is >= an
        # edge exactly when it is >= that rounding, so the bins agree without converting the batch.
        searched = [d for d in range(len(counts)) if counts[d] > 1]
        self._searched_dims = tuple((d, self._edge_arrays[d]) for d in searched)
        self._searched_dims32 = tuple((d, _float32_ceiling(self._edge_arrays[d])) for d in searched)
        self._strides = tuple(math.prod(counts[d + 1 :]) for d in range(len(counts)))
        # The grid as flat arrays, for kernels.grid_index, which starts a uniform grid's search at
        # the bin its arithmetic gives.
        scales = [n / (hi - lo) for lo, hi, n in zip(lows, highs, counts, strict=True)]
        self._kernel_grid = (
            np.array(self._strides, dtype=np.int64),
            np.concatenate([*self._edge_arrays, np.zeros(0)]),
            np.cumsum([0] + [len(e) for e in self._edge_arrays]).astype(np.int64),
            np.array(scales if self._mode == "uniform" else [0.0] * len(counts)),
        )
        self.clip_counts = np.zeros(len(counts), dtype=np.int64)

    # ------------------------------------------------------------------------------ construction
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
        :param spacing: the lab's rounding grid; its arithmetic uses the box's dtype when that is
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
        lows = cls._override(box_low, low, "low")
        highs = cls._override(box_high, high, "high")
        infinite = [d for d in range(len(lows)) if math.isinf(lows[d]) or math.isinf(highs[d])]
        if infinite:
            raise ValueError(cls._infinite_bounds_message(infinite, lows, highs))
        dtype = None
        if spacing is not None:
            dtype = (
                box.dtype.name if box.dtype is not None and box.dtype.name in _SPACING_DTYPES else "float64"
            )
        return cls(bins, lows, highs, edges=edges, spacing=spacing, dtype=dtype)

    @staticmethod
    def _override(box_values: list[float], given: object, name: str) -> list[float]:
        if given is None:
            return box_values
        items = _per_dim(given, len(box_values), name, lambda v: v is None or is_real(v), "a number or None")
        return [box_values[d] if v is None else _float(v, f"{name}[{d}]") for d, v in enumerate(items)]

    @staticmethod
    def _infinite_bounds_message(dims: list[int], lows: list[float], highs: list[float]) -> str:
        def example(values: list[float], sign: float) -> str:
            shown = [f"{sign * 4.0:g}" if d in dims else f"{v:.4g}" for d, v in enumerate(values)]
            return "[" + ", ".join(shown) + "]"

        bounds = ", ".join(f"dim {d}: [{lows[d]}, {highs[d]}]" for d in dims)
        return (
            f"the observation space's bounds are infinite in dimension(s) {dims} ({bounds}), and a grid "
            f"needs finite ones: pass low= and high= with finite values for those dimensions, e.g. "
            f"low={example(lows, -1.0)}, high={example(highs, 1.0)} (choose the range your observations "
            "really reach; an entry of None keeps the box's bound, and values outside are clipped and "
            "counted in clip_counts)"
        )

    # ------------------------------------------------------------------------------- properties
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
        """The multipliers of the ``spacing`` grid (``(10.0, 100.0)`` for the lab), else ``None``."""
        return None if self._spacing is None else tuple(_scale_from_spacing(s) for s in self._spacing)

    # ---------------------------------------------------------------------------------- mapping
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

    def _float_batch(self, obs_batch: Any) -> np.ndarray:
        """The batch as a float32 or float64 array of shape ``(N, n_dims)`` (other types as float64)."""
        batch = obs_batch
        if type(batch) is not np.ndarray or batch.dtype.char not in "fd":  # float32, float64
            batch = np.asarray(obs_batch, dtype=np.float64)
        if batch.ndim != 2 or batch.shape[1] != len(self._bins):
            raise ValueError(f"obs_batch must have shape (N, {len(self._bins)}), got {batch.shape}")
        return batch

    def _batch_columns(self, obs_batch: Any) -> np.ndarray:
        """The batch as ``(n_dims, N)`` contiguous columns, after the NaN check and the clip count.

        float32 and float64 batches are used as they are: they compare and search exactly as their
        float64 conversion does. The checks reduce each dimension to its minimum and maximum, so
        the common case (nothing outside the grid) costs two reductions, and clips are counted only
        in the dimensions whose minimum or maximum crosses a bound. Every NaN is reported before
        any clip is counted, as :meth:`index` does.
        """
        batch = self._float_batch(obs_batch)
        # Vector envs often return Fortran-ordered batches, whose transpose is contiguous for free.
        columns = batch.T if batch.flags.f_contiguous else np.ascontiguousarray(batch.T)
        if len(batch) == 0:
            return columns
        lows, highs = columns.min(axis=1).tolist(), columns.max(axis=1).tolist()
        for d, (lowest, highest) in enumerate(zip(lows, highs, strict=True)):
            if lowest >= self._low[d] and highest <= self._high[d]:
                continue  # the common case; NaN fails both comparisons and lands below
            if lowest != lowest or highest != highest:  # a NaN makes the minimum and maximum NaN
                rows, dims = np.nonzero(np.isnan(batch))
                raise _nan_in_batch(int(rows[0]), int(dims[0]))
        for d, (lowest, highest) in enumerate(zip(lows, highs, strict=True)):
            # numpy float64 bounds, not Python floats: numpy would round a Python float to a float32
            # batch's precision before comparing.
            if lowest < self._low[d]:
                self.clip_counts[d] += np.count_nonzero(columns[d] < self._low_array[d])
            if highest > self._high[d]:
                self.clip_counts[d] += np.count_nonzero(columns[d] > self._high_array[d])
        return columns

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
            return self._index_batch_compiled(self._float_batch(obs_batch))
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
        """:meth:`index_batch` through :func:`~tabular_sb3.kernels.grid_index`."""
        index = np.empty(len(batch), dtype=np.int64)
        nan_at = kernels.grid_index(
            batch, self._low_array, self._high_array, *self._kernel_grid, index, self.clip_counts
        )
        if nan_at >= 0:
            raise _nan_in_batch(*divmod(nan_at, len(self._bins)))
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
        if not _is_sequence(index) or (isinstance(index, np.ndarray) and index.ndim == 0):
            return self.unravel(index)
        per_dim = [operator.index(k) for k in index]
        if len(per_dim) != len(self._bins):
            raise ValueError(f"index has {len(per_dim)} entries, expected {len(self._bins)}")
        for d, (k, n) in enumerate(zip(per_dim, self._bins, strict=True)):
            if not 0 <= k < n:
                raise ValueError(f"index[{d}] must be in [0, {n}), got {k}")
        return tuple(per_dim)

    def reset_clip_counts(self) -> None:
        """Set every clip count back to zero."""
        self.clip_counts[:] = 0

    # ------------------------------------------------------------------------ config and pickle
    def config(self) -> dict[str, Any]:
        """A plain-JSON description (numbers, strings and lists only) that :meth:`from_config` rebuilds."""
        config: dict[str, Any] = {
            "format": _CONFIG_FORMAT,
            "version": _CONFIG_VERSION,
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

    _CONFIG_FIELDS = {
        "uniform": {"format", "version", "mode", "bins", "low", "high"},
        "edges": {"format", "version", "mode", "bins", "low", "high", "edges"},
        "spacing": {"format", "version", "mode", "bins", "low", "high", "spacing", "dtype"},
    }

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> Discretizer:
        """Rebuild a grid from :meth:`config`, validating every field.

        :param config: the mapping produced by :meth:`config` (for instance after a JSON round trip).
        :raises ValueError: naming the field that is missing, unknown or invalid.
        """
        if not isinstance(config, Mapping):
            raise ValueError(f"config must be a mapping, got {type(config).__name__}")
        if config.get("format") != _CONFIG_FORMAT:
            raise ValueError(
                f"config field 'format' must be {_CONFIG_FORMAT!r}, got {shown(config.get('format'))}"
            )
        if config.get("version") != _CONFIG_VERSION:
            raise ValueError(
                f"config field 'version' must be {_CONFIG_VERSION}, got {shown(config.get('version'))}"
            )
        mode = config.get("mode")
        if mode not in cls._CONFIG_FIELDS:
            raise ValueError(
                f"config field 'mode' must be one of {sorted(cls._CONFIG_FIELDS)}, got {shown(mode)}"
            )
        expected = cls._CONFIG_FIELDS[mode]
        missing, unknown = sorted(expected - set(config)), sorted(set(config) - expected)
        if missing or unknown:
            raise ValueError(
                f"config for mode {mode!r}: missing field(s) {missing}, unknown field(s) {shown(unknown)}"
            )
        for name in ("bins", "low", "high", "edges", "spacing"):
            if name in config and not isinstance(config[name], list):
                raise ValueError(f"config field {name!r} must be a list, got {type(config[name]).__name__}")
        if "dtype" in config and not isinstance(config["dtype"], str):
            raise ValueError(f"config field 'dtype' must be a string, got {shown(config['dtype'])}")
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


class DiscretizeObservation(
    gym.ObservationWrapper[Any, ActType, ObsType],
    gym.utils.RecordConstructorArgs,
):
    """Discretizes a Box observation into ``Discrete(prod(bins))`` or ``MultiDiscrete(bins)``.

    A superset of, and a drop-in for, :class:`gymnasium.wrappers.DiscretizeObservation`, which it
    shadows; the module docstring lists the differences (infinite bounds with ``low=``/``high=``, NaN
    raises, clipping is counted, exact half-open bins without #1716's collapse, explicit edges and the
    lab's rounding grid, a JSON ``config()``, and a cheaper ``observation()``). The grid itself is the
    :class:`Discretizer` in ``discretizer``. Under a ``SubprocVecEnv`` the counts live in the worker:
    read them with ``vec_env.get_attr("clip_counts")``.

    :param env: the environment, whose observation space must be a ``gymnasium.spaces.Box``.
    :param bins: uniform bins, an int or one int per dimension; may be ``None`` when ``edges`` or
        ``spacing`` is given.
    :param multidiscrete: if True, observations are int64 arrays of per-dimension indices in
        ``MultiDiscrete(bins)``; otherwise flat row-major ints in ``Discrete(prod(bins))``.
    :param low: finite lower bounds replacing the box's, a scalar or one per dimension (``None``
        entries keep the box's); required for unbounded dimensions.
    :param high: as ``low``, for the upper bounds.
    :param edges: per-dimension interior edges, strictly increasing and inside ``(low, high)``.
    :param spacing: cell widths of the course lab's rounding grid, ``round((obs - low) / spacing)``
        computed exactly like the lab (in the box's dtype, then float64).

    The lab's MountainCar grid and a uniform CartPole grid with bounds for its velocities:

    >>> import gymnasium as gym
    >>> env = DiscretizeObservation(gym.make("MountainCar-v0"), spacing=(0.1, 0.01))
    >>> env.observation_space, env.discretizer.bins
    (Discrete(285), (19, 15))
    >>> obs, _ = env.reset(seed=42)
    >>> obs, env.discretizer.unravel(obs)
    (127, (8, 7))
    >>> env = DiscretizeObservation(
    ...     gym.make("CartPole-v1"), 20, low=[-4.8, -4.0, -0.418, -4.0], high=[4.8, 4.0, 0.418, 4.0]
    ... )
    >>> env.observation_space
    Discrete(160000)
    >>> obs, _ = env.reset(seed=0)
    >>> env.discretizer.unravel(obs)
    (10, 9, 8, 9)
    >>> env.clip_counts.tolist()
    [0, 0, 0, 0]
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        bins: int | Sequence[int] | None = None,
        multidiscrete: bool = False,
        *,
        low: float | Sequence[float | None] | np.ndarray | None = None,
        high: float | Sequence[float | None] | np.ndarray | None = None,
        edges: Sequence[Sequence[float]] | None = None,
        spacing: float | Sequence[float] | None = None,
    ) -> None:
        if not isinstance(multidiscrete, (bool, np.bool_)):
            raise TypeError(f"multidiscrete must be a bool, got {shown(multidiscrete)}")
        gym.utils.RecordConstructorArgs.__init__(
            self, bins=bins, multidiscrete=multidiscrete, low=low, high=high, edges=edges, spacing=spacing
        )
        gym.ObservationWrapper.__init__(self, env)
        try:
            self.discretizer = Discretizer.from_box(
                env.observation_space, bins, low=low, high=high, edges=edges, spacing=spacing
            )
        except TypeError as error:
            if isinstance(env.observation_space, spaces.Box):
                raise
            raise TypeError(
                f"DiscretizeObservation needs a Box observation space, got {env.observation_space}"
            ) from error
        self.multidiscrete = bool(multidiscrete)
        grid_bins = np.array(self.discretizer.bins, dtype=np.int64)
        self.observation_space: spaces.Space[Any] = (
            spaces.MultiDiscrete(grid_bins)
            if self.multidiscrete
            else spaces.Discrete(self.discretizer.n_states)
        )
        box_dtype = env.observation_space.dtype
        self._revert_dtype = box_dtype if box_dtype is not None and box_dtype.kind == "f" else np.float64

    # Gymnasium's attribute names, so code written against its wrapper keeps working.
    @property
    def bins(self) -> np.ndarray:
        """Number of bins per dimension (Gymnasium's attribute)."""
        return np.array(self.discretizer.bins, dtype=np.int64)

    @property
    def low(self) -> np.ndarray:
        """The grid's lower bounds, the box's or the ``low=`` given (Gymnasium's attribute)."""
        return np.array(self.discretizer.low, dtype=np.float64)

    @property
    def high(self) -> np.ndarray:
        """The grid's upper bounds, the box's or the ``high=`` given (Gymnasium's attribute)."""
        return np.array(self.discretizer.high, dtype=np.float64)

    @property
    def n_dims(self) -> int:
        """Number of dimensions (Gymnasium's attribute)."""
        return self.discretizer.n_dims

    @property
    def bin_edges(self) -> list[np.ndarray]:
        """Interior edges per dimension (Gymnasium's attribute)."""
        return list(self.discretizer.edges)

    @property
    def clip_counts(self) -> np.ndarray:
        """Per-dimension number of values clipped so far (outside ``[low, high]``, ``±inf`` included)."""
        return self.discretizer.clip_counts

    def config(self) -> dict[str, Any]:
        """The grid's plain-JSON config plus ``"output"``: ``"discrete"`` or ``"multidiscrete"``."""
        return {**self.discretizer.config(), "output": "multidiscrete" if self.multidiscrete else "discrete"}

    @staticmethod
    def check_config(config: Any) -> Discretizer:
        """Validate a :meth:`config` mapping (``ValueError`` naming the field) and return its grid."""
        if not isinstance(config, Mapping) or config.get("output") not in ("discrete", "multidiscrete"):
            raise ValueError("a DiscretizeObservation config needs 'output': 'discrete' or 'multidiscrete'")
        return Discretizer.from_config({key: value for key, value in config.items() if key != "output"})

    @classmethod
    def from_config(cls, env: gym.Env, config: Mapping[str, Any]) -> DiscretizeObservation:
        """Wrap ``env`` with the grid described by :meth:`config` (as stored in model files).

        :param env: the environment, with the Box space the config was made for
        :param config: the mapping :meth:`config` returned
        :return: the wrapper
        """
        grid, arguments = cls.rebuild_arguments(config)
        wrapper = cls(env, **arguments)
        if wrapper.discretizer != grid:
            raise ValueError(f"the config's grid does not fit {env.observation_space}: {config}")
        return wrapper

    @staticmethod
    def rebuild_arguments(config: Mapping[str, Any]) -> tuple[Discretizer, dict[str, Any]]:
        """The grid of a :meth:`config`, checked, and the constructor keywords that rebuild it.

        :param config: the mapping :meth:`config` returned
        :return: the grid and the keywords (``bins``, ``multidiscrete``, bounds, edges or spacing)
        """
        grid = DiscretizeObservation.check_config(config)
        arguments: dict[str, Any] = {
            "bins": list(grid.bins) if grid.mode == "uniform" else None,
            "multidiscrete": config["output"] == "multidiscrete",
            "low": list(grid.low),
            "high": list(grid.high),
        }
        if grid.mode == "edges":
            arguments["edges"] = [edge.tolist() for edge in grid.edges]
        elif grid.mode == "spacing":
            arguments["spacing"] = config["spacing"]
        return grid, arguments

    def observation(self, observation: ObsType) -> Any:
        """The bin of ``observation``: an int, or an int64 array with ``multidiscrete=True``.

        :param observation: a Box observation; out-of-range values are clipped and counted.
        :raises ValueError: if a value is NaN.
        """
        if self.multidiscrete:
            return np.array(self.discretizer.indices(observation), dtype=np.int64)
        return self.discretizer.index(observation)

    def revert_observation(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """The bounds ``(lows, highs)`` of the bin ``obs``, in the box's dtype, as Gymnasium returns them.

        :param obs: a flat index, or an array of per-dimension indices with ``multidiscrete=True``.
        """
        index = np.asarray(obs, dtype=np.int64).tolist() if self.multidiscrete else obs
        lows, highs = self.discretizer.revert(index)
        return lows.astype(self._revert_dtype), highs.astype(self._revert_dtype)


class EarlyTerminationPenalty(
    gym.Wrapper[ObsType, ActType, ObsType, ActType],
    gym.utils.RecordConstructorArgs,
):
    """Replaces the reward of the step that ends an episode early by a fixed ``penalty``.

    This is the course lab's CartPole shaping, ``if done and steps < 200: reward = -375``, which makes
    dropping the pole far worse than any +1 reward. There ``steps`` counts the steps *before* the
    current one, so on CartPole-v0 (200-step limit) the 200th step, a time-limit truncation, is
    penalised too: ``penalize_truncation=True`` reproduces that. The default penalises only
    ``terminated`` steps, the usual reading, since a truncated episode did not fail. (The lab's
    ``steps < 200`` also exempts terminations after step 200, which only matters for limits above
    200, e.g. CartPole-v1's 500; that cut-off is not reproduced.) Wrap a ``Monitor`` *inside* this
    wrapper to log unshaped episode returns.

    :param env: the environment.
    :param penalty: the reward of a penalised step, a finite number (default -375.0, the lab's).
    :param penalize_truncation: also penalise a step that ends the episode by truncation.

    >>> import gymnasium as gym
    >>> env = EarlyTerminationPenalty(gym.make("CartPole-v1"))
    >>> _ = env.reset(seed=0)
    >>> terminated, rewards = False, []
    >>> while not terminated:  # always push right: the pole falls within a few steps
    ...     _, reward, terminated, _, _ = env.step(1)
    ...     rewards.append(reward)
    >>> rewards[0], rewards[-1]
    (1.0, -375.0)
    """

    def __init__(
        self, env: gym.Env[ObsType, ActType], penalty: float = -375.0, penalize_truncation: bool = False
    ):
        if not is_real(penalty):
            raise TypeError(f"penalty must be a real number, got {shown(penalty)}")
        if not math.isfinite(_float(penalty, "penalty")):
            raise ValueError(f"penalty must be finite, got {shown(penalty)}")
        if not isinstance(penalize_truncation, (bool, np.bool_)):
            raise TypeError(f"penalize_truncation must be a bool, got {shown(penalize_truncation)}")
        gym.utils.RecordConstructorArgs.__init__(
            self, penalty=penalty, penalize_truncation=penalize_truncation
        )
        gym.Wrapper.__init__(self, env)
        self.penalty = float(penalty)
        self.penalize_truncation = bool(penalize_truncation)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env; the reward becomes ``penalty`` if the step terminates (or truncates, if asked).

        :param action: the action, passed through unchanged.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or (truncated and self.penalize_truncation):
            reward = self.penalty
        return obs, reward, terminated, truncated, info


def find_discretizer(env: Any) -> Discretizer | None:
    """The :class:`Discretizer` of the first :class:`DiscretizeObservation` inside ``env``, if any.

    :param env: a Gymnasium env (with wrappers) or an SB3 ``VecEnv`` (its first env is read)
    :return: the grid, or None when no ``DiscretizeObservation`` wraps the env
    """
    found = find_wrapper_attribute(env, DiscretizeObservation, "discretizer")
    return found if isinstance(found, Discretizer) else None


def find_wrapper_attribute(env: Any, wrapper_type: type, attribute: str) -> Any:
    """``attribute`` of the first ``wrapper_type`` wrapper inside ``env``, or None.

    :param env: a Gymnasium env (with wrappers) or an SB3 ``VecEnv`` (its first env is read, also
        across processes, where only the attribute's name can be asked for)
    :param wrapper_type: the wrapper class to look for
    :param attribute: the wrapper's attribute to return
    :return: the attribute's value, or None when no such wrapper wraps the env
    """
    if hasattr(env, "has_attr") and hasattr(env, "num_envs"):  # an SB3 VecEnv, maybe in subprocesses
        return env.get_attr(attribute, indices=[0])[0] if env.has_attr(attribute) else None
    while env is not None:
        if isinstance(env, wrapper_type):
            return getattr(env, attribute)
        env = getattr(env, "env", None)
    return None


def describe_grid_difference(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> str:
    """Name the fields in which two grid configs differ, e.g. ``"low: [-1.2, -0.07] != [-1.0, -0.07]"``."""
    keys = sorted((set(expected) | set(actual)) - {"output"})
    return "; ".join(
        f"{key}: {expected.get(key)!r} != {actual.get(key)!r}"
        for key in keys
        if expected.get(key) != actual.get(key)
    )
