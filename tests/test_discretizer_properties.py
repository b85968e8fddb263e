"""Property tests of Discretizer: range, monotonicity, edges, clipping, NaN, batch agreement, #1716."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tabular_sb3.common.discretizer import Discretizer

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def grids(draw: st.DrawFn, max_dims: int = 3) -> Discretizer:
    """A uniform or explicit-edges grid with 1..max_dims dimensions."""
    n_dims = draw(st.integers(1, max_dims))
    lows = [draw(finite) for _ in range(n_dims)]
    widths = [draw(st.floats(1e-3, 1e3)) for _ in range(n_dims)]
    highs = [lo + w for lo, w in zip(lows, widths, strict=True)]
    if draw(st.booleans()):
        return Discretizer(draw(st.lists(st.integers(1, 12), min_size=n_dims, max_size=n_dims)), lows, highs)
    edges = []
    for lo, hi in zip(lows, highs, strict=True):
        inside = st.floats(lo, hi, exclude_min=True, exclude_max=True)
        edges.append(sorted(set(draw(st.lists(inside, max_size=6)))))
    return Discretizer(None, lows, highs, edges=edges)


def values_for(grid: Discretizer, dim: int) -> st.SearchStrategy[float]:
    """Values in and around one dimension's range, with its bounds, edges and the infinities."""
    lo, hi = grid.low[dim], grid.high[dim]
    span = hi - lo
    special = [lo, hi, -math.inf, math.inf, *grid.edges[dim].tolist()]
    return st.one_of(st.floats(lo - span, hi + span), st.sampled_from(special))


@st.composite
def grid_and_obs(draw: st.DrawFn) -> tuple[Discretizer, list[float]]:
    grid = draw(grids())
    return grid, [draw(values_for(grid, d)) for d in range(grid.n_dims)]


@SETTINGS
@given(grid_and_obs())
def test_every_observation_maps_inside_the_space(case):
    grid, obs = case
    per_dim = grid.indices(np.array(obs))
    assert all(0 <= k < n for k, n in zip(per_dim, grid.bins, strict=True))
    flat = grid.index(np.array(obs))
    assert 0 <= flat < grid.n_states
    assert flat == np.ravel_multi_index(per_dim, grid.bins)
    assert grid.unravel(flat) == per_dim


@SETTINGS
@given(grid_and_obs(), st.data())
def test_mapping_is_monotone_in_each_dimension(case, data):
    grid, obs = case
    dim = data.draw(st.integers(0, grid.n_dims - 1))
    larger = list(obs)
    larger[dim] = data.draw(values_for(grid, dim).filter(lambda v: v >= obs[dim]))
    before, after = grid.indices(np.array(obs)), grid.indices(np.array(larger))
    assert after[dim] >= before[dim]
    assert [k for d, k in enumerate(after) if d != dim] == [k for d, k in enumerate(before) if d != dim]


@SETTINGS
@given(grids())
def test_interior_edges_map_to_the_upper_bin(grid):
    for dim, edges in enumerate(grid.edges):
        obs = list(grid.low)
        for k, edge in enumerate(edges.tolist(), start=1):
            obs[dim] = edge
            assert grid.indices(obs)[dim] == k
            obs[dim] = math.nextafter(edge, -math.inf)
            assert grid.indices(obs)[dim] == k - 1
        obs[dim] = grid.high[dim]
        assert grid.indices(obs)[dim] == grid.bins[dim] - 1  # high belongs to the last bin
    assert grid.clip_counts.sum() == 0


@SETTINGS
@given(grids(), st.data())
def test_out_of_range_values_clip_to_the_edge_bins_and_are_counted(grid, data):
    dim = data.draw(st.integers(0, grid.n_dims - 1))
    lo, hi = grid.low[dim], grid.high[dim]
    below = data.draw(st.one_of(st.just(-math.inf), st.floats(max_value=lo, exclude_max=True)))
    above = data.draw(st.one_of(st.just(math.inf), st.floats(min_value=hi, exclude_min=True)))
    obs = list(grid.low)
    obs[dim] = below
    assert grid.indices(obs)[dim] == 0
    obs[dim] = above
    assert grid.indices(obs)[dim] == grid.bins[dim] - 1
    expected = np.zeros(grid.n_dims, dtype=np.int64)
    expected[dim] = 2
    np.testing.assert_array_equal(grid.clip_counts, expected)


