"""The grid's parts: bounds, bins, explicit edges and the course lab's rounding grid, parsed and checked.

:class:`~tabular_sb3.common.discretizer.Discretizer` builds its lookup tables from these; each
function raises a ``TypeError`` or ``ValueError`` naming the argument it refuses.
"""

from __future__ import annotations

import itertools
import math
import operator
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from tabular_sb3.common.checks import is_int, is_real, shown

__all__ = [
    "MAX_BINS_PER_DIM",
    "MAX_STATES",
    "SPACING_DTYPES",
    "GridParts",
    "box_bounds",
    "build_grid",
    "check_cell",
    "check_order",
    "explicit_edges",
    "float32_ceiling",
    "float_list",
    "infinite_bounds_message",
    "is_sequence",
    "override_bounds",
    "parse_bins",
    "parse_bounds",
    "parse_dtype",
    "parse_edges",
    "parse_spacing",
    "per_dim",
    "scale_from_spacing",
    "spacing_grid",
    "to_float",
    "uniform_edges",
]

SPACING_DTYPES = ("float32", "float64")
# A typo such as spacing=1e-9 would otherwise try to allocate billions of edges before failing.
MAX_BINS_PER_DIM = 2**20
MAX_STATES = 2**63 - 1  # flat indices are int64 in index_batch


def is_sequence(value: object) -> bool:
    return isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, (str, bytes))


def float_list(value: object, name: str) -> list[float]:
    """A 1-D sequence of real numbers as Python floats (range checks are the caller's)."""
    if isinstance(value, np.ndarray) and value.ndim != 1:
        raise TypeError(f"{name} must be a 1-D sequence of numbers, got an array of shape {value.shape}")
    if not is_sequence(value):
        raise TypeError(f"{name} must be a 1-D sequence of numbers, got {type(value).__name__}")
    out: list[float] = []
    item: Any
    for i, item in enumerate(value):  # type: ignore[arg-type]
        if not is_real(item):
            raise TypeError(f"{name}[{i}] must be a real number, got {shown(item)}")
        out.append(to_float(item, f"{name}[{i}]"))
    return out


def to_float(value: Any, name: str) -> float:
    """A real number as a float; an int too large for one (``10**400``) is a ``ValueError``."""
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name} = {shown(value)} is too large for a float") from None


def per_dim(value: object, n_dims: int, name: str, element_ok: Any, kind: str) -> list[Any]:
    """Broadcast a scalar, or check a sequence has one entry per dimension."""
    items = [value] * n_dims if not is_sequence(value) else list(value)  # type: ignore[call-overload]
    if len(items) != n_dims:
        raise ValueError(f"{name} has {len(items)} values but there are {n_dims} dimensions")
    for i, item in enumerate(items):
        if not element_ok(item):
            where = name if not is_sequence(value) else f"{name}[{i}]"
            raise TypeError(f"{where} must be {kind}, got {shown(item)}")
    return items


def _check_finite(values: list[float], name: str) -> None:
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ValueError(f"{name}[{i}] must be finite, got {v}")


def uniform_edges(lo: float, hi: float, n: int, dim: int) -> list[float]:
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


def explicit_edges(value: object, lo: float, hi: float, dim: int) -> list[float]:
    name = f"edges[{dim}]"
    edges = float_list(value, name)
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


def scale_from_spacing(spacing: float) -> float:
    # The course lab multiplies by the integer 10, never divides by 0.1; when 1/spacing is an integer up to
    # rounding, multiplying by that exact integer reproduces its arithmetic bit for bit.
    scale = 1.0 / spacing
    nearest = round(scale)
    return float(nearest) if nearest >= 1 and math.isclose(scale, nearest, rel_tol=1e-12) else scale


_FLOAT_BITS = {"float32": (np.int32, np.uint32, 31), "float64": (np.int64, np.uint64, 63)}


