"""The grid's batch input: a batch as float columns, NaN refused, values outside the grid counted."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tabular_sb3.common.grid import float32_ceiling

__all__ = ["batch_columns", "float_batch", "kernel_grid", "nan_in_batch", "searched_edges"]


def nan_in_batch(row: int, dim: int) -> ValueError:
    """The error for a NaN at ``obs_batch[row, dim]``."""
    return ValueError(f"observation[{dim}] is NaN (row {row} of obs_batch)")


def float_batch(obs_batch: Any, n_dims: int) -> np.ndarray:
    """The batch as a float32 or float64 array of shape ``(N, n_dims)`` (other types as float64)."""
    batch = obs_batch
    if type(batch) is not np.ndarray or batch.dtype.char not in "fd":  # float32, float64
        batch = np.asarray(obs_batch, dtype=np.float64)
    if batch.ndim != 2 or batch.shape[1] != n_dims:
        raise ValueError(f"obs_batch must have shape (N, {n_dims}), got {batch.shape}")
    return batch


def batch_columns(
    obs_batch: Any,
    low: Sequence[float],
    high: Sequence[float],
    low_array: np.ndarray,
    high_array: np.ndarray,
    clip_counts: np.ndarray,
) -> np.ndarray:
    """The batch as ``(n_dims, N)`` contiguous columns, after the NaN check; clips add to ``clip_counts``.

    float32 and float64 batches are used as they are: they compare and search exactly as their
    float64 conversion does. Each dimension is reduced to its minimum and maximum first, so clips
    are counted only where one crosses a bound. Every NaN is reported before any clip is counted,
    as the one-observation lookups do.
    """
    batch = float_batch(obs_batch, len(low))
    # Vector envs often return Fortran-ordered batches, whose transpose is contiguous for free.
    columns = batch.T if batch.flags.f_contiguous else np.ascontiguousarray(batch.T)
    if len(batch) == 0:
        return columns
    lows, highs = columns.min(axis=1).tolist(), columns.max(axis=1).tolist()
    for d, (lowest, highest) in enumerate(zip(lows, highs, strict=True)):
        if lowest >= low[d] and highest <= high[d]:
            continue  # the common case; NaN fails both comparisons and lands below
        if lowest != lowest or highest != highest:  # a NaN makes the minimum and maximum NaN
            rows, dims = np.nonzero(np.isnan(batch))
            raise nan_in_batch(int(rows[0]), int(dims[0]))
    for d, (lowest, highest) in enumerate(zip(lows, highs, strict=True)):
        # numpy float64 bounds, not Python floats: numpy would round a Python float to a float32
        # batch's precision before comparing.
        if lowest < low[d]:
            clip_counts[d] += np.count_nonzero(columns[d] < low_array[d])
        if highest > high[d]:
            clip_counts[d] += np.count_nonzero(columns[d] > high_array[d])
    return columns


def searched_edges(
    edge_arrays: Sequence[np.ndarray],
) -> tuple[tuple[tuple[int, np.ndarray], ...], tuple[tuple[int, np.ndarray], ...]]:
    """The ``(dimension, edges)`` pairs a batch is searched in, for float64 and for float32 batches.

    Only dimensions with more than one bin are searched (a single bin is index 0 for every value).
    float32 batches are searched in the float32 edges rounded up (the smallest float32 >= each
    edge): a float32 value is >= an edge exactly when it is >= that rounding, so the bins agree
    without converting the batch.
    """
    searched = [d for d, edges in enumerate(edge_arrays) if len(edges) > 0]
    return (
        tuple((d, edge_arrays[d]) for d in searched),
        tuple((d, float32_ceiling(edge_arrays[d])) for d in searched),
    )


def kernel_grid(
    strides: Sequence[int],
    edge_arrays: Sequence[np.ndarray],
    lows: Sequence[float],
    highs: Sequence[float],
    uniform: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The grid as flat arrays for :func:`~tabular_sb3.common.kernels.grid_index`.

    A uniform grid also gets its scales, so the kernel starts its search at the bin its arithmetic
    gives.
    """
    counts = [len(edges) + 1 for edges in edge_arrays]
    scales = [n / (hi - lo) for lo, hi, n in zip(lows, highs, counts, strict=True)]
    return (
        np.array(strides, dtype=np.int64),
        np.concatenate([*edge_arrays, np.zeros(0)]),
        np.cumsum([0] + [len(e) for e in edge_arrays]).astype(np.int64),
        np.array(scales if uniform else [0.0] * len(counts)),
    )
