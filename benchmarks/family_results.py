"""The tabular family's results table: each algorithm's greedy return after a fixed budget, over seeds.

    python benchmarks/family_results.py              # the docs' table (a few minutes)
    python benchmarks/family_results.py --seeds 2    # quicker

Each algorithm runs with the env id's preset (the same for every algorithm, except that Expected
SARSA and Double Q drop a preset's trace lambda); the greedy policy is then evaluated with
``evaluate_policy`` on a fresh env with a 200-step limit.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from tabular_sb3.algorithms import TABULAR_ALGORITHMS

# (env id, training timesteps, evaluation episodes): deterministic envs need one episode.
BUDGETS = (("CliffWalking-v1", 20_000, 1), ("FrozenLake-v1", 50_000, 100), ("Taxi-v4", 100_000, 20))


def greedy_return(algo: type, env_id: str, steps: int, episodes: int, seed: int) -> float:
    model = algo(env_id, seed=seed).learn(steps)
    env = Monitor(gym.make(env_id, max_episode_steps=200))
    env.reset(seed=1_000 + seed)
    mean, _ = evaluate_policy(model, env, n_eval_episodes=episodes)
    return float(mean)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1 to N (default 5)")
    args = parser.parse_args()
    print("| env | timesteps | " + " | ".join(a.__name__ for a in TABULAR_ALGORITHMS.values()) + " |")
    print("| --- | --- |" + " --- |" * len(TABULAR_ALGORITHMS))
    for env_id, steps, episodes in BUDGETS:
        cells = []
        for algo in TABULAR_ALGORITHMS.values():
            values = [greedy_return(algo, env_id, steps, episodes, seed) for seed in range(1, args.seeds + 1)]
            cells.append(f"{np.mean(values):.2f} ({min(values):.2f} to {max(values):.2f})")
        print(f"| {env_id} | {steps:,} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