def float32_ceiling(values: np.ndarray) -> np.ndarray:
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
    # Same operation order and precision as the course lab: subtract in the observation dtype, then scale
    # in float64, then round half to even.
    return np.round((x - lo).astype(np.float64) * scale)


def spacing_grid(lo: float, hi: float, spacing: float, dtype: str, dim: int) -> tuple[int, list[float]]:
    """Number of cells and the exact thresholds of the course lab's rounding grid for one dimension.

    The course lab's index ``round((x - low) * scale)`` is non-decreasing in ``x``, so cell ``k`` starts at
    the smallest value of ``dtype`` whose index is ``k``. Finding those thresholds by bisection over
    the ordered float values turns the grid into ordinary edges whose bisect lookup equals its
    arithmetic for every value of ``dtype``.
    """
    ftype = np.dtype(dtype).type
    lo_v, hi_v = ftype(lo), ftype(hi)
    scale = scale_from_spacing(spacing)
    with np.errstate(over="ignore", invalid="ignore"):
        top = float(_spacing_level(np.array([hi_v]), lo_v, scale)[0])
    if not math.isfinite(top) or top + 1 > MAX_BINS_PER_DIM:
        raise ValueError(
            f"spacing[{dim}] = {spacing!r} gives {top + 1:.3g} cells over [{lo!r}, {hi!r}], more than "
            f"the limit of {MAX_BINS_PER_DIM}"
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


def parse_bounds(low: object, high: object) -> tuple[list[float], list[float]]:
    lows, highs = float_list(low, "low"), float_list(high, "high")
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
    check_order(lows, highs, "")
    return lows, highs


def check_order(lows: list[float], highs: list[float], context: str) -> None:
    for d, (lo, hi) in enumerate(zip(lows, highs, strict=True)):
        if not lo < hi:
            raise ValueError(f"low[{d}] = {lo!r} must be less than high[{d}] = {hi!r}{context}")


def parse_bins(bins: object, n_dims: int) -> list[int]:
    if not (is_int(bins) or is_sequence(bins)):
        raise TypeError(f"bins must be an int or a sequence of ints, got {shown(bins)}")
    counts = [int(b) for b in per_dim(bins, n_dims, "bins", is_int, "an int")]
    for d, n in enumerate(counts):
        if n < 1:
            raise ValueError(f"bins[{d}] must be >= 1, got {n}")
        if n > MAX_BINS_PER_DIM:
            raise ValueError(f"bins[{d}] = {n} exceeds the limit of {MAX_BINS_PER_DIM} bins per dimension")
    return counts


def parse_edges(edges: object, lows: list[float], highs: list[float]) -> list[list[float]]:
    if not is_sequence(edges):
        raise TypeError(f"edges must be a sequence of per-dimension sequences, got {type(edges).__name__}")
    per_dim = list(edges)  # type: ignore[call-overload]
    if len(per_dim) != len(lows):
        raise ValueError(f"edges has {len(per_dim)} entries but there are {len(lows)} dimensions")
    out = [explicit_edges(e, lows[d], highs[d], d) for d, e in enumerate(per_dim)]
    for d, e in enumerate(out):
        if len(e) + 1 > MAX_BINS_PER_DIM:
            raise ValueError(f"edges[{d}] gives more than {MAX_BINS_PER_DIM} bins")
    return out


def parse_spacing(spacing: object, n_dims: int) -> list[float]:
    given = per_dim(spacing, n_dims, "spacing", is_real, "a real number")
    values = [to_float(s, f"spacing[{d}]") for d, s in enumerate(given)]
    for d, s in enumerate(values):
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"spacing[{d}] must be a finite number > 0, got {s}")
    return values


def parse_dtype(dtype: object) -> str:
    name = "float64" if dtype is None else dtype
    if isinstance(name, (type, np.dtype)):
        name = np.dtype(name).name
    if name not in SPACING_DTYPES:
        raise ValueError(f"dtype must be one of {SPACING_DTYPES}, got {shown(dtype)}")
    return str(name)


