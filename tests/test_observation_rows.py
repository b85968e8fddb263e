"""The one observation-to-rows route (``TabularPolicy.rows``): the learn loop's lists
(``rows``, ``one_env``) are ``obs_to_index``'s rows, for every kind of observation space, and its errors."""

from __future__ import annotations

import re

import numpy as np
import pytest
from gymnasium import spaces

from tabular_sb3 import TabularPolicy
from tabular_sb3.common.tile_coding import TileSpace

SPACES = {
    "Discrete(5)": spaces.Discrete(5),
    "Discrete(5, start=-2)": spaces.Discrete(5, start=-2),
    "Discrete(5000)": spaces.Discrete(5000),  # past the prebuilt single-env batches
    "MultiDiscrete([3, 4])": spaces.MultiDiscrete([3, 4]),
    "TileSpace(4 x 9)": TileSpace(4, 9),
}


def _policy(space: spaces.Space) -> TabularPolicy:
    return TabularPolicy(space, spaces.Discrete(3))


def _expected(policy: TabularPolicy, observation: np.ndarray) -> list[list[int]]:
    rows, _ = policy.obs_to_index(observation)
    return rows.reshape(len(rows), -1).tolist()


@pytest.mark.parametrize("name", list(SPACES))
@pytest.mark.parametrize("n_envs", [1, 3])
def test_rows_are_obs_to_index_as_lists(name, n_envs):
    space = SPACES[name]
    space.seed(0)
    policy = _policy(space)
    for _ in range(50):
        observation = np.array([space.sample() for _ in range(n_envs)])
        assert policy.rows.rows(observation) == _expected(policy, observation)
    single = np.asarray(space.sample())
    assert policy.rows.rows(single) == _expected(policy, single)


@pytest.mark.parametrize("name", ["Discrete(5)", "Discrete(5, start=-2)", "Discrete(5000)"])
@pytest.mark.parametrize("offset", [-1, 0])
def test_an_out_of_range_discrete_value_is_refused_naming_it(name, offset):
    space = SPACES[name]
    policy = _policy(space)
    bad = int(space.start) - 1 if offset < 0 else int(space.start) + int(space.n)
    for observation in (np.array([bad]), np.array([int(space.start), bad])):
        with pytest.raises(ValueError, match=f"observation {bad} is out of range"):
            policy.rows.rows(observation)


def test_an_out_of_range_tile_is_refused_naming_it():
    policy = _policy(SPACES["TileSpace(4 x 9)"])
    with pytest.raises(ValueError, match="observation 9 is out of range"):
        policy.rows.rows(np.array([[0, 1, 2, 9]]))


def test_non_integer_observations_take_obs_to_index_and_its_answer():
    policy = _policy(SPACES["Discrete(5)"])
    for observation in (np.array([1.0]), np.array([True]), np.array([2.5])):
        try:
            expected = _expected(policy, observation)
        except (TypeError, ValueError) as error:
            with pytest.raises(type(error)):
                policy.rows.rows(observation)
        else:
            assert policy.rows.rows(observation) == expected


@pytest.mark.parametrize("name", list(SPACES))
def test_the_one_env_entry_gives_the_rows_of_a_batch_of_one(name):
    space = SPACES[name]
    space.seed(1)
    policy = _policy(space)
    for _ in range(50):
        observation = np.array([space.sample()])
        assert policy.rows.one_env(observation) == _expected(policy, observation)


@pytest.mark.parametrize(
    "observation",
    [np.array([2.0]), np.array([True]), np.array([7]), np.array([1, 2]), [3], np.int64(3), np.array([[3]])],
    ids=["float", "bool", "out of range", "two envs", "a list", "a numpy scalar", "a 2-D batch"],
)
def test_the_one_env_entry_refuses_or_reads_what_rows_does(observation):
    policy = _policy(SPACES["Discrete(5)"])
    try:
        expected = policy.rows.rows(observation)
    except (TypeError, ValueError) as error:
        with pytest.raises(type(error), match=re.escape(str(error))):
            policy.rows.one_env(observation)
    else:
        assert policy.rows.one_env(observation) == expected
