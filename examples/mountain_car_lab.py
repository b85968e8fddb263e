"""The course lab's MountainCar exercise, with tabular_sb3 doing the Q-learning.

The lab explores MountainCar's spaces, discretizes them on a rounding grid, takes random actions,
then learns a Q-table with its own loop. Here the loop is ``TabularQ`` with the lab's preset
(``TabularQ("MountainCar-v0", preset="lab")``: the 19 x 15 grid, Q ~ U(-1, 1), lr 0.2, gamma 0.9)
and ``EpsilonScheduleCallback`` (epsilon 0.8 -> 0 over the episodes, as the lab decays it). The
lab's progress lines are printed every 100 episodes, the average reward is plotted, a greedy
episode is rendered to a GIF, and the package's default MountainCar preset is trained beside it.

The lab asks for better performance measures than an average: the summary gives the success
rate, the steps taken to solve and the spread (quartiles) of the greedy returns as well.

Run from the repository root (about a minute of CPU time at the lab's budget of 2000 episodes, and
up to six of wall time on a loaded 2-core machine; ``--quick`` checks that everything runs, in 15 s
of CPU time)::

    python examples/mountain_car_lab.py --out lab_outputs
    python examples/mountain_car_lab.py --quick --out lab_outputs
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from lab_common import (
    TEST_SEED,
    Evaluation,
    StopAfterEpisodes,
    check_picture_modules,
    describe_solved,
    greedy_evaluation,
    greedy_frames,
    save_gif,
    seeded_vec_env,
)
from matplotlib.figure import Figure
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3 import TabularQ
from tabular_sb3.common.callbacks import EpsilonScheduleCallback
from tabular_sb3.common.eval_callback import PeriodicEvalCallback
from tabular_sb3.plotting import (
    plot_learning_curve,
    plot_policy_map,
    plot_success_rate,
    plot_value_map,
    plot_visit_map,
)

ENV_ID = "MountainCar-v0"
EPISODES = 2000  # the lab's QLearning(env, Q, 0.2, 0.9, 0.8, 2000)
INITIAL_EPSILON = 0.8
PRINT_EVERY = 100
MAX_STEPS = 200  # MountainCar-v0's time limit

INTENDED = """\
Running the MountainCar lab as intended (the default). Here the printed code already does what it
means: epsilon is set once, before the episode loop, and falls by 0.8/episodes after every episode; the
rounding grid covers the whole observation box; there is no reward shaping. So --as-written runs
this same Q-learning. One detail differs in both modes: at the goal the lab assigns
Q(s, a) = r, while TabularQ moves Q(s, a) a step lr towards r; neither bootstraps from the goal."""
AS_WRITTEN = """\
Running the MountainCar lab as written. Unlike the CartPole code, the printed MountainCar code has
none of the bugs the lab asks about: epsilon is set once, before the loop, and decays across
episodes; the grid covers the whole box; there is no reward shaping. So this run is the same as
the default one. One detail TabularQ does not reproduce: at the goal the lab assigns Q(s, a) = r,
TabularQ moves Q(s, a) a step lr towards r (neither bootstraps from the goal)."""


class LabProgressPrinter(BaseCallback):
    """Print the lab's ``Episode N Average Reward: R Epsilon E`` line every ``every`` episodes.

    It reads each training episode's return from the ``Monitor`` that SB3 puts around the env, and
    the epsilon the next episode will use (list it after ``EpsilonScheduleCallback``).

    :param every: episodes per line (the lab's 100)
    :param verbose: print the lines if 1; with 0 only collect the returns
    """

    def __init__(self, every: int = PRINT_EVERY, verbose: int = 1) -> None:
        super().__init__(verbose)
        self.every = every
        self.episode_returns: list[float] = []
        self.average_rewards: list[float] = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if not done or "episode" not in info:
                continue
            self.episode_returns.append(float(info["episode"]["r"]))
            i = len(self.episode_returns) - 1
            if (i + 1) % self.every == 0:
                ave_reward = np.mean(self.episode_returns[-self.every :])
                self.average_rewards.append(float(ave_reward))
                epsilon = self.model.exploration_rate  # type: ignore[attr-defined]
                if self.verbose:
                    # The lab's 'Episode {} Average Reward: {} Epsilon {}'.format(...), verbatim.
                    print(f"Episode {i + 1} Average Reward: {ave_reward} Epsilon {np.round(epsilon, 2)}")
        return True


@dataclasses.dataclass
class Run:
    """One trained model with its training returns, periodic greedy tests and final evaluation."""

    name: str
    model: TabularQ
    progress: LabProgressPrinter
    tests: PeriodicEvalCallback
    evaluation: Evaluation

    def summary(self, episodes: int) -> str:
        steps = f"{episodes} episodes ({self.model.num_timesteps:,} steps)"
        solved = describe_solved(self.tests.history, f"{episodes} episodes")
        return f"{self.name}, {steps}: {self.evaluation.describe()}; {solved}"


def reached_goal(episode_return: float, length: int, terminated: bool) -> bool:
    """MountainCar's success: the episode ended at the goal, not at the time limit."""
    return terminated


def explore_spaces(seed: int = 0) -> None:
    """Print the spaces and the lab's grid, as the lab's first cells do."""
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=seed)
    print(obs)
    print("State space: ", env.observation_space)
    print("Action space: ", env.action_space)
    print("State space Low: ", env.observation_space.low)
    print("State space High: ", env.observation_space.high)
    # The lab's own count of grid cells, and the package's grid for the lab preset.
    space: Any = env.observation_space
    num_states = (space.high - space.low) * np.array([10, 100])
    num_states = np.round(num_states, 0).astype(int) + 1
    print(num_states)
    grid = TabularQ(ENV_ID, preset="lab").discretizer
    assert grid is not None
    print(f"TabularQ({ENV_ID!r}, preset='lab') discretizes on a {grid.bins[0]} x {grid.bins[1]} grid")
    env.close()


