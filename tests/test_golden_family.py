"""Golden tables of the tabular family: the SHA-1s of the tables that seeded runs of SARSA,
SARSA(lambda), Expected SARSA and Double Q-learning learn, on the SB3 path and the vector path.

As in ``test_golden.py``: a refactor must leave every digest unchanged, and a change that moves
one says so and replaces it in the same commit. To print the digests of the code as it is:
``python tests/test_golden_family.py``.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import DoubleQ, ExpectedSARSA, TabularQ, TabularSARSA


def digest(model: TabularQ) -> tuple[str, ...]:
    tables = [model.q_table, model.policy.visits]
    tables += [getattr(model, name) for name in type(model).extra_tables]
    return tuple(hashlib.sha1(np.ascontiguousarray(table).tobytes()).hexdigest() for table in tables)


def preset_run(algorithm: type[TabularQ], env_id: str, steps: int, n_envs: int = 1, **kwargs) -> TabularQ:
    env = env_id if n_envs == 1 else make_vec_env(env_id, n_envs=n_envs, seed=0)
    return algorithm(env, seed=0, **kwargs).learn(steps)


def vector_run(algorithm: type[TabularQ], steps: int = 20_000) -> TabularQ:
    envs = gym.make_vec("CliffWalking-v1", num_envs=8)
    envs.reset(seed=0)
    return algorithm(envs, learning_rate=0.5, exploration_fraction=0.5, seed=0).learn(steps)


CASES: dict[str, Callable[[], TabularQ]] = {
    "sarsa-Taxi": lambda: preset_run(TabularSARSA, "Taxi-v4", 20_000),
    "sarsa-CliffWalking": lambda: preset_run(TabularSARSA, "CliffWalking-v1", 20_000),
    "sarsa-FrozenLake-3envs": lambda: preset_run(TabularSARSA, "FrozenLake-v1", 9_000, n_envs=3),
    "sarsa-lambda-MountainCar": lambda: preset_run(TabularSARSA, "MountainCar-v0", 8_000),
    "sarsa-lambda-Taxi": lambda: preset_run(TabularSARSA, "Taxi-v4", 8_000, trace_lambda=0.8),
    "expected_sarsa-Taxi": lambda: preset_run(ExpectedSARSA, "Taxi-v4", 20_000),
    "expected_sarsa-CliffWalking": lambda: preset_run(ExpectedSARSA, "CliffWalking-v1", 20_000),
    "expected_sarsa-MountainCar-tiles": lambda: preset_run(ExpectedSARSA, "MountainCar-v0", 8_000),
    "double_q-Taxi": lambda: preset_run(DoubleQ, "Taxi-v4", 20_000),
    "double_q-CliffWalking": lambda: preset_run(DoubleQ, "CliffWalking-v1", 20_000),
    "double_q-FrozenLake-3envs": lambda: preset_run(DoubleQ, "FrozenLake-v1", 9_000, n_envs=3),
    "double_q-MountainCar-tiles": lambda: preset_run(DoubleQ, "MountainCar-v0", 8_000),
    "sarsa-vector-8": lambda: vector_run(TabularSARSA),
    "expected_sarsa-vector-8": lambda: vector_run(ExpectedSARSA),
    "double_q-vector-8": lambda: vector_run(DoubleQ),
}

# SHA-1s of (q_table, visits, extra tables), learned by the family's code as it first landed.
GOLDEN: dict[str, tuple[str, ...]] = {
    "sarsa-Taxi": ("e1ad2a95a227f33b1e76e8ef4833b1f989345471", "449aa499928e2ab2ca4f6da590023d642ef3786e"),
    "sarsa-CliffWalking": (
        "b4903087df4f979f0451c73f19c84c8c3e963654",
        "fb8334a1eeb9ad2f519b1d3e89cc76db14cbdedf",
    ),
    "sarsa-FrozenLake-3envs": (
        "91c9efa2ba48f746ab0be0a6de26b503a4661282",
        "9eec04e49dc52a4f2672f224cae14de6eae5c5d1",
    ),
    "sarsa-lambda-MountainCar": (
        "4e706211d0a4198429fbfaba131c68b988e5679b",
        "80cadaa0494f22bfcf76cd84c4ea81d94dadcdf5",
    ),
    "sarsa-lambda-Taxi": (
        "17499fac270e8c0d04637794dfbab3d7a4f670c2",
        "23e64dd8b857ec5af56403342b4201ee6721b749",
    ),
    "expected_sarsa-Taxi": (
        "87ddb38a9418fd5fc41234f644add9eea0a242f1",
        "b989bfcaaa7657b06514b643cee7ce49945b42b7",
    ),
    "expected_sarsa-CliffWalking": (
        "edd7937cc1756be2e19eb09b30dc532a336c71ad",
        "c65bae52814095ca9dbaa10fe731bdb783efa04b",
    ),
    "expected_sarsa-MountainCar-tiles": (
        "57d17464a67438f4f3ed2a6a50eb830d2bb545cc",
        "09cb5c1aa01a36426b43687b71d6ca7df3f7ac9b",
    ),
    "double_q-Taxi": (
        "cadd467f2f3ddae6da4c486c42eda8910a96bc32",
        "f99237024a2af3b2e69308645f5657311a674652",
        "34634622ab1f5fc517277c86643fcac467b363ba",
        "33acf810c8754826d924536a8f4464117be99ed1",
    ),
    "double_q-CliffWalking": (
        "5122f7e54e1b6cdc820f24ec37e3f92486d8b082",
        "31af8c60011ad89e2f34a7462238783c3fdafb0d",
        "ec901db5685e414cf1d49694edc47975ea63533c",
        "507d34d09bae83f84f81b49b618f50ab5e28a68a",
    ),
    "double_q-FrozenLake-3envs": (
        "78c80cb719c428eb0e06bd8a0a6e27d7b1398dd1",
        "d12ec13dec20f647b3aad6aa675cc1d453ddb03a",
        "58a00f4ae7ab4029ceec1271b90fdd3fc2e3ba23",
        "624582a1dac092b10c2fc90fe2f42ad5ddd12b28",
    ),
    "double_q-MountainCar-tiles": (
        "95e8f3c24d6ed7930bf91fa72cb3f527828cc0fb",
        "d5809784ccf6267a185ff0a54a12fa6e6f318714",
        "1098f01a3a17e4aefb2e2c2221e8dc9ed59edd78",
        "dcbfc6a2098bc914e78458f5fe9ec93d10468907",
    ),
    "sarsa-vector-8": (
        "0a7d29168e3013c0042205f60ce40f5beb8c4db9",
        "d94659214862783b423071a1a6503e1cbeb37e17",
    ),
    "expected_sarsa-vector-8": (
        "c0668e10ae26a0ffcd2c16575c077f9212ddd8c7",
        "efefee7d5ff81ef58cb2de25a08534a2011e7592",
    ),
    "double_q-vector-8": (
        "29fbab93c8f5ba98fbbb9abf7710e5870718fad7",
        "eab9ac5d1dc57141ec8e3d1bd79fb54a438846da",
        "16f3eeda93e5b1af54073e47a773e0d2415dddec",
        "8744fb48ff9dc60ac1cff85fc534ae7614d590e3",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_seeded_family_runs_learn_the_golden_tables(case):
    assert digest(CASES[case]()) == GOLDEN[case]


if __name__ == "__main__":
    for name, run in CASES.items():
        print(f"    {name!r}: {digest(run())!r},", file=sys.stdout, flush=True)
