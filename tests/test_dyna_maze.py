"""Sutton & Barto's Dyna Maze (Example 8.1): the env, an independent hand implementation of Dyna-Q
on it, the book's result at a small budget, and the example script."""

from __future__ import annotations

import importlib
import json
import pathlib
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

from tabular_sb3 import DynaQ
from tabular_sb3.envs import DYNA_MAZE_ID, DynaMazeEnv

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"
if str(EXAMPLES) not in sys.path:
    sys.path.insert(0, str(EXAMPLES))
dyna_maze: Any = importlib.import_module("dyna_maze")

# The book's Figure 8.2, drawn again here (not read from the env): S, G and the walls.
BOOK_MAZE = [
    ".......XG",
    "..X....X.",
    "S.X....X.",
    "..X......",
    ".....X...",
    ".........",
]
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def book_step(cell: tuple[int, int], action: int) -> tuple[int, int]:
    row = cell[0] + (-1 if action == UP else action == DOWN)
    column = cell[1] + (-1 if action == LEFT else action == RIGHT)
    if not (0 <= row < 6 and 0 <= column < 9) or BOOK_MAZE[row][column] == "X":
        return cell
    return row, column


# ------------------------------------------------------------------------------ the env
def test_the_env_is_the_books_maze():
    env = gym.make(DYNA_MAZE_ID)
    start, _ = env.reset(seed=0)
    assert (env.observation_space, env.action_space) == (gym.spaces.Discrete(54), gym.spaces.Discrete(4))
    assert start == 2 * 9 + 0
    for row, line in enumerate(BOOK_MAZE):
        for column, mark in enumerate(line):
            if mark in "XG":
                continue
            for action in range(4):
                env.unwrapped._cell = (row, column)
                observation, reward, terminated, truncated, _ = env.step(action)
                expected = book_step((row, column), action)
                assert observation == expected[0] * 9 + expected[1]
                arrived = BOOK_MAZE[expected[0]][expected[1]] == "G"
                assert (reward, terminated, truncated) == (float(arrived), arrived, False)
                env.reset()


def test_the_shortest_path_is_fourteen_steps():
    assert DynaMazeEnv.shortest_path() == 14
    assert dyna_maze.epsilon_greedy_optimum(0.0) == pytest.approx(14.0)
    assert 14.0 < dyna_maze.epsilon_greedy_optimum() < 17.0


def test_the_first_episode_is_a_random_walk_of_869_steps_on_average():
    # With Q = 0 and ties at random every action is uniform: the walk's mean hitting time of G,
    # from the book's maze drawn above, against the example's solver at epsilon 1.
    cells = [(r, c) for r in range(6) for c in range(9) if BOOK_MAZE[r][c] != "X"]
    index = {cell: i for i, cell in enumerate(cells)}
    system, steps = np.eye(len(cells)), np.ones(len(cells))
    for cell in cells:
        if BOOK_MAZE[cell[0]][cell[1]] == "G":
            steps[index[cell]] = 0.0
            continue
        for action in range(4):
            system[index[cell], index[book_step(cell, action)]] -= 0.25
    walk = np.linalg.solve(system, steps)[index[(2, 0)]]
    assert walk == pytest.approx(dyna_maze.epsilon_greedy_optimum(1.0))
    assert 860 < walk < 880  # the book reports about 1,700 (docs/guide/which_algorithm.md)


def test_the_env_refuses_bad_actions_and_steps_after_the_goal():
    env = DynaMazeEnv()
    env.reset()
    with pytest.raises(ValueError, match=r"action must be one of 0\.\.3, got 4"):
        env.step(4)
    env._cell = (1, 8)
    assert env.step(UP)[2]
    with pytest.raises(ValueError, match="the episode has ended"):
        env.step(UP)
    assert DynaMazeEnv(render_mode="rgb_array").render().shape == (96, 144, 3)


# ------------------------------------------------------------ a hand implementation of Dyna-Q
class PackageDraws:
    """The explorer's draws as its docstring describes them: uniform numbers from
    ``default_rng(seed)`` in blocks of 4096 (a new block when fewer than two are left); a random
    action (draw < epsilon) takes a second draw, and so does a tie among greedy actions."""

    def __init__(self, seed: int) -> None:
        self.rng, self.draws, self.position = np.random.default_rng(seed), [], 0

    def choose(self, values: list[float], epsilon: float) -> int:
        if self.position >= len(self.draws) - 1:
            self.draws = self.draws[self.position :] + self.rng.random(4096).tolist()
            self.position = 0
        first, second = self.draws[self.position], self.draws[self.position + 1]
        best = max(values)
        ties = [action for action, value in enumerate(values) if value == best]
        if first >= epsilon and len(ties) == 1:
            self.position += 1
            return ties[0]
        self.position += 2
        return int(second * 4) if first < epsilon else ties[int(second * len(ties))]


def hand_dyna_q(planning_steps: int, seed: int, episodes: int) -> tuple[np.ndarray, list[int]]:
    """Tabular Dyna-Q (the book's section 8.2) in plain Python: the model is a dict of the last
    outcome of each pair, planning draws a pair uniformly from those seen (in the order first seen)
    with the planning stream, the first child of the seed's SeedSequence."""
    q = [[0.0] * 4 for _ in range(54)]
    draws = PackageDraws(seed)
    planning = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    model: dict[tuple[int, int], tuple[float, int | None]] = {}
    alpha, gamma, lengths = 0.1, 0.95, []

    def update(state: int, action: int, reward: float, following: int | None) -> None:
        target = reward if following is None else reward + gamma * max(q[following])
        q[state][action] = q[state][action] + alpha * (target - q[state][action])

    for _ in range(episodes):
        cell, steps = (2, 0), 0
        while True:
            state = cell[0] * 9 + cell[1]
            action = draws.choose(q[state], 0.1)
            cell = book_step(cell, action)
            steps += 1
            arrived = BOOK_MAZE[cell[0]][cell[1]] == "G"
            reward, following = float(arrived), None if arrived else cell[0] * 9 + cell[1]
            update(state, action, reward, following)
            model[(state, action)] = (reward, following)
            pairs = list(model)
            for u in planning.random(planning_steps):
                pair = pairs[int(u * len(pairs))]
                update(*pair, *model[pair])
            if arrived:
                break
        lengths.append(steps)
    return np.array(q), lengths