@SETTINGS
@given(grid_and_obs(), st.data())
def test_nan_raises_naming_the_dimension(case, data):
    grid, obs = case
    dim = data.draw(st.integers(0, grid.n_dims - 1))
    obs[dim] = math.nan
    with pytest.raises(ValueError, match=rf"observation\[{dim}\] is NaN"):
        grid.index(obs)
    with pytest.raises(ValueError, match=rf"observation\[{dim}\] is NaN"):
        grid.indices(obs)
    with pytest.raises(ValueError, match=rf"observation\[{dim}\] is NaN"):
        grid.index_batch(np.array([obs]))


@SETTINGS
@given(grids(), st.data(), st.sampled_from([np.float32, np.float64]))
def test_batch_equals_single_row_by_row(grid, data, dtype):
    rows = data.draw(
        st.lists(st.tuples(*(values_for(grid, d) for d in range(grid.n_dims))), min_size=0, max_size=20)
    )
    batch = np.array(rows, dtype=dtype).reshape(len(rows), grid.n_dims)
    single, batched = copy.deepcopy(grid), copy.deepcopy(grid)
    expected = [single.index(row) for row in batch]
    flat = batched.index_batch(batch)
    assert flat.dtype == np.int64
    np.testing.assert_array_equal(flat, np.array(expected, dtype=np.int64))
    np.testing.assert_array_equal(batched.clip_counts, single.clip_counts)
    expected_per_dim = [single.indices(row) for row in batch]
    np.testing.assert_array_equal(
        batched.indices_batch(batch), np.array(expected_per_dim, dtype=np.int64).reshape(-1, grid.n_dims)
    )
    np.testing.assert_array_equal(batched.clip_counts, single.clip_counts)


@SETTINGS
@given(
    st.floats(-1e7, 1e7),
    st.floats(1e-12, 1e-3),
    st.integers(2, 16),
)
def test_narrow_ranges_keep_distinct_values_distinct(low, width, bins):
    """Gymnasium #1716: a narrow range must not collapse into one bin; a hopeless one is refused."""
    high = low + width
    assume(high > low)
    refusal = None
    try:
        grid = Discretizer(bins, [low], [high])
    except ValueError as error:
        refusal = str(error)
    if refusal is not None:
        assert "too narrow" in refusal
        # Refused only when float64 really cannot separate bins + 1 boundaries across the range.
        ulps = (high - low) / math.ulp(max(abs(low), abs(high)))
        assert ulps < 4 * bins
        return
    points = [low, *grid.edges[0].tolist()]
    assert len(set(points)) == bins
    assert [grid.index([p]) for p in points] == list(range(bins))
    assert grid.index([high]) == bins - 1


@st.composite
def spacing_grids(draw: st.DrawFn) -> tuple[Discretizer, np.ndarray, float, str]:
    dtype = draw(st.sampled_from(["float32", "float64"]))
    ftype = np.dtype(dtype).type
    spacing = draw(st.one_of(st.sampled_from([0.1, 0.01, 0.05, 0.25, 0.3, 1 / 3]), st.floats(1e-3, 10)))
    low = ftype(draw(st.floats(-100, 100)))
    high = ftype(low + spacing * draw(st.floats(0.6, 300)))
    assume(high > low)
    grid = Discretizer(None, [float(low)], [float(high)], spacing=spacing, dtype=dtype)
    return grid, low, spacing, dtype


@SETTINGS
@given(spacing_grids(), st.data())
def test_spacing_grid_equals_the_rounding_formula(case, data):
    grid, low, spacing, dtype = case
    ftype = np.dtype(dtype).type
    scale = grid.scale[0]
    nearest = round(1 / spacing)
    assert scale == (nearest if math.isclose(1 / spacing, nearest, rel_tol=1e-12) else 1 / spacing)
    high = ftype(grid.high[0])
    # The formula's own cell count, as the lab computes num_states.
    assert grid.bins[0] == int(np.round(np.float64(high - low) * scale)) + 1
    drawn = data.draw(st.lists(st.floats(float(low), float(high), width=32 if dtype == "float32" else 64)))
    # The thresholds and their lower neighbours are where an off-by-one would show.
    around_edges = [np.nextafter(ftype(e), ftype(-np.inf)) for e in grid.edges[0]] + list(grid.edges[0])
    xs = np.array([*drawn, *around_edges, low, high], dtype=dtype)
    expected = np.round((xs - low).astype(np.float64) * scale).astype(np.int64)
    np.testing.assert_array_equal(grid.index_batch(xs[:, None]), expected)
    assert [grid.index(x[None]) for x in xs] == expected.tolist()
