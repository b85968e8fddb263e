"""Golden tables of NStepSARSA: the SHA-1s of the tables that seeded runs of n-step SARSA learn.

With ``n_steps=1`` they are SARSA's own golden tables (``test_golden_family.py``), bit for bit;
with ``n_steps > 1`` they are NStepSARSA's as it first landed. As there, a refactor leaves every
digest unchanged, and a change that moves one says so and replaces it in the same commit. To print
the digests of the code as it is: ``python tests/test_golden_n_step_sarsa.py``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import pytest
from test_golden_family import GOLDEN as FAMILY_GOLDEN
from test_golden_family import digest, preset_run

from tabular_sb3 import NStepSARSA, TabularQ


def run(env_id: str, steps: int, n_steps: int, n_envs: int = 1) -> Callable[[], TabularQ]:
    return lambda: preset_run(NStepSARSA, env_id, steps, n_envs=n_envs, n_steps=n_steps)


# n_steps=1: the runs of SARSA's golden cases of the same names.
AS_SARSA: dict[str, Callable[[], TabularQ]] = {
    "sarsa-Taxi": run("Taxi-v4", 20_000, 1),
    "sarsa-CliffWalking": run("CliffWalking-v1", 20_000, 1),
    "sarsa-FrozenLake-3envs": run("FrozenLake-v1", 9_000, 1, n_envs=3),
}

CASES: dict[str, Callable[[], TabularQ]] = {
    "n4-Taxi": run("Taxi-v4", 20_000, 4),
    "n8-CliffWalking": run("CliffWalking-v1", 20_000, 8),
    "n3-FrozenLake-3envs": run("FrozenLake-v1", 9_000, 3, n_envs=3),
    "n4-MountainCar-tiles": run("MountainCar-v0", 8_000, 4),
    "n16-Blackjack": run("Blackjack-v1", 10_000, 16),
}

# SHA-1s of (q_table, visits), learned by NStepSARSA as it first landed.
GOLDEN: dict[str, tuple[str, ...]] = {
    "n4-Taxi": ("1ce9bd72d32c149dc12624597e98350d7c10c8ca", "3296a983693b645308cf01019f7bd76122b922c1"),
    "n8-CliffWalking": (
        "fc507b27616ac5ad7fe9b6d5bf8128731ed1569a",
        "dbc2a62f0333fb54863b52e07c16b004a693124e",
    ),
    "n3-FrozenLake-3envs": (
        "042e538e161bcb06f0516d1541c188ea7f16a838",
        "2d30c89825423ba9f6a4d3b48661120dddd3d9c3",
    ),
    "n4-MountainCar-tiles": (
        "fd00ede97da2957988bfe8fbcd670fd3784a896a",
        "494b39489f244f79aba9e1e71134700ce5c14253",
    ),
    "n16-Blackjack": ("77195444730147caa1cc31443551302d81af9b8d", "2706135dc4ccd32c3274ddd7e623a71c3b047f7c"),
}


@pytest.mark.parametrize("case", list(AS_SARSA))
def test_one_step_runs_learn_sarsas_golden_tables(case):
    assert digest(AS_SARSA[case]()) == FAMILY_GOLDEN[case]


@pytest.mark.parametrize("case", list(CASES))
def test_seeded_n_step_runs_learn_the_golden_tables(case):
    assert digest(CASES[case]()) == GOLDEN[case]


if __name__ == "__main__":
    for name, learn in CASES.items():
        print(f"    {name!r}: {digest(learn())!r},", file=sys.stdout, flush=True)
