"""Golden tables: the SHA-1s of the tables that seeded runs of the presets learn.

A refactor must leave every one of them unchanged; a change that moves one says so in its commit
and in the changelog, and replaces the digest here in the same commit. The budgets are long enough
to cross a refill of the explorer's pending draws (4,096), many episode ends, time-limit
bootstraps and trace resets. To print the digests of the code as it is:
``python tests/test_golden.py``.
"""

from __future__ import annotations

import hashlib
import pathlib
import sys
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import TabularQ
from tabular_sb3.common import kernels
from tabular_sb3.common.presets import get_preset
from tabular_sb3.vector import make_vector_env


def digest(model: TabularQ) -> tuple[str, str]:
    return (
        hashlib.sha1(np.ascontiguousarray(model.q_table).tobytes()).hexdigest(),
        hashlib.sha1(np.ascontiguousarray(model.policy.visits).tobytes()).hexdigest(),
    )


def preset_run(env_id: str, steps: int, preset: str = "default", n_envs: int = 1) -> TabularQ:
    if n_envs == 1:
        return TabularQ(env_id, preset=preset, seed=0).learn(steps)
    found = get_preset(env_id, preset)
    assert found is not None
    env = make_vec_env(found.env_spec().make_env, n_envs=n_envs, seed=0)
    return TabularQ(env, seed=0, **found.hyperparameters).learn(steps)


def env_object_run(env_id: str, steps: int, n_envs: int, **kwargs) -> TabularQ:
    env = make_vec_env(env_id, n_envs=n_envs, seed=0) if n_envs > 1 else gym.make(env_id)
    return TabularQ(env, seed=0, **kwargs).learn(steps)


def resume_run(tmp_dir: pathlib.Path, env_id: str, steps: int) -> TabularQ:
    """``learn(N)``, save, load, ``learn(N, reset_num_timesteps=False)`` on the same env object."""
    model = TabularQ(env_id, seed=0).learn(steps)
    model.save(tmp_dir / "half")
    loaded = TabularQ.load(tmp_dir / "half")
    loaded.set_env(model.get_env(), force_reset=False)
    return loaded.learn(steps, reset_num_timesteps=False)


def vector_run(compiled: bool, steps: int = 60_000) -> TabularQ:
    saved = kernels.AVAILABLE
    kernels.AVAILABLE = compiled
    try:
        envs = make_vector_env("CartPole-v1", num_envs=64)
        envs.reset(seed=0)
        model = TabularQ(envs, learning_rate=0.1, exploration_fraction=0.5, seed=0)
        return model.learn(steps)
    finally:
        kernels.AVAILABLE = saved


CASES: dict[str, Callable[[pathlib.Path], TabularQ]] = {
    "MountainCar-default": lambda _: preset_run("MountainCar-v0", 30_000),
    "MountainCar-default-2envs": lambda _: preset_run("MountainCar-v0", 12_000, n_envs=2),
    "MountainCar-grid": lambda _: preset_run("MountainCar-v0", 40_000, preset="grid"),
    "MountainCar-lab": lambda _: preset_run("MountainCar-v0", 20_000, preset="lab"),
    "CartPole-default": lambda _: preset_run("CartPole-v1", 30_000),
    "Taxi-default": lambda _: preset_run("Taxi-v4", 30_000),
    "Taxi-traces": lambda _: env_object_run("Taxi-v4", 12_000, 1, learning_rate=0.5, trace_lambda=0.8),
    "FrozenLake-3envs": lambda _: preset_run("FrozenLake-v1", 15_000, n_envs=3),
    "FrozenLake-3envs-traces": lambda _: env_object_run(
        "FrozenLake-v1", 9_000, 3, trace_lambda=0.5, q_init=(-0.1, 0.1)
    ),
    "Blackjack-default": lambda _: preset_run("Blackjack-v1", 20_000),
    "CliffWalking-default": lambda _: preset_run("CliffWalking-v1", 20_000),
    "Taxi-resume": lambda tmp: resume_run(tmp, "Taxi-v4", 10_000),
    "MountainCar-default-resume": lambda tmp: resume_run(tmp, "MountainCar-v0", 8_000),
    "CartPole-vector-64-numpy": lambda _: vector_run(compiled=False),
    "CartPole-vector-64-compiled": lambda _: vector_run(compiled=True),
}