def override_bounds(box_values: list[float], given: object, name: str) -> list[float]:
    if given is None:
        return box_values
    items = per_dim(given, len(box_values), name, lambda v: v is None or is_real(v), "a number or None")
    return [box_values[d] if v is None else to_float(v, f"{name}[{d}]") for d, v in enumerate(items)]


def box_bounds(
    box_low: list[float], box_high: list[float], low: object, high: object
) -> tuple[list[float], list[float]]:
    """A box's bounds with the ``low=``/``high=`` given over them; every bound must end up finite."""
    lows, highs = override_bounds(box_low, low, "low"), override_bounds(box_high, high, "high")
    infinite = [d for d in range(len(lows)) if math.isinf(lows[d]) or math.isinf(highs[d])]
    if infinite:
        raise ValueError(infinite_bounds_message(infinite, lows, highs))
    return lows, highs


def check_cell(index: Sequence[Any], bins: Sequence[int]) -> tuple[int, ...]:
    """Per-dimension cell indices, each checked against its number of bins."""
    per_dim = [operator.index(k) for k in index]
    if len(per_dim) != len(bins):
        raise ValueError(f"index has {len(per_dim)} entries, expected {len(bins)}")
    for d, (k, n) in enumerate(zip(per_dim, bins, strict=True)):
        if not 0 <= k < n:
            raise ValueError(f"index[{d}] must be in [0, {n}), got {k}")
    return tuple(per_dim)


def infinite_bounds_message(dims: list[int], lows: list[float], highs: list[float]) -> str:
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


class GridParts(NamedTuple):
    """A grid's definition once checked: what :class:`~tabular_sb3.common.discretizer.Discretizer` stores."""

    mode: str
    lows: list[float]
    highs: list[float]
    counts: list[int]
    edges: list[list[float]]
    spacing: list[float] | None
    dtype: str | None


def build_grid(
    bins: object, lows: list[float], highs: list[float], *, edges: object, spacing: object, dtype: object
) -> GridParts:
    """Check a grid's definition (one of ``bins``, ``edges``, ``spacing``) and compute its edges."""
    n_dims = len(lows)
    if edges is not None and spacing is not None:
        raise ValueError("pass at most one of edges= and spacing=")
    if dtype is not None and spacing is None:
        raise ValueError("dtype= only applies to the spacing= grid")
    spacings: list[float] | None = None
    dtype_name: str | None = None
    if edges is not None:
        mode = "edges"
        per_dim_edges = parse_edges(edges, lows, highs)
        counts = [len(e) + 1 for e in per_dim_edges]
    elif spacing is not None:
        mode = "spacing"
        dtype_name = parse_dtype(dtype)
        spacings = parse_spacing(spacing, n_dims)
        ftype = np.dtype(dtype_name).type
        # Bounds in the arithmetic's own precision, so the config records what is really used.
        lows = [float(ftype(v)) for v in lows]
        highs = [float(ftype(v)) for v in highs]
        check_order(lows, highs, f" after conversion to {dtype_name}")
        grids = [spacing_grid(lows[d], highs[d], spacings[d], dtype_name, d) for d in range(n_dims)]
        counts = [n for n, _ in grids]
        per_dim_edges = [t for _, t in grids]
    else:
        if bins is None:
            raise ValueError("bins is required unless edges= or spacing= is given")
        mode = "uniform"
        counts = parse_bins(bins, n_dims)
        per_dim_edges = [uniform_edges(lows[d], highs[d], counts[d], d) for d in range(n_dims)]
    if bins is not None and mode != "uniform" and parse_bins(bins, n_dims) != counts:
        raise ValueError(f"bins = {shown(bins)} does not match the {mode}= grid, which has {counts} bins")
    return GridParts(mode, lows, highs, counts, per_dim_edges, spacings, dtype_name)
