"""Tests of tabular_sb3.common.wrappers: the lab grid, validation, spaces, pickling and the reward wrapper."""

from __future__ import annotations

import doctest
import json
import pickle
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import DiscretizeObservation as GymDiscretizeObservation
from stable_baselines3.common.vec_env import SubprocVecEnv

from tabular_sb3.common import discretizer, wrappers
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.wrappers import DiscretizeObservation, EarlyTerminationPenalty

CARTPOLE_LOW = [-4.8, -4.0, -0.418, -4.0]
CARTPOLE_HIGH = [4.8, 4.0, 0.418, 4.0]
LAB_SCALE = np.array([10, 100])


def lab_discretize_state(state: np.ndarray, env_low: np.ndarray) -> np.ndarray:
    """The course lab's MountainCar discretize_state, verbatim."""
    state_adj = (state - env_low) * np.array([10, 100])
    return np.round(state_adj, 0).astype(int)


def mountaincar_low_high() -> tuple[np.ndarray, np.ndarray]:
    space = gym.make("MountainCar-v0").observation_space
    return space.low, space.high


def lab_grid() -> Discretizer:
    return Discretizer.from_box(gym.make("MountainCar-v0").observation_space, spacing=(0.1, 0.01))


def make_env(env_id: str, **kwargs: Any) -> DiscretizeObservation:
    if env_id == "CartPole-v1":
        kwargs.setdefault("low", CARTPOLE_LOW)
        kwargs.setdefault("high", CARTPOLE_HIGH)
    if "spacing" not in kwargs and "edges" not in kwargs:
        kwargs.setdefault("bins", 6)
    return DiscretizeObservation(gym.make(env_id), **kwargs)


def float32_between(low: np.float32, offset: float) -> np.float32:
    """A float32 x with float32(x - low) == offset, searching the float32 neighbours of low + offset."""
    x = np.float32(low + np.float32(offset))
    for _ in range(64):
        d = np.float32(x - low)
        if d == np.float32(offset):
            return x
        x = np.nextafter(x, np.float32(np.inf) if d < offset else np.float32(-np.inf))
    raise AssertionError(f"no float32 x with x - low == {offset}")


# --------------------------------------------------------------------------------- the lab grid
def test_lab_grid_shape_matches_lab_num_states():
    low, high = mountaincar_low_high()
    num_states = np.round((high - low) * LAB_SCALE, 0).astype(int) + 1
    env = DiscretizeObservation(gym.make("MountainCar-v0"), spacing=(0.1, 0.01))
    assert num_states.tolist() == [19, 15]
    assert env.discretizer.bins == (19, 15)
    assert env.observation_space == gym.spaces.Discrete(19 * 15)
    md = DiscretizeObservation(gym.make("MountainCar-v0"), spacing=(0.1, 0.01), multidiscrete=True)
    assert md.observation_space == gym.spaces.MultiDiscrete([19, 15])


def test_lab_grid_equals_lab_function_on_random_observations():
    low, high = mountaincar_low_high()
    rng = np.random.default_rng(1234)
    observations = rng.uniform(low, high, size=(20_000, 2)).astype(np.float32)
    grid = lab_grid()
    expected = np.array([lab_discretize_state(obs, low) for obs in observations])
    ours = np.array([grid.indices(obs) for obs in observations])
    np.testing.assert_array_equal(ours, expected)
    np.testing.assert_array_equal(grid.indices_batch(observations), expected)
    np.testing.assert_array_equal(grid.index_batch(observations), expected[:, 0] * 15 + expected[:, 1])
    assert grid.clip_counts.tolist() == [0, 0]


def test_lab_grid_equals_lab_function_through_the_wrapper():
    env = DiscretizeObservation(gym.make("MountainCar-v0"), spacing=(0.1, 0.01), multidiscrete=True)
    raw = gym.make("MountainCar-v0")
    low = raw.observation_space.low
    obs, _ = raw.reset(seed=3)
    raw.action_space.seed(3)
    for _ in range(300):
        np.testing.assert_array_equal(env.observation(obs), lab_discretize_state(obs, low))
        obs, *_ = raw.step(raw.action_space.sample())


