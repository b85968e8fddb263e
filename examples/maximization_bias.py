"""Sutton & Barto's maximization bias (Example 6.7, Figure 6.5), reproduced with the package.

The env is the package's ``tabular_sb3/MaximizationBias-v0`` (``tabular_sb3.envs``), the book's
MDP: from A, "right" (action 1) ends the episode and "left" (action 0) leads to B, whose every
action (ten) ends it with a reward drawn from N(-0.1, 1). A's two valid actions come from the
env's ``action_masks()``, which the algorithms read by themselves. Epsilon 0.1, step size 0.1,
gamma 1 and Q = 0, for 300 episodes (stopped by SB3's ``StopTrainingOnMaxEpisodes``), averaged
over 1,000 runs for each registered tabular algorithm. The figure shows the percentage of
episodes whose action from A was "left", with the optimal epsilon-greedy line: a random action
in A is "left" half the time, so the optimal agent goes left 0.1 / 2 = 5% of the time.

:func:`hand_reproduction` is an independent plain-numpy version of the book's two-action MDP
(Q-learning and Double Q-learning, written from the book's pseudocode), which the script runs
beside the package's classes to compare (``--no-hand`` skips it).

Run from the repository root (``--quick`` is a smoke test of a few runs, well under a minute)::

    python examples/maximization_bias.py --out book_outputs
    python examples/maximization_bias.py --quick --out book_outputs
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from book_common import algorithm_names, constant_model, learn_episodes, spread, write_json

from tabular_sb3.envs.maximization_bias import B_ACTIONS, MaximizationBiasEnv, optimal_left_share

EPSILON, STEP_SIZE = 0.1, 0.1
EARLY_EPISODES = 100  # the book's contrast: the share of left actions over the first 100 episodes


def went_left(info: dict[str, Any]) -> float | None:
    """1 or 0 at the step from A (the env reports it), None at B's."""
    left = info.get("left")
    return None if left is None else float(left)


def run_bias(name: str, seed: int, episodes: int) -> np.ndarray:
    """One run: whether each episode's action from A was "left" (1) or not (0)."""
    env = MaximizationBiasEnv()
    env.reset(seed=seed)
    return learn_episodes(constant_model(name, env, EPSILON, STEP_SIZE, seed), episodes, went_left)


def _epsilon_greedy(values: np.ndarray, rng: np.random.Generator) -> int:
    """The book's epsilon-greedy choice: a uniform action with probability epsilon, else the
    best, ties broken at random."""
    if rng.random() < EPSILON:
        return int(rng.integers(len(values)))
    return int(rng.choice(np.flatnonzero(values == values.max())))


def hand_run(double: bool, rng: np.random.Generator, episodes: int) -> np.ndarray:
    """One run of the book's MDP in plain numpy, A with its two actions (0 left, 1 right):
    whether each episode went left from A. Q-learning, or Double Q-learning (two tables, the
    behaviour epsilon-greedy on their sum, each update teaching one at random)."""
    tables = [[np.zeros(2), np.zeros(B_ACTIONS)] for _ in range(2 if double else 1)]
    lefts = np.zeros(episodes)
    for episode in range(episodes):
        state, done = 0, False
        while not done:
            action = _epsilon_greedy(sum(table[state] for table in tables), rng)
            if state == 0:
                lefts[episode] = action == 0
                reward, following, done = 0.0, (1 if action == 0 else None), action == 1
            else:
                reward, following, done = float(rng.normal(-0.1, 1.0)), None, True
            own = rng.integers(2) if double else 0
            learner, valuer = tables[own], tables[1 - own] if double else tables[own]
            next_value = 0.0
            if following is not None:
                best = int(np.argmax(learner[following]))  # its lowest index is as good as any
                next_value = valuer[following][best]
            learner[state][action] += STEP_SIZE * (reward + next_value - learner[state][action])
            state = following if following is not None else state
    return lefts


