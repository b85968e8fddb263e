"""Per-observation cost of discretizing a single observation, all measured in one run.

Compares the course lab's inline rounding, Gymnasium's ``DiscretizeObservation.observation`` and
``tabular_sb3.common.wrappers.DiscretizeObservation.observation`` on MountainCar (2 dims) and CartPole
(4 dims), over observations from random rollouts. Each figure is the best of several repeats, in
nanoseconds per observation, including the cost of a Python loop and call (printed as "loop").

Run: ``python benchmarks/discretizer.py [--number 200] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import timeit
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import DiscretizeObservation as GymDiscretizeObservation
from gymnasium.wrappers import TransformObservation

from tabular_sb3.bench import rollout_observations
from tabular_sb3.common.wrappers import DiscretizeObservation

CARTPOLE_LOW = [-4.8, -4.0, -0.418, -4.0]
CARTPOLE_HIGH = [4.8, 4.0, 0.418, 4.0]


def ns_per_obs(fn: Callable[[Any], Any], observations: list[np.ndarray], number: int, repeat: int) -> float:
    def loop() -> None:
        for obs in observations:
            fn(obs)

    best = min(timeit.repeat(loop, number=number, repeat=repeat))
    return best / (number * len(observations)) * 1e9


def build_candidates() -> dict[str, tuple[Callable[[Any], Any], str]]:
    mc_space = gym.make("MountainCar-v0").observation_space
    assert isinstance(mc_space, gym.spaces.Box)
    mc_low = mc_space.low
    cp_low = np.array(CARTPOLE_LOW, dtype=np.float32)
    cp_box = gym.spaces.Box(cp_low, np.array(CARTPOLE_HIGH, dtype=np.float32), dtype=np.float32)
    # Gymnasium's wrapper refuses CartPole's infinite bounds, so give it the same finite box.
    cp_finite = TransformObservation(gym.make("CartPole-v1"), lambda o: o, observation_space=cp_box)
    lab_cp_bins = [np.linspace(lo, hi, 20) for lo, hi in zip(CARTPOLE_LOW, CARTPOLE_HIGH, strict=True)]

    def lab_mountaincar(s: np.ndarray) -> np.ndarray:
        return np.round((s - mc_low) * np.array([10, 100])).astype(int)

    def lab_rounding_cartpole(s: np.ndarray) -> np.ndarray:
        # The same expression with four scales: the 4-dim analogue of the lab's inline rounding.
        return np.round((s - cp_low) * np.array([2, 2, 20, 2])).astype(int)

    def lab_digitize_cartpole(s: np.ndarray) -> tuple[int, ...]:
        # The lab's own CartPole discretize_state.
        return tuple(int(np.digitize(s[i], lab_cp_bins[i]) - 1) for i in range(4))

    ours_mc = DiscretizeObservation(gym.make("MountainCar-v0"), spacing=(0.1, 0.01))
    ours_cp = DiscretizeObservation(gym.make("CartPole-v1"), 20, low=CARTPOLE_LOW, high=CARTPOLE_HIGH)
    ours_cp_md = DiscretizeObservation(
        gym.make("CartPole-v1"), 20, True, low=CARTPOLE_LOW, high=CARTPOLE_HIGH
    )
    return {
        "loop (no-op call)": ((lambda s: None), "mc"),
        "lab inline rounding, MountainCar": (lab_mountaincar, "mc"),
        "lab-style rounding, CartPole (4 scales)": (lab_rounding_cartpole, "cp"),
        "lab digitize_state, CartPole": (lab_digitize_cartpole, "cp"),
        "gymnasium wrapper, MountainCar 19x15": (
            GymDiscretizeObservation(gym.make("MountainCar-v0"), (19, 15)).observation,
            "mc",
        ),
        "gymnasium wrapper, CartPole 20^4": (GymDiscretizeObservation(cp_finite, 20).observation, "cp"),
        "ours, MountainCar lab grid (spacing)": (ours_mc.observation, "mc"),
        "ours, CartPole 20^4 uniform": (ours_cp.observation, "cp"),
        "ours, CartPole 20^4 multidiscrete": (ours_cp_md.observation, "cp"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=200, help="passes over the observations per repeat")
    parser.add_argument("--repeat", type=int, default=5, help="repeats; the best is reported")
    parser.add_argument("--observations", type=int, default=100, help="observations per environment")
    args = parser.parse_args()

    observations = {
        "mc": rollout_observations("MountainCar-v0", args.observations),
        "cp": rollout_observations("CartPole-v1", args.observations),
    }
    results = {
        name: ns_per_obs(fn, observations[env], args.number, args.repeat)
        for name, (fn, env) in build_candidates().items()
    }
    reference = results["lab inline rounding, MountainCar"]
    width = max(map(len, results))
    print(f"{'candidate':<{width}}  {'ns/obs':>8}  {'/ lab inline':>12}")
    for name, ns in results.items():
        print(f"{name:<{width}}  {ns:8.0f}  {ns / reference:12.2f}")
    pairs = {
        "MountainCar": ("ours, MountainCar lab grid (spacing)", "gymnasium wrapper, MountainCar 19x15"),
        "CartPole": ("ours, CartPole 20^4 uniform", "gymnasium wrapper, CartPole 20^4"),
    }
    for env, (ours_name, gym_name) in pairs.items():
        ours, theirs = results[ours_name], results[gym_name]
        print(f"{env}: ours / lab inline = {ours / reference:.2f}, gymnasium / ours = {theirs / ours:.2f}")


if __name__ == "__main__":
    main()
