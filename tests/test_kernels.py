"""The compiled kernels (the ``fast`` extra) give the numpy code's results, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from tabular_sb3 import TabularQ
from tabular_sb3.bench import VECTOR_HYPERPARAMETERS
from tabular_sb3.common import kernels
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.tabular.batched_write import BatchedWrite, row_max
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy
from tabular_sb3.common.tabular.td_write import TDStats
from tabular_sb3.common.vector_adapter import VectorEnvAdapter
from tabular_sb3.vector import make_vector_env

pytest.importorskip("numba")


@pytest.fixture(params=[False, True], ids=["numpy", "compiled"])
def compiled(request, monkeypatch):
    monkeypatch.setattr(kernels, "AVAILABLE", request.param)
    return request.param


def _learned(env_id, dtype, compiled_path, monkeypatch, steps=60_000):
    monkeypatch.setattr(kernels, "AVAILABLE", compiled_path)
    model = TabularQ(
        make_vector_env(env_id, 64), seed=3, policy_kwargs={"dtype": dtype}, **VECTOR_HYPERPARAMETERS
    )
    return model.learn(steps, log_interval=None)  # no log dumps: the TD losses add up in _td_stats


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("env_id", ["CartPole-v1", "MountainCar-v0"])
def test_the_vector_path_learns_the_same_model_compiled_or_not(env_id, dtype, monkeypatch):
    plain = _learned(env_id, dtype, False, monkeypatch)
    fast = _learned(env_id, dtype, True, monkeypatch)
    assert np.count_nonzero(plain.policy.visits) > 10  # something was learned
    assert plain.q_table.tobytes() == fast.q_table.tobytes()
    assert np.array_equal(plain.policy.visits, fast.policy.visits)
    assert plain._rng.random() == fast._rng.random()  # the same draws were taken
    assert plain._td_stats.count == fast._td_stats.count > 0
    assert plain._td_stats.loss_sum == pytest.approx(fast._td_stats.loss_sum, rel=1e-12)


@pytest.mark.parametrize("n_actions", [1, 2, 3, 5])
@pytest.mark.parametrize("epsilon", [0.0, 0.3, 1.0])
def test_actions_are_the_same_draws_for_draws(n_actions, epsilon):
    values = np.random.default_rng(0).integers(0, 3, size=(20, n_actions)).astype(np.float64)  # many ties
    rows = np.random.default_rng(1).integers(0, 20, size=300)
    picked = {}
    for compiled_path in (False, True):
        explorer = BatchedEpsilonGreedy(values, np.random.default_rng(7), len(rows), compiled=compiled_path)
        picked[compiled_path] = [explorer.select(rows, epsilon) for _ in range(5)]
        picked[compiled_path].append(explorer._rng.random(3))
    for plain, fast in zip(picked[False], picked[True], strict=True):
        assert np.array_equal(plain, fast)


def test_an_out_of_range_row_is_refused():
    explorer = BatchedEpsilonGreedy(np.zeros((4, 2)), np.random.default_rng(0), 2, compiled=True)
    with pytest.raises(ValueError, match="out of range for a table of 4 rows"):
        explorer.select(np.array([1, 4]), 0.0)


def _q_learning_write(write, table, cells, rewards, next_rows):
    targets = rewards + 0.9 * row_max(table.take(next_rows, axis=0))
    write.write(cells, targets, rewards, np.zeros(len(cells), dtype=np.bool_), 0.5)


def test_a_non_finite_batch_is_refused_alike_and_leaves_the_table(compiled):
    table, visits = np.zeros((3, 2)), np.zeros((3, 2), dtype=np.int64)
    write = BatchedWrite(table, visits, TDStats(), n_envs=3, compiled=compiled)
    cells, next_rows = np.array([0, 3, 3]), np.array([1, 2, 0])
    rewards = np.array([1.0, np.inf, 0.0], dtype=np.float32)
    with pytest.raises(ValueError, match=r"table entry 3: reward=inf, TD error=inf; the table was left"):
        _q_learning_write(write, table, cells, rewards, next_rows)
    assert not table.any()
    assert not visits.any()
    _q_learning_write(write, table, cells, np.ones(3, dtype=np.float32), next_rows)
    assert table.reshape(-1).tolist() == [0.5, 0.0, 0.0, 0.5, 0.0, 0.0]  # the scratch was cleared
    assert visits.reshape(-1).tolist() == [1, 0, 0, 2, 0, 0]


def _assert_grid_indices_agree(grid, batch, monkeypatch):
    """``index_batch`` of fresh copies of ``grid``, numpy and compiled: the same bins and clip counts."""
    results = {}
    for compiled_path in (False, True):
        monkeypatch.setattr(kernels, "AVAILABLE", compiled_path)
        copy = Discretizer.from_config(grid.config())
        results[compiled_path] = (copy.index_batch(batch), copy.clip_counts.copy())
    assert np.array_equal(results[False][0], results[True][0])
    assert results[False][1].tolist() == results[True][1].tolist()
    return results[True][1]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("order", ["C", "F"])
def test_grid_indices_and_clip_counts_are_the_numpy_ones(dtype, order, monkeypatch):
    grid = Discretizer(bins=(1, 4, 7), low=[-1.0, -2.0, 0.0], high=[1.0, 2.0, 0.7])
    batch = np.random.default_rng(2).uniform(-3, 3, size=(500, 3)).astype(dtype)
    batch[:5, 2] = np.array([0.1, 0.2, 0.3, 0.7, 0.0], dtype=dtype)  # values on edges and bounds
    clips = _assert_grid_indices_agree(grid, np.asarray(batch, order=order), monkeypatch)
    assert clips.sum() > 0  # the uniform draws do cross the bounds


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize(
    "grid",
    [
        Discretizer(bins=(10, 999), low=[-1.2, -0.07], high=[0.6, 0.07]),  # the arithmetic first guess
        Discretizer(None, low=[-1.2, -0.07], high=[0.6, 0.07], spacing=(0.1, 0.01)),  # bisection
        Discretizer(None, low=[-1.0, 0.0], high=[1.0, 1.0], edges=[[-0.9, 0.95], [1e-9, 0.5, 0.5 + 1e-9]]),
    ],
    ids=["uniform", "spacing", "edges"],
)
def test_grid_indices_on_and_beside_every_edge_are_the_numpy_ones(grid, dtype, monkeypatch):
    ftype = np.dtype(dtype).type
    columns = []
    for d, edges in enumerate(grid.edges):
        on = edges.astype(dtype)
        values = [on, np.nextafter(on, ftype(-np.inf)), np.nextafter(on, ftype(np.inf))]
        bounds = [grid.low[d], grid.high[d], -np.inf, np.inf, -1e30, 1e30]
        columns.append(np.concatenate([*values, np.array(bounds, dtype=dtype)]))
    size = max(len(column) for column in columns)
    batch = np.stack([np.resize(column, size) for column in columns], axis=1).astype(dtype)
    _assert_grid_indices_agree(grid, batch, monkeypatch)


def test_a_nan_is_reported_at_the_same_place(compiled):
    grid = Discretizer(bins=(3, 3), low=[0.0, 0.0], high=[1.0, 1.0])
    batch = np.full((4, 2), 0.5)
    batch[2, 1] = batch[3, 0] = np.nan
    with pytest.raises(ValueError, match=r"observation\[1\] is NaN \(row 2 of obs_batch\)"):
        grid.index_batch(batch)
    assert grid.clip_counts.tolist() == [0, 0]


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_the_adapter_reports_the_same_steps(mode, monkeypatch):
    steps = {}
    for compiled_path in (False, True):
        monkeypatch.setattr(kernels, "AVAILABLE", compiled_path)
        envs = gym.make_vec(
            "CartPole-v1", num_envs=4, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}
        )
        adapter = VectorEnvAdapter(envs)
        adapter.seed(0)
        adapter.reset()
        actions = np.random.default_rng(0).integers(2, size=(80, 4))
        steps[compiled_path] = [adapter.step_batch(action) for action in actions]
    n_done = 0
    for plain, fast in zip(steps[False], steps[True], strict=True):
        assert np.array_equal(plain.dones, fast.dones)
        assert (plain.real is None) == (fast.real is None)
        if plain.real is not None:
            assert np.array_equal(plain.real, fast.real)
        assert plain.n_real == fast.n_real
        assert plain.done_index.tolist() == fast.done_index.tolist()
        assert [(e["r"], e["l"]) for e in plain.episodes] == [(e["r"], e["l"]) for e in fast.episodes]
        n_done += len(plain.done_index)
    assert n_done > 4  # random CartPole episodes end within 80 steps


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n_actions", [1, 2, 3, 6, 9])
def test_q_learnings_compiled_targets_are_the_numpy_ones_bit_for_bit(dtype, n_actions):
    rng = np.random.default_rng(n_actions)
    q_rows = (rng.normal(size=(40, n_actions)) * 100).astype(dtype)
    q_rows[3] = 7.0  # a row of ties
    next_rows = rng.integers(40, size=300)
    rewards = rng.normal(size=300).astype(np.float32)
    expected = rewards + 0.97 * row_max(q_rows.take(next_rows, axis=0)).astype(np.float64)
    assert kernels.greedy_targets(q_rows, next_rows, rewards, 0.97).tobytes() == expected.tobytes()


@pytest.mark.parametrize("row", [-1, 40])
def test_q_learnings_compiled_targets_read_no_row_outside_the_table(row):
    with pytest.raises(ValueError, match="outside the table"):
        kernels.greedy_targets(np.zeros((40, 3)), np.array([0, row]), np.zeros(2, np.float32), 0.9)
