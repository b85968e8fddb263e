"""Tile coding: exact tile indices, a space that cannot pass for a grid, and learning MountainCar."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from conftest import greedy_return
from gymnasium import spaces

from tabular_sb3 import TabularPolicy, TabularQ
from tabular_sb3.common.tile_coding import TileCoder, TileCoding, TileSpace


def test_tile_indices_on_hand_computed_points_in_one_dimension():
    # 2 intervals of width 0.5 over [0, 1]; tiling 1 is shifted by half a width (1 * 1 mod 2) / 2.
    coder = TileCoder(low=[0.0], high=[1.0], tiles=2, n_tilings=2)
    assert coder.tiles_per_tiling == 3
    # tiling 0: floor(x / 0.5); tiling 1: floor(x / 0.5 + 0.5)
    expected = {0.0: [0, 0], 0.2: [0, 0], 0.3: [0, 1], 0.5: [1, 1], 0.74: [1, 1], 0.8: [1, 2], 1.0: [2, 2]}
    for x, tiles in expected.items():
        assert coder.encode([x]) == tiles, x


def test_tile_indices_on_hand_computed_points_in_two_dimensions():
    # 4 tilings of 2x2 intervals over [0, 4] x [0, 2]: widths 2 and 1, 3x3 tiles per tiling.
    # Displacements (1, 3): tiling t is shifted by (t mod 4 / 4, 3t mod 4 / 4) tile widths.
    coder = TileCoder(low=[0.0, 0.0], high=[4.0, 2.0], tiles=2, n_tilings=4)
    x, y = 1.5, 0.3  # (0.75, 0.3) in tile units
    offsets = [(0.0, 0.0), (0.25, 0.75), (0.5, 0.5), (0.75, 0.25)]
    expected = [int(0.75 + dx) * 3 + int(0.3 + dy) for dx, dy in offsets]
    assert expected == [0, 4, 3, 3]  # e.g. tiling 1: floor(1.0) * 3 + floor(1.05) = 4
    assert coder.encode([x, y]) == expected


def test_batch_encoding_agrees_with_single_encoding():
    coder = TileCoder(low=[-1.2, -0.07], high=[0.6, 0.07], tiles=8, n_tilings=8)
    rng = np.random.default_rng(0)
    batch = np.column_stack([rng.uniform(-1.5, 0.9, 2_000), rng.uniform(-0.1, 0.1, 2_000)])
    np.testing.assert_array_equal(coder.encode_batch(batch), [coder.encode(row) for row in batch])


def test_out_of_range_values_clip_and_are_counted_and_nan_raises():
    coder = TileCoder(low=[0.0], high=[1.0], tiles=4, n_tilings=2)
    assert coder.encode([5.0]) == coder.encode([1.0])
    assert coder.encode([-np.inf]) == coder.encode([0.0])
    assert coder.clip_counts.tolist() == [2]
    with pytest.raises(ValueError, match=r"observation\[0\] is NaN"):
        coder.encode([float("nan")])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"low": [0.0], "high": [1.0], "tiles": 0, "n_tilings": 2}, "tiles must be a positive int"),
        ({"low": [0.0], "high": [1.0], "tiles": 2, "n_tilings": 0}, "n_tilings must be a positive int"),
        ({"low": [1.0], "high": [0.0], "tiles": 2, "n_tilings": 2}, "low"),
        ({"low": [0.0], "high": [np.inf], "tiles": 2, "n_tilings": 2}, "infinite"),
        (
            {"low": [0.0, 0.0], "high": [1.0, 1.0], "tiles": [2], "n_tilings": 2},
            "one positive int per dimension",
        ),
    ],
)
def test_bad_tile_coder_arguments(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        TileCoder(**kwargs)


def test_cartpole_needs_bounds_for_its_infinite_dimensions():
    with pytest.raises(ValueError, match="infinite"):
        TileCoding(gym.make("CartPole-v1"), tiles=4, n_tilings=4)
    env = TileCoding(
        gym.make("CartPole-v1"), tiles=4, n_tilings=4, low=[-2.4, -3, -0.21, -3.5], high=[2.4, 3, 0.21, 3.5]
    )
    assert env.observation_space == TileSpace(4, 5**4)


def test_tiled_observations_are_never_a_grid():
    space = TileSpace(n_tilings=3, tiles_per_tiling=9)
    assert not isinstance(space, spaces.MultiDiscrete)
    assert space != spaces.MultiDiscrete([9, 9, 9])
    tiled = TabularPolicy(space, spaces.Discrete(3))
    grid = TabularPolicy(spaces.MultiDiscrete([9, 9, 9]), spaces.Discrete(3))
    assert tiled.q_table.shape == (3, 9, 3)  # one weight per tiling, tile and action
    assert grid.q_table.shape == (9, 9, 9, 3)  # one value per cell and action
    tiled.q_table[np.arange(3), np.arange(3), 1] = 1.0
    obs = np.arange(3)
    np.testing.assert_array_equal(tiled.values(tiled.obs_to_index(obs)[0]), [[0.0, 3.0, 0.0]])
    grid.q_table[0, 1, 2, 1] = 1.0
    np.testing.assert_array_equal(grid.values(grid.obs_to_index(obs)[0]), [[0.0, 1.0, 0.0]])


def test_a_tile_coded_model_refuses_a_grid_env_of_the_same_shape(tmp_path):
    env = TileCoding(gym.make("MountainCar-v0"), tiles=2, n_tilings=2)
    TabularQ(env).save(tmp_path / "tiles")
    grid_env = gym.make("MountainCar-v0")
    grid_env.observation_space = spaces.MultiDiscrete([9, 9])
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        TabularQ.load(tmp_path / "tiles", env=grid_env)
    other_bounds = TileCoding(gym.make("MountainCar-v0"), tiles=2, n_tilings=2, low=[-1.0, None])
    with pytest.raises(ValueError, match=r"TileCoding .* differs from the model's"):
        TabularQ.load(tmp_path / "tiles", env=other_bounds)


def test_q_values_sum_the_active_tiles_and_predict_uses_them():
    model = TabularQ(TileCoding(gym.make("MountainCar-v0"), tiles=2, n_tilings=2))
    model.q_table[0, 4, 2] = 1.0
    model.q_table[1, 4, 2] = 0.5
    obs = np.array([4, 4])
    np.testing.assert_array_equal(model.q_values(obs), [0.0, 0.0, 1.5])
    assert int(model.predict(obs, deterministic=True)[0]) == 2


def test_tile_coder_config_round_trips_and_pickles():
    coder = TileCoder(low=[-1.2, -0.07], high=[0.6, 0.07], tiles=[8, 6], n_tilings=4)
    assert TileCoder.from_config(coder.config()) == coder
    assert pickle.loads(pickle.dumps(coder)) == coder
    with pytest.raises(ValueError, match="TileCoder config"):
        TileCoder.from_config({**coder.config(), "tiles": "eight"})


def test_save_and_load_round_trip_a_tile_coded_model(tmp_path):
    env = TileCoding(gym.make("MountainCar-v0"), tiles=4, n_tilings=4)
    model = TabularQ(env, gamma=1.0, trace_lambda=0.9, exploration_initial_eps=0.0, exploration_final_eps=0.0)
    model.learn(2_000)
    model.save(tmp_path / "model")
    loaded = TabularQ.load(tmp_path / "model")
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    np.testing.assert_array_equal(loaded._traces, model._traces)
    assert loaded.tile_coder == model.tile_coder
    assert loaded.observation_space == model.observation_space


@pytest.mark.parametrize("seed", [0, 1])
def test_tile_coded_q_lambda_learns_mountain_car_in_seconds(seed):
    def make(**kwargs):
        return TileCoding(gym.make("MountainCar-v0", **kwargs), tiles=8, n_tilings=8)

    model = TabularQ(
        make(),
        learning_rate=0.5,
        gamma=1.0,
        trace_lambda=0.9,
        exploration_initial_eps=0.0,
        exploration_final_eps=0.0,
        seed=seed,
    ).learn(40_000)
    # MountainCar returns -1 per step: a mean return of -150 is 150 steps per episode.
    assert greedy_return(model, make, episodes=20, seed=500) >= -150


# The new value 4e38 is past float32's largest: numpy warns as it casts it, before the rule refuses it.
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_refused_tile_update_leaves_every_tiling_as_it_was():
    # Two tilings: the first one's new value is finite, the second one's overflows float32. The
    # update must be refused before the first tiling is written.
    from tabular_sb3.common.tabular.td_write import StepWrite, TDStats

    q_rows = np.zeros((2, 1), dtype=np.float32)
    q_rows[1, 0] = 3.0e38
    visits = np.zeros((2, 1), dtype=np.int64)
    write = StepWrite(q_rows, visits, TDStats())
    with pytest.raises(FloatingPointError, match="TD error"):
        write.write(0, [0, 1], 0, 5.0e38, 1.0, None)  # delta 2e38: 1e38 and 4e38 (> float32 max)
    assert q_rows.tolist() == [[0.0], [np.float32(3.0e38)]]
    assert visits.tolist() == [[0], [0]]