def hand_reproduction(runs: int, episodes: int, seed: int = 0) -> dict[str, Any]:
    """The book's Q-learning and Double Q-learning by hand, the same summary as the package's."""
    rng = np.random.default_rng(seed)
    early = min(EARLY_EPISODES, episodes)
    results = {}
    for name, double in (("q_learning", False), ("double_q_learning", True)):
        lefts = np.stack([hand_run(double, rng, episodes) for _ in range(runs)])
        results[name] = {
            "left_share": lefts.mean(axis=0).tolist(),
            "early_left_share": spread(lefts[:, :early].mean(axis=1)),
            "late_left_share": spread(lefts[:, -early:].mean(axis=1)),
        }
    return results


def bias_experiment(
    names: Sequence[str], runs: int, episodes: int, seed: int = 0, hand: bool = False
) -> dict[str, Any]:
    """Every algorithm's share of left actions per episode over ``runs`` seeded runs (and the
    hand reproduction's, with ``hand``)."""
    results: dict[str, Any] = {}
    early = min(EARLY_EPISODES, episodes)
    for name in names:
        lefts = np.stack([run_bias(name, seed + run, episodes) for run in range(runs)])
        results[name] = {
            "left_share": lefts.mean(axis=0).tolist(),
            "early_left_share": spread(lefts[:, :early].mean(axis=1)),
            "late_left_share": spread(lefts[:, -early:].mean(axis=1)),
        }
    found: dict[str, Any] = {
        "settings": {
            "epsilon": EPSILON,
            "step_size": STEP_SIZE,
            "gamma": 1.0,
            "runs": runs,
            "episodes": episodes,
            "seed": seed,
            "early_episodes": early,
            "optimal_left_share": optimal_left_share(EPSILON),
        },
        "algorithms": results,
    }
    if hand:
        found["hand_reproduction"] = hand_reproduction(runs, episodes, seed)
    return found


def plot_bias(results: dict[str, Any], path: pathlib.Path) -> None:
    """The percentage of left actions from A per episode, with the optimal line, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.4, 4.2))
    for name, found in results["algorithms"].items():
        axes.plot(
            np.arange(1, len(found["left_share"]) + 1), 100 * np.asarray(found["left_share"]), label=name
        )
    for name, found in results.get("hand_reproduction", {}).items():
        share = 100 * np.asarray(found["left_share"])
        axes.plot(np.arange(1, len(share) + 1), share, linestyle=":", color="gray", label=f"{name} (by hand)")
    optimal = 100 * results["settings"]["optimal_left_share"]
    axes.axhline(optimal, color="k", linestyle="--", linewidth=1, label=f"optimal ({optimal:g}%)")
    axes.set_ylim(0, 100)
    axes.set_xlabel("episode")
    axes.set_ylabel("% left actions from A")
    axes.set_title(f"Maximization bias, mean of {results['settings']['runs']} runs")
    axes.legend(loc="upper right")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="100 runs of 300 episodes: a smoke test")
    parser.add_argument("--runs", type=int, help="runs per algorithm (default 1000; --quick 100)")
    parser.add_argument("--episodes", type=int, default=300, help="episodes per run")
    parser.add_argument("--algos", nargs="*", help="registered algorithm names (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="the first run's seed")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("book_outputs"))
    parser.add_argument("--no-hand", action="store_true", help="skip the plain-numpy reproduction")
    args = parser.parse_args(argv)
    runs = args.runs or (100 if args.quick else 1000)
    results = bias_experiment(algorithm_names(args.algos), runs, args.episodes, args.seed, not args.no_hand)
    write_json(args.out / "maximization_bias.json", results)
    plot_bias(results, args.out / "maximization_bias.png")
    for name, found in {**results["algorithms"], **results.get("hand_reproduction", {})}.items():
        early, late = found["early_left_share"], found["late_left_share"]
        print(
            f"{name}: left from A {100 * early['mean']:.1f}% over the first {EARLY_EPISODES} episodes, "
            f"{100 * late['mean']:.1f}% over the last (std over {runs} runs: {100 * early['std']:.1f}, "
            f"{100 * late['std']:.1f})"
        )
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