@pytest.mark.parametrize(
    ("dim", "offset", "lab_index"),
    # (x - low) * scale lands exactly on k + 0.5; round half to even decides, in both directions.
    [(0, 0.25, 2), (0, 0.75, 8), (0, 1.25, 12), (0, 1.75, 18), (1, 0.125, 12)],
)
def test_lab_grid_exact_half_boundaries_round_half_to_even(dim, offset, lab_index):
    low, _ = mountaincar_low_high()
    obs = (low + np.array([0.3, 0.03], dtype=np.float32)).astype(np.float32)
    obs[dim] = float32_between(low[dim], offset)
    assert (np.float32(obs[dim] - low[dim]) * LAB_SCALE[dim]) % 1 == 0.5  # really on a .5 boundary
    expected = lab_discretize_state(obs, low)
    assert expected[dim] == lab_index
    grid = lab_grid()
    assert grid.indices(obs) == tuple(expected.tolist())
    assert grid.indices_batch(obs[None])[0].tolist() == expected.tolist()


def test_lab_grid_edges_are_the_exact_float32_thresholds():
    # With a monotone index, agreeing on every threshold and on the float32 just below it proves
    # agreement on every float32 in [low, high].
    low, _ = mountaincar_low_high()
    grid = lab_grid()
    for dim in range(2):
        for k, edge in enumerate(grid.edges[dim], start=1):
            at = low.copy()
            at[dim] = np.float32(edge)
            below = at.copy()
            below[dim] = np.nextafter(at[dim], np.float32(-np.inf))
            assert at[dim] == edge  # thresholds are float32 values
            assert lab_discretize_state(at, low)[dim] == k == grid.indices(at)[dim]
            assert lab_discretize_state(below, low)[dim] == k - 1 == grid.indices(below)[dim]


def test_lab_grid_multiplies_by_an_integer_scale_not_divides_by_spacing():
    low, _ = mountaincar_low_high()
    grid = lab_grid()
    assert grid.scale == (10.0, 100.0)
    # Dividing float32 offsets by the spacing in float32 (numpy's default for a Python float) is a
    # tempting implementation that disagrees with the lab; ours must agree where it does not.
    # The float32 neighbourhoods of the cell boundaries low + (k - 0.5) * 0.1, where rounding matters.
    centres = low[0] + ((np.arange(1, 19) - 0.5) / 10).astype(np.float32)
    steps = np.arange(-40, 41, dtype=np.float32)[:, None] * np.spacing(centres)
    positions = (centres + steps).astype(np.float32).ravel()
    observations = np.stack([positions, np.full_like(positions, low[1])], axis=1)
    naive = np.round((observations - low) / np.float32(0.1)).astype(int)[:, 0]
    lab = np.round((observations - low) * LAB_SCALE).astype(int)[:, 0]
    differ = observations[naive != lab]
    assert len(differ) > 0
    np.testing.assert_array_equal(grid.indices_batch(differ)[:, 0], lab[naive != lab])
    assert [grid.indices(obs)[0] for obs in differ] == lab[naive != lab].tolist()


def test_spacing_scale_is_snapped_to_the_integer_it_rounds_to():
    # 1 / (1 / 49) is 49.00000000000001 in float64; multiplying by it would move .5 ties upwards.
    grid = Discretizer(None, [0.0], [1.0], spacing=1 / 49)
    assert grid.scale == (49.0,)
    assert grid.bins == (50,)
    ties = np.array([[(k + 0.5) / 49] for k in range(49)])
    ties = ties[(ties[:, 0] * 49) % 1 == 0.5]
    assert len(ties) > 0
    np.testing.assert_array_equal(grid.index_batch(ties), np.round(ties[:, 0] * 49).astype(np.int64))
    assert Discretizer(None, [0.0], [1.0], spacing=0.3).scale == (1 / 0.3,)