def random_rollout(seed: int = 0) -> int:
    """Take random actions for one episode, printing a few of the lab's state lines; return its length."""
    model = TabularQ(ENV_ID, preset="lab")
    env = model.make_env()
    grid = model.discretizer
    assert grid is not None
    env.reset(seed=seed)
    env.action_space.seed(seed)
    done, step_index, reward = False, 0, 0.0
    while not done:
        action = env.action_space.sample()  # get a random action from the set of actions
        state, reward, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        if step_index % 50 == 0 or done:
            d_state = grid.unravel(int(state))
            print(f"Step: {step_index} State ({d_state[0]},{d_state[1]}) Reward: {reward}")
        step_index += 1
    outcome = "reached the goal" if terminated else "did not reach the goal"
    print(f"The random policy {outcome} in {step_index} steps")
    return step_index


def train(
    preset: str = "lab",
    episodes: int = EPISODES,
    seed: int = 0,
    print_every: int = PRINT_EVERY,
    test_every: int = 100,
    test_episodes: int = 20,
    eval_episodes: int = 100,
) -> Run:
    """Train ``TabularQ(ENV_ID, preset=preset)`` for ``episodes`` episodes as the lab does.

    :param preset: ``"lab"`` (with the lab's per-episode epsilon decay) or ``"default"``
    :param episodes: the training episodes
    :param seed: the model's seed
    :param print_every: print the lab's progress line every this many episodes
    :param test_every: run a greedy test every this many training episodes
    :param test_episodes: episodes per greedy test
    :param eval_episodes: episodes of the final greedy evaluation
    """
    model = TabularQ(ENV_ID, preset=preset, seed=seed)
    progress = LabProgressPrinter(print_every)
    tests = PeriodicEvalCallback(
        seeded_vec_env(model.make_env(), TEST_SEED),
        eval_every_episodes=test_every,
        n_eval_episodes=test_episodes,
        verbose=0,
    )
    callbacks: list[BaseCallback] = [StopAfterEpisodes(episodes)]
    if preset == "lab":
        # The lab's epsilon_d = epsilon / episodes, subtracted after every episode.
        callbacks.append(EpsilonScheduleCallback(INITIAL_EPSILON, 0.0, decay_episodes=episodes))
    callbacks += [progress, tests]
    model.learn(episodes * MAX_STEPS + 1, callback=callbacks)
    evaluation = greedy_evaluation(model, model.make_env(), eval_episodes, reached_goal)
    return Run("Lab" if preset == "lab" else f"Preset {preset!r}", model, progress, tests, evaluation)


def side_by_side(runs: Sequence[Run], draw: Any, **kwargs: Any) -> Figure:
    """One panel per run, each drawn by ``draw(model, ax=..., **kwargs)``."""
    figure = Figure(figsize=(6 * len(runs), 4.5), layout="constrained")
    for ax, run in zip(figure.subplots(1, len(runs), squeeze=False)[0], runs, strict=True):
        draw(run.model, ax=ax, **kwargs)
        ax.set_title(f"{ax.get_title()} ({run.name})")
    return figure


