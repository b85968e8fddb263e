"""Sutton & Barto's Dyna Maze (Example 8.1, Figure 8.2), reproduced with the package's DynaQ.

The env is the package's ``tabular_sb3/DynaMaze-v0`` (``tabular_sb3.envs``): the 6 x 9 maze of the
book's figure, reward 1 on reaching G and 0 otherwise. As in the book: gamma 0.95, epsilon 0.1,
step size 0.1, Q = 0, greedy ties broken at random, and each run learns 50 episodes (stopped by
SB3's ``StopTrainingOnMaxEpisodes``) for n = 0 (Q-learning), 5 and 50 planning steps, averaged
over 30 runs, a run's seed shared by the three n (so their first episodes are the same walk, as
in the book). The figure shows the steps per episode from the second episode, as the book's does;
the book finds a near-optimal path (the shortest is 14 steps) within about 3 episodes with
n = 50, 5-8 with n = 5, and about 25 or more with n = 0.

Run from the repository root (``--quick`` is a smoke test of 5 runs, well under a minute)::

    python examples/dyna_maze.py --out book_outputs
    python examples/dyna_maze.py --quick --out book_outputs
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from book_common import learn_episodes, spread, write_json

from tabular_sb3 import DynaQ
from tabular_sb3.envs.dyna_maze import (
    COLUMNS,
    GOAL,
    MOVES,
    ROWS,
    SHORTEST_PATH,
    START,
    WALLS,
    DynaMazeEnv,
    moved,
)

GAMMA, EPSILON, STEP_SIZE = 0.95, 0.1, 0.1
PLANNING_STEPS = (0, 5, 50)
#: "Near-optimal": a mean episode of at most this many steps. The shortest path is 14 steps;
#: epsilon 0.1's random actions make the optimal policy's episodes 15.9 steps on average
#: (:func:`epsilon_greedy_optimum`), and 20 leaves a few steps of the runs' spread.
NEAR_OPTIMAL = 20
#: The episodes the table on the docs page reports.
REPORTED = (2, 3, 4, 5, 8, 10, 20, 30, 50)


def epsilon_greedy_optimum(epsilon: float = EPSILON) -> float:
    """The mean episode length of the epsilon-greedy policy on the optimal values (greedy moves:
    those one step closer to G, ties at random), from the linear system of its hitting times."""
    cells = [(row, column) for row in range(ROWS) for column in range(COLUMNS) if (row, column) not in WALLS]
    distance, frontier = {GOAL: 0}, [GOAL]
    while frontier:  # breadth-first from G: every move of the maze can be undone
        reached = {moved(cell, a) for cell in frontier for a in range(len(MOVES))} - set(distance)
        for cell in reached:
            distance[cell] = distance[frontier[0]] + 1
        frontier = sorted(reached)
    index = {cell: i for i, cell in enumerate(cells)}
    system, steps = np.eye(len(cells)), np.ones(len(cells))
    for cell in cells:
        if cell == GOAL:
            steps[index[cell]] = 0.0
            continue
        greedy = [a for a in range(len(MOVES)) if distance[moved(cell, a)] == distance[cell] - 1]
        for a in range(len(MOVES)):
            chance = epsilon / len(MOVES) + (1 - epsilon) * (a in greedy) / len(greedy)
            system[index[cell], index[moved(cell, a)]] -= chance
    return float(np.linalg.solve(system, steps)[index[START]])


def book_model(planning_steps: int, seed: int) -> DynaQ:
    """A DynaQ with the book's constants (no preset: the env is an object)."""
    return DynaQ(
        DynaMazeEnv(),
        planning_steps=planning_steps,
        learning_rate=STEP_SIZE,
        gamma=GAMMA,
        exploration_initial_eps=EPSILON,
        exploration_final_eps=EPSILON,
        q_init=0.0,
        seed=seed,
    )


def episode_length(info: dict[str, Any]) -> float | None:
    """The length of the episode that ended (SB3's Monitor reports it), else None."""
    episode = info.get("episode")
    return None if episode is None else float(episode["l"])


def run_maze(planning_steps: int, seed: int, episodes: int) -> np.ndarray:
    """One run: the steps each episode took."""
    return learn_episodes(book_model(planning_steps, seed), episodes, episode_length)