def test_lab_grid_high_is_last_cell_and_beyond_is_clipped_and_counted():
    _, high = mountaincar_low_high()
    grid = lab_grid()
    assert grid.indices(high) == (18, 14)
    assert grid.clip_counts.tolist() == [0, 0]
    assert grid.indices(np.array([0.7, -0.08], dtype=np.float32)) == (18, 0)
    assert grid.clip_counts.tolist() == [1, 1]


# ------------------------------------------------------------------------------ infinite bounds
def test_cartpole_without_bounds_names_the_infinite_dims_and_the_fix():
    with pytest.raises(ValueError, match=r"infinite in dimension\(s\) \[1, 3\].*pass low= and high="):
        DiscretizeObservation(gym.make("CartPole-v1"), 20)


def test_cartpole_with_only_some_bounds_still_names_the_missing_dim():
    with pytest.raises(ValueError, match=r"infinite in dimension\(s\) \[3\]"):
        DiscretizeObservation(gym.make("CartPole-v1"), 20, low=[None, -4.0, None, None], high=4.0)


def test_cartpole_out_of_range_observation_is_clipped_into_the_space_and_counted():
    env = make_env("CartPole-v1", bins=20, multidiscrete=True)
    inside = env.observation(np.zeros(4, dtype=np.float32))
    assert env.clip_counts.tolist() == [0, 0, 0, 0]
    obs = np.array([10.0, 0.0, -1.0, np.inf], dtype=np.float32)
    clipped = env.observation(obs)
    assert env.observation_space.contains(clipped)
    assert clipped.tolist() == [19, inside[1], 0, 19]
    assert env.clip_counts.tolist() == [1, 0, 1, 1]
    env.observation(np.array([0.0, -np.inf, 0.0, 0.0], dtype=np.float32))
    assert env.clip_counts.tolist() == [1, 1, 1, 1]
    flat = make_env("CartPole-v1", bins=20)
    assert flat.observation_space.contains(flat.observation(obs))
    assert flat.clip_counts.tolist() == [1, 0, 1, 1]


def test_bounds_override_accepts_a_scalar_and_none_entries():
    grid = Discretizer.from_box(
        gym.make("CartPole-v1").observation_space, 4, low=[None, -2, None, -3], high=3.0
    )
    assert grid.low == (np.float32(-4.8), -2.0, np.float32(-0.41887903), -3.0)
    assert grid.high == (3.0, 3.0, 3.0, 3.0)


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "CartPole-v1"])
@pytest.mark.parametrize("multidiscrete", [False, True])
def test_nan_raises_naming_the_dimension(env_id, multidiscrete):
    env = make_env(env_id, multidiscrete=multidiscrete)
    obs = np.zeros(env.n_dims, dtype=np.float32)
    obs[1] = np.nan
    with pytest.raises(ValueError, match=r"observation\[1\] is NaN"):
        env.observation(obs)
    with pytest.raises(ValueError, match=r"observation\[1\] is NaN \(row 2 of obs_batch\)"):
        env.discretizer.index_batch(np.stack([np.zeros_like(obs), np.zeros_like(obs), obs]))
    assert env.clip_counts.sum() == 0