# (q_table, visits) SHA-1s, learned by the code of 182e144.
GOLDEN: dict[str, tuple[str, str]] = {
    "MountainCar-default": (
        "a5a2f482aba805f25f854cac981883a14bc40ca0",
        "2ff291dc65ee83eb0dfe9efea8885f228f552fd5",
    ),
    "MountainCar-default-2envs": (
        "3880b31ad77b981d6baa3ea9dd6f6aa88d0a6392",
        "c8322224fd683b6c6d1d4a4a0d408a338349adf3",
    ),
    "MountainCar-grid": (
        "eca96a64eb7cc9789dfbb51391dbfec63ea02053",
        "2889642506301892a613472ec8e160c60630d96e",
    ),
    "MountainCar-lab": (
        "edba1bfd5301b2e4913c5f435f604348bd3b2294",
        "3ce933ea6dc65c3335e17c51a25c0dba2143ad6d",
    ),
    "CartPole-default": (
        "f9b3f9b0a5ca4b86d601ef39e83650ba36cbc1c6",
        "86ce0b6b94e81b73dce68aaf31a3f659897f16a6",
    ),
    "Taxi-default": ("87cc1822916af6e1a7afe2779462f2facf46b5d0", "1703a3dfcd8ca0af81e4385e32b31f8993a8ff8d"),
    "Taxi-traces": ("78c65f556e8cc76bd9642fa1f2d1ae29438ffaf8", "a003c19ad34a48560e9eacc9636d2aeb1fb25fdb"),
    "FrozenLake-3envs": (
        "30fb025357f80028c585b6873bfd365c133fa723",
        "306cec929e0087116a171ec3386da8405f89261b",
    ),
    "FrozenLake-3envs-traces": (
        "358a1cebc6fb26bc3bf0b4c6c4b770c64aa5cea3",
        "594173b3e568de93ff54da9869bf84675324efbd",
    ),
    "Blackjack-default": (
        "c599400adfca656e8d17ac53d59ac2907aa6c3bc",
        "6d1949e85591aada88c071adf761df964a4905cb",
    ),
    "CliffWalking-default": (
        "2a746c1c8ef581b003e4152b97a04726586b2cb9",
        "ea3928b786016dcf63e8b6df84b0502981586fe9",
    ),
    "Taxi-resume": ("5638ad8bed82afea8321554cb96b204d08d6603e", "df763376a74ad4625d018479b96763ecc51834b8"),
    "MountainCar-default-resume": (
        "d6ea69179f33c3b42a55f6cee6d9718bd29fb5c6",
        "edf2bf67babb82d0ce6beed1188d5bd18f752253",
    ),
    "CartPole-vector-64-numpy": (
        "0577fb1f5e81adafcc7b38368033861708471bdc",
        "20a34491e48f6469e2e1ee5c3f6f6892f66014e8",
    ),
    "CartPole-vector-64-compiled": (
        "0577fb1f5e81adafcc7b38368033861708471bdc",
        "20a34491e48f6469e2e1ee5c3f6f6892f66014e8",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_seeded_runs_learn_the_golden_tables(case, tmp_path):
    if case.endswith("compiled") and not kernels.AVAILABLE:
        pytest.skip("the fast extra (numba) is not installed")
    assert digest(CASES[case](tmp_path)) == GOLDEN[case]


if __name__ == "__main__":
    import tempfile

    for name, run in CASES.items():
        if name.endswith("compiled") and not kernels.AVAILABLE:
            continue
        with tempfile.TemporaryDirectory() as folder:
            print(f"    {name!r}: {digest(run(pathlib.Path(folder)))!r},", file=sys.stdout, flush=True)
