"""Sutton & Barto's Cliff Walking (Example 6.6, Figure 6.4), reproduced with the package.

CliffWalking-v1 as Gymnasium makes it (no time limit, so no preset applies), gamma 1, epsilon 0.1
held constant, step size 0.5 and Q = 0, for 500 episodes (stopped by SB3's
``StopTrainingOnMaxEpisodes``), averaged over 50 runs for each registered tabular algorithm. The
figure shows the sum of rewards per episode during learning, smoothed over 10 episodes, and the
greedy path of each algorithm's table (averaged over the runs) on the grid. The book expects
SARSA to settle near -25 (the safe path) and Q-learning near -50 (the path along the cliff, where
exploration throws it off); the book shows no Expected SARSA curve here.

Run from the repository root (``--quick`` is a smoke test of a few runs, well under a minute)::

    python examples/cliff_walking.py --out book_outputs
    python examples/cliff_walking.py --quick --out book_outputs
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from book_common import algorithm_names, constant_model, learn_episodes, smooth, spread, write_json

EPSILON, STEP_SIZE = 0.1, 0.5
START, GOAL, ROWS, COLUMNS = 36, 47, 4, 12
SMOOTHING = 10
SETTLED_EPISODES = 100  # the settled return: the mean of each run's last 100 episodes


def episode_return(info: dict[str, Any]) -> float | None:
    """The Monitor's sum of rewards at an episode's end."""
    episode = info.get("episode")
    return None if episode is None else float(episode["r"])


def run_cliff(name: str, seed: int, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """One run: the sum of rewards of each episode, and the final table."""
    model = constant_model(name, gym.make("CliffWalking-v1"), EPSILON, STEP_SIZE, seed)
    returns = learn_episodes(model, episodes, episode_return)
    return returns, np.array(model.q_table, dtype=np.float64)


def greedy_path(q_table: np.ndarray) -> list[int]:
    """The states the greedy policy walks through from the start, until the goal or a repeat."""
    table = gym.make("CliffWalking-v1").unwrapped.P  # type: ignore[attr-defined]
    path, state = [START], START
    while state != GOAL and len(path) <= ROWS * COLUMNS:
        _, state, _, _ = table[state][int(np.argmax(q_table[state]))][0]
        state = int(state)
        path.append(state)
        if state in path[:-1]:
            break
    return path


def cliff_experiment(names: Sequence[str], runs: int, episodes: int, seed: int = 0) -> dict[str, Any]:
    """Every algorithm's curves over ``runs`` seeded runs (seeds ``seed`` to ``seed + runs - 1``)."""
    results: dict[str, Any] = {}
    settled_episodes = min(SETTLED_EPISODES, episodes)
    for name in names:
        curves, tables = zip(*(run_cliff(name, seed + run, episodes) for run in range(runs)), strict=True)
        returns = np.stack(curves)
        settled = returns[:, -settled_episodes:].mean(axis=1)
        results[name] = {
            "mean_return": returns.mean(axis=0).tolist(),
            "smoothed_return": smooth(returns.mean(axis=0), SMOOTHING).tolist(),
            "settled_return": spread(settled),
            "settled_per_run": settled.tolist(),
            "greedy_path": greedy_path(np.mean(tables, axis=0)),
        }
    return {
        "settings": {
            "epsilon": EPSILON,
            "step_size": STEP_SIZE,
            "gamma": 1.0,
            "runs": runs,
            "episodes": episodes,
            "seed": seed,
            "smoothing": SMOOTHING,
            "settled_episodes": settled_episodes,
        },
        "algorithms": results,
    }


def plot_cliff(results: dict[str, Any], path: pathlib.Path) -> None:
    """The learning curves beside the greedy paths on the grid, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (curves, grid) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.1, 1]})
    for name, found in results["algorithms"].items():
        curves.plot(found["smoothed_return"], label=f"{name} (settled {found['settled_return']['mean']:.1f})")
    curves.set_ylim(-100, 0)
    curves.set_xlabel("episode")
    curves.set_ylabel(f"sum of rewards per episode ({SMOOTHING}-episode mean)")
    curves.set_title(f"Cliff Walking, mean of {results['settings']['runs']} runs")
    curves.legend(loc="lower right")
    grid.add_patch(plt.Rectangle((0.5, -0.5), COLUMNS - 2, 1, color="0.75"))
    for index, (name, found) in enumerate(results["algorithms"].items()):
        offset = (index - (len(results["algorithms"]) - 1) / 2) * 0.12
        rows, columns = np.divmod(np.asarray(found["greedy_path"]), COLUMNS)
        grid.plot(columns + offset, ROWS - 1 - rows + offset, marker="o", markersize=3, label=name)
    grid.text(0, 0, "S", ha="center", va="center", fontsize=14, weight="bold")
    grid.text(COLUMNS - 1, 0, "G", ha="center", va="center", fontsize=14, weight="bold")
    grid.text(COLUMNS / 2 - 0.5, 0, "the cliff", ha="center", va="center")
    grid.set_xlim(-0.5, COLUMNS - 0.5)
    grid.set_ylim(-0.5, ROWS - 0.5)
    grid.set_xticks(np.arange(-0.5, COLUMNS, 1), labels=[])
    grid.set_yticks(np.arange(-0.5, ROWS, 1), labels=[])
    grid.grid(True)
    grid.set_aspect("equal")
    grid.set_title("greedy paths after learning (table averaged over runs)")
    grid.legend(loc="upper center", bbox_to_anchor=(0.5, -0.04), ncol=4, frameon=False)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="4 runs of 150 episodes: a smoke test")
    parser.add_argument("--runs", type=int, help="runs per algorithm (default 50; --quick 4)")
    parser.add_argument("--episodes", type=int, help="episodes per run (default 500; --quick 150)")
    parser.add_argument("--algos", nargs="*", help="registered algorithm names (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="the first run's seed")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("book_outputs"))
    args = parser.parse_args(argv)
    runs = args.runs or (4 if args.quick else 50)
    episodes = args.episodes or (150 if args.quick else 500)
    results = cliff_experiment(algorithm_names(args.algos), runs, episodes, args.seed)
    write_json(args.out / "cliff_walking.json", results)
    plot_cliff(results, args.out / "cliff_walking.png")
    for name, found in results["algorithms"].items():
        settled = found["settled_return"]
        print(f"{name}: settled return {settled['mean']:.2f} +- {settled['std']:.2f} (std over {runs} runs)")
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