# --------------------------------------------------------------------------------- validation
BOX2 = gym.spaces.Box(np.array([0.0, -1.0]), np.array([1.0, 1.0]), dtype=np.float64)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"bins": 0}, ValueError, r"bins\[0\] must be >= 1"),
        ({"bins": [3, -1]}, ValueError, r"bins\[1\] must be >= 1"),
        ({"bins": 2.5}, TypeError, r"bins must be an int"),
        ({"bins": True}, TypeError, r"bins must be an int"),
        ({"bins": [3, 2.0]}, TypeError, r"bins\[1\] must be an int"),
        ({"bins": [3, 3, 3]}, ValueError, r"bins has 3 values but there are 2 dimensions"),
        ({"bins": 2**21}, ValueError, r"bins\[0\] = 2097152 exceeds the limit"),
        ({"bins": None}, ValueError, r"bins is required unless edges= or spacing="),
        ({"bins": 3, "low": [0.5, None], "high": [0.5, None]}, ValueError, r"low\[0\] = 0.5 must be less"),
        ({"bins": 3, "low": [2.0, None]}, ValueError, r"low\[0\] = 2.0 must be less than high\[0\] = 1.0"),
        ({"bins": 3, "low": [np.nan, None]}, ValueError, r"low\[0\] is NaN"),
        ({"bins": 3, "high": [None, np.nan]}, ValueError, r"high\[1\] is NaN"),
        ({"bins": 3, "low": [0.0, 1.0, 2.0]}, ValueError, r"low has 3 values but there are 2 dimensions"),
        ({"bins": 3, "high": "abc"}, TypeError, r"high must be a number or None"),
        ({"edges": [[0.5, 0.2], []]}, ValueError, r"edges\[0\] must be strictly increasing"),
        ({"edges": [[0.5], [0.0, 0.0]]}, ValueError, r"edges\[1\] must be strictly increasing"),
        ({"edges": [[1.5], []]}, ValueError, r"edges\[0\] must lie strictly inside"),
        ({"edges": [[0.5], [-1.0]]}, ValueError, r"edges\[1\] must lie strictly inside"),
        ({"edges": [[0.5], [np.inf]]}, ValueError, r"edges\[1\]\[0\] must be finite"),
        ({"edges": [[0.5]]}, ValueError, r"edges has 1 entries but there are 2 dimensions"),
        ({"edges": [[0.5], "ab"]}, TypeError, r"edges\[1\] must be a 1-D sequence"),
        ({"edges": [[0.5], []], "bins": 3}, ValueError, r"bins = 3 does not match the edges= grid"),
        ({"edges": [[0.5], []], "spacing": 0.1}, ValueError, r"at most one of edges= and spacing="),
        ({"spacing": 0.0}, ValueError, r"spacing\[0\] must be a finite number > 0"),
        ({"spacing": [0.1, -0.1]}, ValueError, r"spacing\[1\] must be a finite number > 0"),
        ({"spacing": [0.1, np.inf]}, ValueError, r"spacing\[1\] must be a finite number > 0"),
        ({"spacing": [0.1]}, ValueError, r"spacing has 1 values but there are 2 dimensions"),
        ({"spacing": "0.1"}, TypeError, r"spacing must be a real number"),
        ({"spacing": 1e-9}, ValueError, r"spacing\[0\] = 1e-09 gives .* cells .* more than the limit"),
    ],
)
def test_from_box_validation_names_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        Discretizer.from_box(BOX2, **kwargs)


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "match"),
    [
        ((3, 0.0, 1.0), {}, TypeError, r"low must be a 1-D sequence"),
        ((3, [0.0], [[1.0]]), {}, TypeError, r"high\[0\] must be a real number"),
        ((3, np.zeros((1, 1)), [1.0]), {}, TypeError, r"low must be a 1-D sequence .* shape \(1, 1\)"),
        ((3, [], []), {}, ValueError, r"low must have at least one dimension"),
        ((3, [0.0, 0.0], [1.0]), {}, ValueError, r"high has 1 values but low has 2"),
        ((3, [0.0], [np.inf]), {}, ValueError, r"high\[0\] is infinite"),
        ((3, [0.0], [1.0]), {"dtype": "float32"}, ValueError, r"dtype= only applies to the spacing= grid"),
        ((None, [0.0], [1.0]), {"spacing": 0.1, "dtype": "int8"}, ValueError, r"dtype must be one of"),
        ((None, [0.0], [1e-3]), {"spacing": 1e-4, "dtype": "float32"}, None, None),
        ((None, [1e6], [1e6 + 1]), {"spacing": 1e-3, "dtype": "float32"}, ValueError, r"finer than float32"),
        ((16, [1e6], [1e6 + 1e-9]), {}, ValueError, r"too narrow for 16 bins: their float64 edges would"),
        ((4, [-1e308], [1e308]), {}, ValueError, r"overflows float64"),
        ((2**16, [0.0] * 4, [1.0] * 4), {}, ValueError, r"more than an int64 can index"),
    ],
)
def test_constructor_validation_names_the_argument(args, kwargs, error, match):
    if error is None:
        Discretizer(*args, **kwargs)  # the control case: a fine but valid grid is accepted
        return
    with pytest.raises(error, match=match):
        Discretizer(*args, **kwargs)


