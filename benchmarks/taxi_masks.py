"""Taxi-v4 with and without its action masks: the env steps each algorithm takes until its greedy
policy earns the optimal return (within 0.1).

    python benchmarks/taxi_masks.py              # the docs' row (several minutes)
    python benchmarks/taxi_masks.py --seeds 2    # quicker

Each run learns with the Taxi-v4 preset's settings (step size 0.5, gamma 0.99, epsilon from 1 to
0.05 over the first 10% of a 100,000-step budget) on ``gym.make("Taxi-v4")``; the masked run's
env is wrapped in :class:`~tabular_sb3.common.masks.ActionMasker`, which reads Taxi's
``info["action_mask"]``. Every 1,000 steps the greedy policy (among the valid actions for the
masked run, as ``predict(..., action_masks=...)`` chooses) is evaluated exactly against value
iteration's undiscounted optimum (``Optimum.value_gap``: the optimal expected return, about 8,
minus the policy's, over Taxi's 300 start states); a run stops once the gap is under 0.1, less
than a tenth of a step per episode. An exact 0 is not a good target at these budgets: a few
rarely visited start states keep a step too many long after the rest is optimal.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.common.masks import ActionMasker
from tabular_sb3.common.optimum import Optimum, value_iteration

BUDGET, EVERY, TOLERANCE = 100_000, 1_000, 0.1
SETTINGS = {"learning_rate": 0.5, "gamma": 0.99, "exploration_fraction": 0.1}


class UntilOptimal(BaseCallback):
    """Stop at the first check where the greedy policy is optimal, and keep that timestep."""

    def __init__(self, optimum: Optimum, valid: np.ndarray | None) -> None:
        super().__init__()
        self.optimum, self.valid = optimum, valid
        self.reached: int | None = None

    def _on_step(self) -> bool:
        if self.num_timesteps % EVERY:
            return True
        q = self.model.q_table  # type: ignore[attr-defined]
        greedy = (q if self.valid is None else np.where(self.valid, q, -np.inf)).argmax(axis=1)
        if self.optimum.value_gap(greedy) < TOLERANCE:
            self.reached = self.num_timesteps
            return False
        return True


def steps_to_optimal(algo: type, masked: bool, seed: int, optimum: Optimum, valid: np.ndarray) -> int | None:
    env = gym.make("Taxi-v4")
    env.reset(seed=seed)
    callback = UntilOptimal(optimum, valid if masked else None)
    algo(ActionMasker(env) if masked else env, seed=seed, **SETTINGS).learn(BUDGET, callback=callback)
    return callback.reached


def summary(found: list[int | None]) -> str:
    reached = [steps for steps in found if steps is not None]
    if not reached:
        return f"no seed within {BUDGET // 1000}k"
    missing = len(found) - len(reached)
    text = f"{np.median(reached) / 1000:.0f}k ({min(reached) / 1000:.0f}k to {max(reached) / 1000:.0f}k"
    plural = "s" if missing > 1 else ""
    return text + (f"; {missing} seed{plural} not within {BUDGET // 1000}k)" if missing else ")")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1 to N (default 5)")
    args = parser.parse_args()
    env = gym.make("Taxi-v4")
    valid = np.array([env.unwrapped.action_mask(s) for s in range(500)]).astype(bool)  # type: ignore[attr-defined]
    optimum = value_iteration(env, gamma=1.0)  # the return itself, undiscounted
    print("| Taxi-v4 | without masks | with masks |")
    print("| --- | --- | --- |")
    for algo in TABULAR_ALGORITHMS.values():
        cells = []
        for masked in (False, True):
            found = [
                steps_to_optimal(algo, masked, seed, optimum, valid) for seed in range(1, args.seeds + 1)
            ]
            cells.append(summary(found))
        print(f"| {algo.__name__} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
