"""Golden tables of Dyna-Q: the SHA-1s of the tables, the learned model and the planning
generator's state that seeded DynaQ runs reach (the Dyna Maze, presets, three envs, Dyna-Q+).

As in ``test_golden_family.py``: a refactor must leave every digest unchanged, and a change that
moves one says so and replaces it in the same commit. To print the digests of the code as it is:
``python tests/test_golden_dyna_q.py``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable

import pytest
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import DynaQ

BOOK = {"learning_rate": 0.1, "gamma": 0.95, "exploration_initial_eps": 0.1, "exploration_final_eps": 0.1}


def digest(model: DynaQ) -> tuple[str, ...]:
    state = json.dumps(
        [model.dyna_model.to_json(), model._planning_rng.bit_generator.state], sort_keys=True
    ).encode()
    arrays = (model.q_table.tobytes(), model.policy.visits.tobytes(), state)
    return tuple(hashlib.sha1(content).hexdigest() for content in arrays)


CASES: dict[str, Callable[[], DynaQ]] = {
    "maze-n5": lambda: DynaQ("tabular_sb3/DynaMaze-v0", planning_steps=5, seed=0, **BOOK).learn(3_000),
    "maze-n50": lambda: DynaQ("tabular_sb3/DynaMaze-v0", planning_steps=50, seed=1, **BOOK).learn(1_500),
    "maze-plus": lambda: DynaQ(
        "tabular_sb3/DynaMaze-v0", planning_steps=10, kappa=1e-3, seed=2, **BOOK
    ).learn(2_000),
    "Taxi-n5": lambda: DynaQ("Taxi-v4", planning_steps=5, seed=0).learn(10_000),
    "CliffWalking-n3": lambda: DynaQ("CliffWalking-v1", planning_steps=3, seed=0).learn(8_000),
    "FrozenLake-3envs": lambda: DynaQ(
        make_vec_env("FrozenLake-v1", n_envs=3, seed=0), planning_steps=4, seed=0
    ).learn(6_000),
    "CartPole-grid-float32": lambda: DynaQ(
        "CartPole-v1", planning_steps=2, seed=0, policy_kwargs={"dtype": "float32"}
    ).learn(4_000),
}

# SHA-1s of (q_table, visits, the model and planning generator), learned by Dyna-Q as it first landed.
GOLDEN: dict[str, tuple[str, ...]] = {
    "maze-n5": (
        "4d8e39d036be9944803aa48be21918ce0a367682",
        "5f05296e2178e53dffbb14eeb75ce38a7b12e336",
        "225af0ee1ab959dcdfec668d79924775185665ba",
    ),
    "maze-n50": (
        "6419aeb85dddf8c67bbd7c04bd5974bf6eadd0f9",
        "e91c302b05445e2755d2e7604db1505631d87fb6",
        "100d7dd2b863a80f0b682ba6838a8c5df3575d3e",
    ),
    "maze-plus": (
        "77be7b0d07dac89a60e993daab0897c74b19ac1a",
        "839e160e2677777b4c88d9a54c550b1251fc4a30",
        "fe8ce3cd2939532ce93b67a5091d094a0fba51f4",
    ),
    "Taxi-n5": (
        "b3748b0585cf986df4d58e9c4fcf0b5b22aa290a",
        "24dc0296359949c9cee4c724e0a61f0a408f6785",
        "b998dbca762546bfdac3d4a170ac982d338a0990",
    ),
    "CliffWalking-n3": (
        "3467df4d82ce85c9262b92b4822fc7de622943c7",
        "02e1e0798efe930b0c3fbf72aec989ed8dc3d208",
        "3aacaa2da7503fd7e703294a9430bcabbc5b1849",
    ),
    "FrozenLake-3envs": (
        "5d5c70bf2218df8daf8d490e86224c0889801f18",
        "c190aa2c0a5971cc830b1ff06e24d753ba5773b3",
        "41df3c049c7e0cd4845f6eb20a8a8df4646f1f91",
    ),
    "CartPole-grid-float32": (
        "b733693265a38ab70f134639a93da1300acb8417",
        "1d27c0b3bb2f643b0bf15f1ead4570376ca740bf",
        "f75a19da689e83a94a3e620c234ed1d94bb43ebb",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_seeded_dyna_q_runs_learn_the_golden_tables(case):
    assert digest(CASES[case]()) == GOLDEN[case]


if __name__ == "__main__":
    for name, run in CASES.items():
        print(f"    {name!r}: {digest(run())!r},", file=sys.stdout, flush=True)