def test_spacing_bounds_that_meet_in_float32_are_refused():
    with pytest.raises(
        ValueError, match=r"low\[0\] = .* must be less than high\[0\] .* after conversion to float32"
    ):
        Discretizer(None, [1e6], [1e6 + 1e-4], spacing=1e-5, dtype="float32")


@pytest.mark.parametrize(
    "space",
    [gym.spaces.Discrete(3), gym.spaces.MultiDiscrete([2, 2]), gym.spaces.Dict({"a": BOX2})],
)
def test_non_box_space_is_refused(space):
    with pytest.raises(TypeError, match=r"box must be a gymnasium.spaces.Box"):
        Discretizer.from_box(space, 3)
    with pytest.raises(TypeError, match=r"DiscretizeObservation needs a Box observation space"):
        DiscretizeObservation(
            gym.make("FrozenLake-v1") if isinstance(space, gym.spaces.Discrete) else _Env(space), 3
        )


class _Env(gym.Env):
    def __init__(self, space: gym.spaces.Space) -> None:
        self.observation_space = space
        self.action_space = gym.spaces.Discrete(2)


def test_wrapper_validates_multidiscrete():
    with pytest.raises(TypeError, match=r"multidiscrete must be a bool"):
        DiscretizeObservation(gym.make("MountainCar-v0"), 4, "yes")


def test_wrong_observation_size_is_refused():
    grid = lab_grid()
    with pytest.raises(ValueError, match=r"observation has 3 values, expected 2"):
        grid.index(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match=r"obs_batch must have shape \(N, 2\), got \(4, 3\)"):
        grid.index_batch(np.zeros((4, 3)))


# ----------------------------------------------------------------------- narrow ranges (#1716)
@pytest.mark.parametrize(("low", "width"), [(0.0, 1e-9), (1e6, 1e-4), (-3.0, 1e-12), (1e6, 1e-8)])
def test_narrow_ranges_keep_distinct_values_in_distinct_bins(low, width):
    box = gym.spaces.Box(np.array([low]), np.array([low + width]), dtype=np.float64)
    env = DiscretizeObservation(_Env(box), 8)
    high = float(box.high[0])
    values = [low + (k + 0.5) * (high - low) / 8 for k in range(8)]
    assert [env.observation(np.array([v])) for v in values] == list(range(8))
    assert env.observation(np.array([low])) == 0
    assert env.observation(np.array([high])) == 7
    assert env.clip_counts.tolist() == [0]


def test_narrow_range_in_float32_box_is_refused_with_the_reason():
    # 1e6 + 1e-4 is 1e6 in float32, so the float32 box is empty; the float64 one works (above).
    box = gym.spaces.Box(np.float32(1e6), np.float32(1e6 + 1e-4), shape=(1,), dtype=np.float32)
    with pytest.raises(ValueError, match=r"low\[0\] = 1000000.0 must be less than high\[0\] = 1000000.0"):
        DiscretizeObservation(_Env(box), 8)


# ------------------------------------------------------------------------ outputs and revert
@pytest.mark.parametrize("env_id", ["MountainCar-v0", "CartPole-v1"])
def test_discrete_and_multidiscrete_outputs_agree(env_id):
    flat = make_env(env_id, bins=7)
    md = make_env(env_id, bins=7, multidiscrete=True)
    assert flat.observation_space == gym.spaces.Discrete(7**flat.n_dims)
    assert md.observation_space == gym.spaces.MultiDiscrete([7] * flat.n_dims)
    raw = gym.make(env_id)
    obs, _ = raw.reset(seed=0)
    raw.action_space.seed(0)
    for _ in range(50):
        a, b = flat.observation(obs), md.observation(obs)
        assert isinstance(a, int)
        assert flat.observation_space.contains(a)
        assert b.dtype == np.int64
        assert md.observation_space.contains(b)
        assert a == np.ravel_multi_index(tuple(b), md.discretizer.bins)
        assert flat.discretizer.unravel(a) == tuple(b.tolist())
        obs, _, terminated, truncated, _ = raw.step(raw.action_space.sample())
        if terminated or truncated:
            obs, _ = raw.reset()