def save_pictures(lab: Run, preset: Run, out: pathlib.Path, seed: int) -> list[pathlib.Path]:
    """Save the figures as PNG and a greedy episode of the lab's model as a GIF; return the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    # The lab's "Average Reward vs Episodes", with the preset's curve beside it.
    figure = Figure(figsize=(7, 4.5), layout="constrained")
    ax = figure.add_subplot()
    for run in (lab, preset):
        plot_learning_curve(
            episode_returns=run.progress.episode_returns, window=run.progress.every, ax=ax, label=run.name
        )
    ax.set_ylabel("Average Reward")
    ax.set_title("Average Reward vs Episodes")
    paths.append(out / "mountain_car_rewards.png")
    figure.savefig(paths[-1])

    figure = Figure(figsize=(12, 4.5), layout="constrained")
    left, right = figure.subplots(1, 2)
    for run in (lab, preset):
        plot_learning_curve(run.tests.history, ax=left, label=run.name, title="Greedy tests: return")
        plot_success_rate(run.tests.history, ax=right, label=run.name, title="Greedy tests: reached the goal")
    paths.append(out / "mountain_car_tests.png")
    figure.savefig(paths[-1])

    for name, draw in (("value", plot_value_map), ("policy", plot_policy_map), ("visits", plot_visit_map)):
        paths.append(out / f"mountain_car_{name}.png")
        side_by_side((lab, preset), draw).savefig(paths[-1])

    frames, total = greedy_frames(lab.model, lab.model.make_env(render_mode="rgb_array"), seed)
    paths.append(save_gif(frames, out / "mountain_car_greedy.gif"))
    print(f"Greedy episode of the lab's model: return {total:g} in {len(frames) - 1} steps")
    return paths


# --quick: a check that everything runs; options given explicitly win over it.
QUICK = {"episodes": 300, "print_every": 50, "test_every": 50, "test_episodes": 5, "eval_episodes": 20}
FULL = {
    "episodes": EPISODES,
    "print_every": PRINT_EVERY,
    "test_every": 100,
    "test_episodes": 20,
    "eval_episodes": 100,
}


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=(
            "The course lab's MountainCar Q-learning with tabular_sb3, then the package's default "
            "preset beside it. About a minute of CPU time at the lab's 2000 episodes; --quick checks that "
            "everything runs."
        )
    )
    parser.add_argument("--episodes", type=int, help="training episodes (default: the lab's 2000)")
    parser.add_argument(
        "--as-written",
        action="store_true",
        help="run the printed code as it is; for MountainCar the same run as the default, since "
        "the printed MountainCar code has none of the CartPole code's bugs (only the labels differ)",
    )
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("lab_outputs"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the models and the envs")
    parser.add_argument("--print-every", type=int, help="episodes per progress line (default: 100)")
    parser.add_argument("--test-every", type=int, help="greedy test every N episodes (default: 100)")
    parser.add_argument("--test-episodes", type=int, help="episodes per greedy test (default: 20)")
    parser.add_argument("--eval-episodes", type=int, help="episodes of the final evaluation (default: 100)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a check that everything runs: 300 episodes, progress lines and tests of 5 "
        "episodes every 50, a final evaluation of 20 (options given explicitly win over it)",
    )
    args = parser.parse_args(argv)
    for name, value in (QUICK if args.quick else FULL).items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    for name in ("episodes", "print_every", "test_every", "test_episodes", "eval_episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, Run]:
    """Run the lab from the command line's arguments; return the two runs."""
    args = parse_args(argv)
    check_picture_modules(render=True)  # the PNGs and the GIF, before a minute of training
    print(AS_WRITTEN if args.as_written else INTENDED)
    if args.quick:
        print(f"\n--quick: {args.episodes} episodes, tests of {args.test_episodes} every {args.test_every}")
    print("\n== Exploring the environment")
    explore_spaces(args.seed)
    print("\n== Random actions")
    random_rollout(args.seed)

    print(f"\n== Q-learning with the lab's settings, {args.episodes} episodes")
    budget = {
        "episodes": args.episodes,
        "seed": args.seed,
        "print_every": args.print_every,
        "test_every": args.test_every,
        "test_episodes": args.test_episodes,
        "eval_episodes": args.eval_episodes,
    }
    lab = train("lab", **budget)
    print(f"\n== The package's default preset, TabularQ({ENV_ID!r}), {args.episodes} episodes")
    preset = train("default", **budget)

    print("\n== Pictures")
    for path in save_pictures(lab, preset, args.out, args.seed):
        print(f"wrote {path}")

    mode = "as written" if args.as_written else "as intended"
    solved = f"the first greedy test of {args.test_episodes} episodes all at the goal"
    print(f"\n== Summary ({mode}; 'solved': {solved})")
    lab.name = f"Lab ({mode})"
    print(lab.summary(args.episodes))
    print(preset.summary(args.episodes))
    return {"lab": lab, "preset": preset}


if __name__ == "__main__":
    main(sys.argv[1:])