def first_near_optimal(curve: Sequence[float]) -> int | None:
    """The first episode (from 1) whose mean length is at most :data:`NEAR_OPTIMAL`, or None."""
    found = np.flatnonzero(np.asarray(curve) <= NEAR_OPTIMAL)
    return int(found[0]) + 1 if found.size else None


def maze_experiment(planning_steps: Sequence[int], runs: int, episodes: int, seed: int = 0) -> dict[str, Any]:
    """Each n's mean steps per episode over ``runs`` seeded runs (run ``i`` has seed ``seed + i``)."""
    results: dict[str, Any] = {}
    for n in planning_steps:
        lengths = np.stack([run_maze(n, seed + run, episodes) for run in range(runs)])
        curve = lengths.mean(axis=0)
        results[str(n)] = {
            "steps_per_episode": curve.tolist(),
            "first_episode": spread(lengths[:, 0]),
            "last_10_episodes": spread(lengths[:, -10:].mean(axis=1)),
            "first_near_optimal_episode": first_near_optimal(curve),
        }
    settings = {"gamma": GAMMA, "epsilon": EPSILON, "step_size": STEP_SIZE, "runs": runs}
    settings.update(episodes=episodes, seed=seed, shortest_path=SHORTEST_PATH, near_optimal=NEAR_OPTIMAL)
    settings["epsilon_greedy_optimum"] = epsilon_greedy_optimum()
    return {"settings": settings, "planning_steps": results}


def plot_maze(results: dict[str, Any], path: pathlib.Path) -> None:
    """Steps per episode from the second episode, one curve per n, as a PNG (the book's Figure 8.2)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.4, 4.2))
    for n, found in results["planning_steps"].items():
        curve = np.asarray(found["steps_per_episode"])
        label = f"{n} planning steps" + (" (Q-learning)" if n == "0" else "")
        axes.plot(np.arange(2, len(curve) + 1), curve[1:], label=label)
    optimum = results["settings"]["epsilon_greedy_optimum"]
    axes.axhline(
        optimum, color="k", linestyle="--", linewidth=1, label=f"optimal policy, epsilon 0.1 ({optimum:.1f})"
    )
    axes.set_ylim(0, 800)
    axes.set_xlabel("episode")
    axes.set_ylabel("steps per episode")
    axes.set_title(f"Dyna Maze, mean of {results['settings']['runs']} runs")
    axes.legend(loc="upper right")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def table(results: dict[str, Any]) -> str:
    """The mean steps at the reported episodes, one row per n, as Markdown."""
    episodes = [e for e in REPORTED if e <= results["settings"]["episodes"]]
    lines = ["| n | " + " | ".join(f"ep. {e}" for e in episodes) + f" | first <= {NEAR_OPTIMAL} |"]
    lines.append("|" + " --- |" * (len(episodes) + 2))
    for n, found in results["planning_steps"].items():
        curve = found["steps_per_episode"]
        cells = " | ".join(f"{curve[e - 1]:.1f}" for e in episodes)
        lines.append(f"| {n} | {cells} | {found['first_near_optimal_episode']} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 runs of 50 episodes: a smoke test")
    parser.add_argument("--runs", type=int, help="runs per n (default 30; --quick 5)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes per run")
    parser.add_argument("--n", type=int, nargs="*", default=list(PLANNING_STEPS), help="planning steps")
    parser.add_argument("--seed", type=int, default=0, help="the first run's seed")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("book_outputs"))
    args = parser.parse_args(argv)
    runs = args.runs or (5 if args.quick else 30)
    results = maze_experiment(args.n, runs, args.episodes, args.seed)
    write_json(args.out / "dyna_maze.json", results)
    plot_maze(results, args.out / "dyna_maze.png")
    for n, found in results["planning_steps"].items():
        first, last = found["first_episode"], found["last_10_episodes"]
        print(
            f"n={n}: first episode {first['mean']:.0f} steps, the last 10 {last['mean']:.1f}; "
            f"mean curve at most {NEAR_OPTIMAL} from episode {found['first_near_optimal_episode']}"
        )
    print(table(results))
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