def test_reset_and_step_return_discretized_observations():
    env = make_env("CartPole-v1", bins=5)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(0)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "CartPole-v1"])
@pytest.mark.parametrize("multidiscrete", [False, True])
def test_revert_observation_bounds_contain_the_observation(env_id, multidiscrete):
    env = make_env(env_id, bins=9, multidiscrete=multidiscrete)
    raw = gym.make(env_id)
    obs, _ = raw.reset(seed=1)
    for _ in range(30):
        lows, highs = env.revert_observation(env.observation(obs))
        assert lows.dtype == highs.dtype == np.float32
        assert np.all(lows <= obs)
        assert np.all(obs <= highs)
        assert np.all(lows < highs)
        obs, _, terminated, truncated, _ = raw.step(raw.action_space.sample())
        if terminated or truncated:
            obs, _ = raw.reset()


def test_revert_of_clipped_edge_bin_uses_the_finite_bound_given():
    env = make_env("CartPole-v1", bins=4, multidiscrete=True)
    lows, highs = env.revert_observation(env.observation(np.array([0, -np.inf, 0, np.inf], dtype=np.float32)))
    assert lows[1] == -4.0
    assert highs[3] == 4.0
    assert np.all(np.isfinite(lows))
    assert np.all(np.isfinite(highs))


def test_revert_validates_the_index():
    grid = lab_grid()
    assert grid.revert(0)[0].tolist() == list(grid.low)
    assert grid.revert((18, 14))[1].tolist() == list(grid.high)
    with pytest.raises(ValueError, match=r"index must be in \[0, 285\), got 285"):
        grid.revert(285)
    with pytest.raises(ValueError, match=r"index\[1\] must be in \[0, 15\), got 15"):
        grid.revert([0, 15])
    with pytest.raises(TypeError, match=r"index must be an int"):
        grid.revert(1.5)


def test_uniform_grid_agrees_with_gymnasium_away_from_edges():
    ours = DiscretizeObservation(gym.make("MountainCar-v0"), (19, 15))
    theirs = GymDiscretizeObservation(gym.make("MountainCar-v0"), (19, 15))
    low, high = mountaincar_low_high()
    observations = np.random.default_rng(5).uniform(low, high, size=(5000, 2)).astype(np.float32)
    for obs in observations:
        # Gymnasium's edges are float32, ours float64: they may differ within float32 rounding of an edge.
        near_edge = any(np.min(np.abs(e - obs[d]), initial=1.0) < 1e-6 for d, e in enumerate(ours.bin_edges))
        if not near_edge:
            assert ours.observation(obs) == theirs.observation(obs)
    np.testing.assert_allclose(ours.bin_edges[0], theirs.bin_edges[0], rtol=0, atol=1e-7)


def test_gymnasium_compatible_attributes():
    env = DiscretizeObservation(gym.make("MountainCar-v0"), (4, 5), True)
    assert env.bins.tolist() == [4, 5]
    assert env.n_dims == 2
    assert env.multidiscrete is True
    assert [len(e) for e in env.bin_edges] == [3, 4]
    assert env.low.tolist() == list(env.discretizer.low)
    assert env.spec is not None  # RecordConstructorArgs: the wrapper is recorded in the spec stack


# ----------------------------------------------------------------- config, equality, pickling
def _assert_plain_json(value: Any, path: str = "config") -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            assert type(key) is str, path
            _assert_plain_json(item, f"{path}[{key!r}]")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _assert_plain_json(item, f"{path}[{i}]")
    else:
        assert type(value) in (int, float, str), f"{path} is {type(value).__name__}"
        if type(value) is float:
            assert np.isfinite(value), path


