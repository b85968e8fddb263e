"""A Gymnasium vector env's step is checked before any kernel reads it: arrays of the wrong length,
observations of the wrong shape and malformed infos are a ``ValueError`` naming what is wrong, on
the numpy path and the compiled one, and the table is left as it was."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from conftest import TinyChain
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv

from tabular_sb3 import TabularQ, TabularSARSA
from tabular_sb3.common import kernels
from tabular_sb3.common.vector_adapter import VectorEnvAdapter

N_ENVS = 3
Step = tuple[Any, Any, Any, Any, dict[str, Any]]


class HostileStep(VectorEnv):
    """Three TinyChains whose step is rewritten by ``damage`` before the adapter sees it."""

    def __init__(self, damage: Callable[[Step], Step]) -> None:
        self.envs = SyncVectorEnv([TinyChain] * N_ENVS, autoreset_mode=AutoresetMode.NEXT_STEP)
        self.damage = damage
        self.num_envs = N_ENVS
        self.metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}
        self.single_observation_space = self.envs.single_observation_space
        self.single_action_space = self.envs.single_action_space
        self.observation_space = self.envs.observation_space
        self.action_space = self.envs.action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        return self.envs.reset(seed=seed, options=options)

    def step(self, actions: Any) -> Step:
        return self.damage(self.envs.step(actions))


def _with(position: int, value: Callable[[Any], Any]) -> Callable[[Step], Step]:
    def damage(step: Step) -> Step:
        parts = list(step)
        parts[position] = value(parts[position])
        return tuple(parts)  # type: ignore[return-value]

    return damage


LENGTHS = {"too long by 1": N_ENVS + 1, "too long by 1,000": N_ENVS + 1_000, "too short": 2, "length 1": 1}
CASES: dict[str, tuple[Callable[[Step], Step], str]] = {
    **{
        f"{name} {what}": (_with(position, lambda a, n=n: np.resize(a, n)), rf"{name} of shape \({n},\)")
        for what, n in LENGTHS.items()
        for position, name in ((1, "rewards"), (2, "terminated"), (3, "truncated"))
    },
    "rewards 1,000,000 long": (_with(1, lambda a: np.zeros(1_000_000, np.float32)), r"rewards of shape"),
    "rewards None": (_with(1, lambda a: None), r"rewards of shape \(\)"),
    "terminated None": (_with(2, lambda a: None), r"terminated of shape \(\)"),
    "observations too short": (_with(0, lambda o: o[:2]), r"observations of shape \(2,\)"),
    "observations too long": (_with(0, lambda o: np.resize(o, 5)), r"observations of shape \(5,\)"),
    "an info mask too short": (
        _with(4, lambda info: {"x": np.zeros(N_ENVS), "_x": np.ones(2, dtype=bool)}),
        r"info mask '_x' has shape \(2,\)",
    ),
    "info values too short": (
        _with(4, lambda info: {"x": np.zeros(1), "_x": np.ones(N_ENVS, dtype=bool)}),
        r"info\['x'\] does not hold a value per env",
    ),
}


@pytest.mark.parametrize(
    "compiled",
    [False, *([True] if kernels.AVAILABLE else [])],
    ids=lambda compiled: "numba" if compiled else "numpy",
)
@pytest.mark.parametrize("algo", [TabularQ, TabularSARSA])
@pytest.mark.parametrize("case", list(CASES))
def test_a_malformed_vector_step_is_refused_before_any_write(case, algo, compiled, monkeypatch):
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    damage, message = CASES[case]
    model = algo(HostileStep(damage), seed=0)
    with pytest.raises(ValueError, match=message):
        model.learn(30)
    assert not model.q_table.any()
    assert not model.policy.visits.any()


def test_a_vector_env_of_no_envs_is_refused():
    envs = HostileStep(lambda step: step)
    envs.num_envs = 0
    with pytest.raises(ValueError, match="at least one env, got num_envs=0"):
        VectorEnvAdapter(envs)
