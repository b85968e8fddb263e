"""Golden tables of masked runs: the SHA-1s of the tables that seeded runs learn under action
masks, for every algorithm of the family, on the SB3 path (``action_masks()`` and
``info["action_mask"]``) and the vector path, and on the book's maximization-bias MDP.

As in ``test_golden.py``: a refactor must leave every digest unchanged, and a change that moves
one says so and replaces it in the same commit. The digests were computed from the masked code
as it first landed; ``tests/test_masks.py`` checks the masked targets by hand, so these are not
their only check. To print the digests of the code as it is: ``python tests/test_golden_masks.py``.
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
from tabular_sb3.common import kernels
from tabular_sb3.common.masks import ActionMasker
from tabular_sb3.envs import MAXIMIZATION_BIAS_ID

SETTINGS = {"learning_rate": 0.5, "exploration_fraction": 0.5, "seed": 0}


def digest(model: TabularQ) -> tuple[str, ...]:
    tables = [model.q_table, model.policy.visits]
    tables += [getattr(model, name) for name in type(model).extra_tables]
    return tuple(hashlib.sha1(np.ascontiguousarray(table).tobytes()).hexdigest() for table in tables)


def taxi_run(
    algorithm: type[TabularQ], steps: int, n_envs: int = 1, info: bool = False, **kwargs
) -> TabularQ:
    env = make_vec_env("Taxi-v4", n_envs=n_envs, seed=0, wrapper_class=None if info else ActionMasker)
    model = algorithm(env, **SETTINGS, **kwargs)
    return model.learn(steps, use_masking="info" if info else True)


def vector_run(algorithm: type[TabularQ], steps: int = 20_000) -> TabularQ:
    envs = gym.make_vec("Taxi-v4", num_envs=8, vectorization_mode="sync", wrappers=[ActionMasker])
    envs.reset(seed=0)
    return algorithm(envs, **SETTINGS).learn(steps)


def bias_run(algorithm: type[TabularQ]) -> TabularQ:
    env = gym.make(MAXIMIZATION_BIAS_ID)
    env.reset(seed=0)
    return algorithm(env, learning_rate=0.1, gamma=1.0, exploration_initial_eps=0.1, seed=0).learn(2_000)


CASES: dict[str, Callable[[], TabularQ]] = {
    "tabular_q-Taxi": lambda: taxi_run(TabularQ, 20_000),
    "tabular_q-lambda-Taxi": lambda: taxi_run(TabularQ, 8_000, trace_lambda=0.8),
    "tabular_q-Taxi-info-3envs": lambda: taxi_run(TabularQ, 12_000, n_envs=3, info=True),
    "sarsa-Taxi": lambda: taxi_run(TabularSARSA, 20_000),
    "sarsa-lambda-Taxi": lambda: taxi_run(TabularSARSA, 8_000, trace_lambda=0.8),
    "sarsa-Taxi-info-3envs": lambda: taxi_run(TabularSARSA, 12_000, n_envs=3, info=True),
    "expected_sarsa-Taxi": lambda: taxi_run(ExpectedSARSA, 20_000),
    "double_q-Taxi": lambda: taxi_run(DoubleQ, 20_000),
    "tabular_q-vector-8": lambda: vector_run(TabularQ),
    "sarsa-vector-8": lambda: vector_run(TabularSARSA),
    "expected_sarsa-vector-8": lambda: vector_run(ExpectedSARSA),
    "double_q-vector-8": lambda: vector_run(DoubleQ),
    "tabular_q-MaximizationBias": lambda: bias_run(TabularQ),
    "double_q-MaximizationBias": lambda: bias_run(DoubleQ),
}

# SHA-1s of (q_table, visits, extra tables), learned by the masked code as it first landed.
GOLDEN: dict[str, tuple[str, ...]] = {
    "double_q-MaximizationBias": (
        "1b60bfc212299eb152790694f8fcf1f81a0e16ae",
        "805f1d296a2a0b96da45e1fdb36375aec76ba848",
        "75468a083efc14b56831464c057644bb3f448c5c",
        "929773c9ddfda0a5017befa60d61bbf02520d896",
    ),
    "double_q-Taxi": (
        "4b30399a2454e3afdcb3ec127c03561ab2800e0a",
        "8a8e42e1efb0b7dc228fb18b44ccbe6fc4fc0d2b",
        "5aa74c5b9d5ce48c5718615793bed4899abd0181",
        "d6ffbd79ab0eee4188e9235d782d878ab4edeef9",
    ),
    "double_q-vector-8": (
        "776b7b897d192c328f4bc4127905186793010940",
        "b71b817398595bc07b72ec259f4fed176c5b8296",
        "b9b0c36baae999b8fb87dce6680dff1cc333bdbf",
        "14af1512988923d9a066701b2837e1bd9b8544de",
    ),
    "expected_sarsa-Taxi": (
        "01158ee195318c3b9374a85abddd64d8b6620619",
        "65ce1ab82f389cda183a787927455c8be305e473",
    ),
    "expected_sarsa-vector-8": (
        "0fbc5b13b1a1d1a4868766757cbde9441f009239",
        "47adf1c483a3c201600ca273284bb5b945dd682c",
    ),
    "sarsa-Taxi": ("97433defa6ab2952154a0cfac5f745bcc82f2e13", "39c69d0cc3747c350f96596c697e906bbb117431"),
    "sarsa-Taxi-info-3envs": (
        "b9a5db2f6abec4388c7689f8a4f47d3dbb8d5791",
        "3fadfd3ab47699ce74cb6df48de2edfc4a3a8d92",
    ),
    "sarsa-lambda-Taxi": (
        "f7895c2cf2b0bd7bc91bbf4fae4e5cb588138f26",
        "2db9f518c89b223001ae4f6d0324d86370fcd221",
    ),
    "sarsa-vector-8": (
        "3c937f2c22bacb1f009f68f72a2f4a66d37beb25",
        "646a07cd72914f6920f1073994a71d0ded5e0ecc",
    ),
    "tabular_q-MaximizationBias": (
        "d428638e75770d572f216dbdedb5e8dd2aca3121",
        "08cc704078e3f05bf4205d28429a318465ac9652",
    ),
    "tabular_q-Taxi": (
        "f1eba9198c3cdbbbd620e5ec3d998286edfa5c40",
        "1f17cb5b6994f85431e9479565d64dd1d6c7b6f4",
    ),
    "tabular_q-Taxi-info-3envs": (
        "2ccc282e62c70801ebf7a3fb29b7e0d20ce0eb53",
        "db9f6cdb0ddd9f2a1a920481cd9de38954874acb",
    ),
    "tabular_q-lambda-Taxi": (
        "977938c67d2eae21c5cdd4559a4d6c778ca7b89e",
        "de8a1233c885bd8a5b5e24aab943f99cb1a29ec4",
    ),
    "tabular_q-vector-8": (
        "2954202da88b34d5354de074c523c832d7eb6d48",
        "62ef09e81557f996ce2ca9ca42dea663c18e39e2",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_masked_runs_learn_their_golden_tables(case: str) -> None:
    assert digest(CASES[case]()) == GOLDEN[case]


@pytest.mark.parametrize("case", [name for name in sorted(CASES) if "vector" in name])
def test_the_masked_vector_path_learns_them_without_numba_too(case: str, monkeypatch) -> None:
    monkeypatch.setattr(kernels, "AVAILABLE", False)
    assert digest(CASES[case]()) == GOLDEN[case]


if __name__ == "__main__":
    for name in sorted(CASES):
        sys.stdout.write(f'    "{name}": {digest(CASES[name]())!r},\n')