GRIDS = {
    "uniform": lambda: Discretizer.from_box(
        gym.make("CartPole-v1").observation_space, [3, 4, 5, 6], low=-4.0, high=4.0
    ),
    "edges": lambda: Discretizer(None, [0.0, -1.0], [1.0, 1.0], edges=[[0.1, 0.5], []]),
    "spacing": lab_grid,
}


@pytest.mark.parametrize("mode", sorted(GRIDS))
def test_config_is_plain_json_and_round_trips(mode):
    grid = GRIDS[mode]()
    config = grid.config()
    _assert_plain_json(config)
    assert config["mode"] == mode
    text = json.dumps(config, allow_nan=False)
    rebuilt = Discretizer.from_config(json.loads(text))
    assert rebuilt == grid
    assert rebuilt.config() == config
    for a, b in zip(rebuilt.edges, grid.edges, strict=True):
        np.testing.assert_array_equal(a, b)


def test_wrapper_config_adds_the_output_kind():
    env = make_env("CartPole-v1", bins=3, multidiscrete=True)
    config = env.config()
    _assert_plain_json(config)
    assert config["output"] == "multidiscrete"
    assert Discretizer.from_config({k: v for k, v in config.items() if k != "output"}) == env.discretizer


def test_equality_is_by_config():
    assert lab_grid() == lab_grid()
    assert lab_grid() != GRIDS["edges"]()
    assert Discretizer(3, [0.0], [1.0]) != Discretizer(4, [0.0], [1.0])
    assert Discretizer(2, [0.0], [1.0]) != Discretizer(
        None, [0.0], [1.0], edges=[[0.5]]
    )  # same bins, other mode
    assert lab_grid() != "not a grid"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"low": [float("inf"), -0.07]}, r"low\[0\] is infinite"),
        ({"low": [float("nan"), -0.07]}, r"low\[0\] is NaN"),
        ({"low": "abc"}, r"config field 'low' must be a list"),
        ({"bins": [19, 16]}, r"bins = \[19, 16\] does not match the spacing= grid"),
        ({"spacing": [0.1, -1.0]}, r"spacing\[1\] must be a finite number > 0"),
        ({"dtype": "float16"}, r"dtype must be one of"),
        ({"mode": "tiles"}, r"config field 'mode' must be one of"),
        ({"version": 2}, r"config field 'version' must be 1"),
        ({"format": "other"}, r"config field 'format' must be"),
        ({"edges": [[0.0], [0.0]]}, r"unknown field\(s\) \['edges'\]"),
        ({"dtype": None}, r"config field 'dtype' must be a string"),
    ],
)
def test_bad_config_raises_value_error_naming_the_field(change, match):
    config = {**lab_grid().config(), **change}
    with pytest.raises(ValueError, match=match):
        Discretizer.from_config(config)


def test_config_missing_field_and_non_mapping():
    config = lab_grid().config()
    del config["high"]
    with pytest.raises(ValueError, match=r"missing field\(s\) \['high'\]"):
        Discretizer.from_config(config)
    with pytest.raises(ValueError, match=r"config must be a mapping"):
        Discretizer.from_config([1, 2])  # type: ignore[arg-type]


@pytest.mark.parametrize("dumps", [pickle.dumps, cloudpickle.dumps])
def test_discretizer_pickles_with_its_clip_counts(dumps):
    grid = lab_grid()
    grid.index(np.array([5.0, 0.0], dtype=np.float32))
    copy = pickle.loads(dumps(grid))
    assert copy == grid
    assert copy.clip_counts.tolist() == [1, 0]
    obs = np.array([-0.3, 0.01], dtype=np.float32)
    assert copy.index(obs) == grid.index(obs)


@pytest.mark.parametrize("dumps", [pickle.dumps, cloudpickle.dumps])
@pytest.mark.parametrize("multidiscrete", [False, True])
def test_wrapped_env_pickles(multidiscrete, dumps):
    env = make_env("CartPole-v1", bins=10, multidiscrete=multidiscrete)
    copy = pickle.loads(dumps(env))
    obs = np.array([0.1, -0.2, 0.01, 0.3], dtype=np.float32)
    np.testing.assert_array_equal(copy.observation(obs), env.observation(obs))
    assert copy.observation_space == env.observation_space


