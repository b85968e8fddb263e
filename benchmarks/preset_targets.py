"""Check the presets' learning targets, as the issue states them, per seed.

For each seed: ``TabularQ(env_id, seed=seed).learn(total)`` with a greedy evaluation of 100
episodes every 2,000 steps (SB3's ``evaluate_policy``, on an env built like the model's) until the solved
threshold is first reached, then every ``--late-every`` steps, and a final 100-episode evaluation.
It prints, per seed, the first step at which the threshold was reached, every later evaluation,
the final return and the training steps per second (evaluation excluded), and writes JSON.

Run: ``python benchmarks/preset_targets.py MountainCar-v0 --total 1000000`` (minutes per seed),
``python benchmarks/preset_targets.py CartPole-v1 --total 200000``.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from tabular_sb3 import TabularQ
from tabular_sb3.common.schedules import schedule_from_json
from tabular_sb3.compare.config import SOLVED_THRESHOLDS


class TargetTracker(BaseCallback):
    """Evaluates every ``early_every`` steps until the threshold is reached, then every ``late_every``."""

    def __init__(self, threshold: float, early_every: int, late_every: int, episodes: int) -> None:
        super().__init__()
        self.threshold, self.early_every, self.late_every, self.episodes = (
            threshold,
            early_every,
            late_every,
            episodes,
        )
        self.first_reached: int | None = None
        self.evaluations: list[tuple[int, float]] = []
        self.eval_seconds = 0.0
        self._next = early_every

    def _init_callback(self) -> None:
        self.eval_env = Monitor(self.model.make_env())  # type: ignore[attr-defined]

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        started = time.perf_counter()
        mean, _ = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.episodes, warn=False)
        self.eval_seconds += time.perf_counter() - started
        self.evaluations.append((self.num_timesteps, float(mean)))
        if self.first_reached is None and mean >= self.threshold:
            self.first_reached = self.num_timesteps
        every = self.early_every if self.first_reached is None else self.late_every
        self._next = (self.num_timesteps // every + 1) * every
        return True


def check_seed(env_id: str, seed: int, total: int, late_every: int, episodes: int, **overrides: Any) -> dict:
    model = TabularQ(env_id, seed=seed, **overrides)
    tracker = TargetTracker(SOLVED_THRESHOLDS[env_id], 2_000, late_every, episodes)
    started = time.perf_counter()
    model.learn(total, callback=tracker)
    seconds = time.perf_counter() - started - tracker.eval_seconds
    final, _ = evaluate_policy(model, Monitor(model.make_env()), n_eval_episodes=episodes, warn=False)
    after = [
        mean for step, mean in tracker.evaluations if tracker.first_reached and step > tracker.first_reached
    ]
    return {
        "seed": seed,
        "first_reached": tracker.first_reached,
        "evaluations_after": after,
        "min_after": min(after) if after else None,
        "final": float(final),
        "train_steps_per_second": total / seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env_id")
    parser.add_argument("--total", type=int, default=200_000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--late-every", type=int, default=50_000)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--json", default=None)
    parser.add_argument(
        "--override",
        default="{}",
        help="hyperparameters replacing the preset's, as JSON (schedules as in model files)",
    )
    args = parser.parse_args()
    overrides = {
        name: schedule_from_json(value, name) if isinstance(value, dict) else value
        for name, value in json.loads(args.override).items()
    }
    results = []
    for seed in range(args.seeds):
        result = check_seed(args.env_id, seed, args.total, args.late_every, args.episodes, **overrides)
        results.append(result)
        print(json.dumps(result), flush=True)
    if args.json:
        with open(args.json, "w") as file:
            json.dump({"env_id": args.env_id, "total": args.total, "results": results}, file, indent=2)


if __name__ == "__main__":
    main()