@pytest.mark.parametrize(("planning_steps", "seed", "episodes"), [(0, 0, 4), (5, 1, 6), (50, 2, 5)])
def test_the_package_learns_what_a_hand_implementation_learns(planning_steps, seed, episodes):
    q, lengths = hand_dyna_q(planning_steps, seed, episodes)
    model = dyna_maze.book_model(planning_steps, seed)
    model.learn(10**7, callback=StopTrainingOnMaxEpisodes(episodes))
    assert [int(info["l"]) for info in model.ep_info_buffer] == lengths
    np.testing.assert_array_equal(model.q_table, q)


def book_sampling_dyna_q(planning_steps: int, seed: int, episodes: int) -> np.ndarray:
    """Dyna-Q as the book's pseudocode samples: a random previously observed state, then a random
    action previously taken in it; with a random stream and tie-breaking of its own (numpy's
    ``choice``), so it shares nothing with the package but the maze. Returns the episode lengths."""
    rng = np.random.default_rng(10_000 + seed)
    q, model, tried, lengths = np.zeros((54, 4)), {}, {}, []
    for _ in range(episodes):
        cell, steps, arrived = (2, 0), 0, False
        while not arrived:
            state = cell[0] * 9 + cell[1]
            best = np.flatnonzero(q[state] == q[state].max())
            action = int(rng.integers(4)) if rng.random() < 0.1 else int(rng.choice(best))
            cell, steps = book_step(cell, action), steps + 1
            arrived = BOOK_MAZE[cell[0]][cell[1]] == "G"
            following = cell[0] * 9 + cell[1]
            target = 1.0 if arrived else 0.95 * q[following].max()
            q[state, action] += 0.1 * (target - q[state, action])
            model[(state, action)] = (float(arrived), following, arrived)
            actions = tried.setdefault(state, [])
            if action not in actions:
                actions.append(action)
            observed = list(tried)
            for _ in range(planning_steps):
                planned = observed[int(rng.integers(len(observed)))]
                taken = tried[planned][int(rng.integers(len(tried[planned])))]
                reward, reached, ended = model[(planned, taken)]
                target = reward if ended else reward + 0.95 * q[reached].max()
                q[planned, taken] += 0.1 * (target - q[planned, taken])
        lengths.append(steps)
    return np.array(lengths)


def test_the_books_sampling_rule_learns_as_fast_as_the_packages():
    # Uniform pairs (the package) against state-then-action (the book's pseudocode), n = 5, the
    # mean of episodes 2 to 10 over 20 runs each: 39.4 and 38.9 steps, standard errors 1.4 and
    # 1.9 (Q-learning: 355). The test asks for 10 steps, about four standard errors of the gap.
    ours = [dyna_maze.run_maze(5, seed, 10)[1:].mean() for seed in range(20)]
    book = [book_sampling_dyna_q(5, seed, 10)[1:].mean() for seed in range(20)]
    assert abs(np.mean(ours) - np.mean(book)) < 10.0
    assert max(np.mean(ours), np.mean(book)) < 100.0


# ----------------------------------------------------------------------- the book's result
def test_planning_finds_a_short_path_in_a_few_episodes():
    # Over seeds 0-3, episodes 3 to 5 take 16 to 18 steps on average with n = 50 and 280 to 690
    # with n = 0 (the book: n = 50 near-optimal from episode 3, n = 0 after about 25). The test
    # asks for 30 and 100: a margin of several standard errors on both.
    planned = [dyna_maze.run_maze(50, seed, 5)[2:].mean() for seed in range(4)]
    q_learning = [dyna_maze.run_maze(0, seed, 5)[2:].mean() for seed in range(4)]
    assert np.mean(planned) < 30.0
    assert np.mean(q_learning) > 100.0


def test_the_first_episode_is_the_same_walk_for_every_n():
    # As in the book: planning updates from zero rewards change nothing before G is first
    # reached, and they draw from their own stream, so the explorer's walk is the same.
    firsts = {n: dyna_maze.run_maze(n, 3, 1)[0] for n in (0, 5, 50)}
    assert len(set(firsts.values())) == 1


def test_the_script_writes_its_figure_curves_and_table(tmp_path, capsys):
    dyna_maze.main(["--runs", "2", "--episodes", "4", "--n", "0", "5", "--out", str(tmp_path)])
    data = json.loads((tmp_path / "dyna_maze.json").read_text())
    assert list(data["planning_steps"]) == ["0", "5"]
    assert len(data["planning_steps"]["5"]["steps_per_episode"]) == 4
    with Image.open(tmp_path / "dyna_maze.png") as image:
        assert image.size[0] > 400
    assert "| n | ep. 2 | ep. 3 | ep. 4 | first <= 20 |" in capsys.readouterr().out


def test_dyna_q_learns_the_maze_from_its_id():
    model = DynaQ(DYNA_MAZE_ID, planning_steps=10, seed=0, exploration_final_eps=0.1).learn(3_000)
    assert model._episode_num > 10