def _discretized_cartpole() -> gym.Env:
    return EarlyTerminationPenalty(make_env("CartPole-v1", bins=10))


def test_subproc_vec_env_with_two_wrapped_envs():
    # fork keeps this quick; pickling the wrappers themselves is tested above.
    vec_env = SubprocVecEnv([_discretized_cartpole, _discretized_cartpole], start_method="fork")
    try:
        assert vec_env.observation_space == gym.spaces.Discrete(10**4)
        obs = vec_env.reset()
        for _ in range(5):
            assert obs.shape == (2,)
            assert all(vec_env.observation_space.contains(int(o)) for o in obs)
            obs, *_ = vec_env.step(np.array([0, 1]))
        counts = vec_env.get_attr("clip_counts")
        assert [c.tolist() for c in counts] == [[0, 0, 0, 0], [0, 0, 0, 0]]
    finally:
        vec_env.close()


# --------------------------------------------------------------------- EarlyTerminationPenalty
def _run_episode(env: gym.Env, seed: int, policy) -> list[tuple[float, bool, bool]]:
    env.reset(seed=seed)
    steps, done, t = [], False, 0
    while not done:
        _, reward, terminated, truncated, _ = env.step(policy(t))
        steps.append((float(reward), terminated, truncated))
        done, t = terminated or truncated, t + 1
    return steps


@pytest.mark.parametrize("penalize_truncation", [False, True])
def test_termination_is_penalised_in_both_modes(penalize_truncation):
    env = EarlyTerminationPenalty(gym.make("CartPole-v1"), penalize_truncation=penalize_truncation)
    steps = _run_episode(env, 0, lambda t: 1)  # always push right: the pole falls
    assert steps[-1] == (-375.0, True, False)
    assert all(r == 1.0 for r, *_ in steps[:-1])


@pytest.mark.parametrize(("penalize_truncation", "last_reward"), [(False, 1.0), (True, -7.5)])
def test_truncation_is_penalised_only_when_asked(penalize_truncation, last_reward):
    env = EarlyTerminationPenalty(gym.make("CartPole-v1", max_episode_steps=5), -7.5, penalize_truncation)
    steps = _run_episode(env, 0, lambda t: t % 2)  # alternate: upright for 5 steps
    assert len(steps) == 5
    assert steps[-1] == (last_reward, False, True)
    assert all(r == 1.0 for r, *_ in steps[:-1])


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"penalty": "big"}, TypeError, r"penalty must be a real number"),
        ({"penalty": None}, TypeError, r"penalty must be a real number"),
        ({"penalty": True}, TypeError, r"penalty must be a real number"),
        ({"penalty": float("nan")}, ValueError, r"penalty must be finite"),
        ({"penalty": -float("inf")}, ValueError, r"penalty must be finite"),
        ({"penalize_truncation": 1}, TypeError, r"penalize_truncation must be a bool"),
    ],
)
def test_early_termination_penalty_validation(kwargs, error, match):
    with pytest.raises(error, match=match):
        EarlyTerminationPenalty(gym.make("CartPole-v1"), **kwargs)


def test_early_termination_penalty_accepts_numpy_and_int_penalties():
    assert EarlyTerminationPenalty(gym.make("CartPole-v1"), np.float32(-10)).penalty == -10.0
    assert EarlyTerminationPenalty(gym.make("CartPole-v1"), -375).penalty == -375.0


# ------------------------------------------------------------------------------------- docs
@pytest.mark.parametrize("module", [discretizer, wrappers])
def test_docstring_examples_run(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0


def test_wrapper_documents_the_differences_from_gymnasium():
    doc = wrappers.DiscretizeObservation.__doc__ or ""
    assert "shadows" in doc
    for topic in ("Infinite bounds", "NaN", "clip_counts", "#1716", "spacing="):
        assert topic in doc
    assert {"DiscretizeObservation", "EarlyTerminationPenalty"} <= set(wrappers.__all__)
