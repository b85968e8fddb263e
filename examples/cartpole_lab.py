"""The course lab's CartPole exercise, with tabular_sb3 doing the Q-learning.

The lab discretizes CartPole into 20 bins per dimension (truncating the two infinite velocities),
learns a Q-table with lr 0.1, gamma 0.95 and epsilon decaying from 1 to 0 over the first half of
50,000 episodes, punishes a fall with a reward of -375, and tests 100 greedy episodes every 5000
episodes. Here that is ``TabularQ("CartPole-v0", preset="lab")``, ``EpsilonScheduleCallback`` and
``PeriodicEvalCallback``, printing the lab's test lines; the package's default preset follows.

The lab's printed code has three bugs its tasks invite students to find, and this script runs the
lab as intended by default; ``--as-written`` reproduces the code as printed:

- ``epsilon = EPSILON`` sits inside the episode loop, so epsilon is back at 1 for every episode and
  the behaviour stays fully random;
- ``if done and steps < 200: reward = -375`` also penalises the 200th step, where the time limit
  (not a fall) ends the episode;
- ``np.digitize(x, bins) - 1`` is -1 below the first edge, and index -1 is the *last* bin, so a cart
  far to the left shares a cell with a cart far to the right.

The printed update, ``Q[s + (a,)] = (1 - lr) * Q[s + (a,)] + lr * (reward + DISCOUNT * max(Q[s']))``,
also bootstraps from the state after a fall; ``TabularQ`` does not bootstrap from terminal states,
and ``--as-written`` makes it do so.

At the lab's budget this takes minutes: about ten for the lab as intended, whose episodes grow
to 200 steps, and as long again for the preset given the same number of steps. ``--episodes 10000``
shows the lab's lesson in a few minutes, and ``--quick`` checks that everything runs::

    python examples/cartpole_lab.py --episodes 10000 --test-every 1000 --out lab_outputs
    python examples/cartpole_lab.py --quick --out lab_outputs
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import warnings
from collections.abc import Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from lab_common import (
    TEST_SEED,
    Evaluation,
    StopAfterEpisodes,
    check_picture_modules,
    describe_solved,
    greedy_evaluation,
    seeded_vec_env,
)
from matplotlib.figure import Figure
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3 import DiscretizeObservation, EarlyTerminationPenalty, TabularQ
from tabular_sb3.common.callbacks import EpsilonScheduleCallback
from tabular_sb3.common.eval_callback import PeriodicEvalCallback
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.wrappers import find_discretizer
from tabular_sb3.plotting import plot_learning_curve, plot_success_rate, plot_visit_map

# The lab is written for CartPole-v0, on purpose: Gymnasium's warning that v0 is out of date is noise here.
warnings.filterwarnings(
    "ignore", message=r".*The environment CartPole-v0 is out of date", category=DeprecationWarning
)

ENV_IDS = ("CartPole-v0", "CartPole-v1")
EPISODES = 50_000  # the lab's EPISODES
TEST_INTERVAL = 5000  # the lab's TEST_INTERVAL
N_TEST_RUNS = 100  # the lab's N_TEST_RUNS
PENALTY = -375.0  # the lab's reward when the pole falls
LAB_STEPS = 200  # the lab's `steps < 200`, written for CartPole-v0's time limit
LAB_PRESET = get_preset("CartPole-v0", "lab")
assert LAB_PRESET is not None
assert LAB_PRESET.discretize is not None
LAB_GRID: dict[str, Any] = dict(LAB_PRESET.discretize)

INTENDED = """\
Running the CartPole lab as intended (the default). The printed code differs in four ways; run
with --as-written to reproduce it:
  - epsilon decays from 1 to 0 between episode 1 and EPISODES // 2; as printed, `epsilon = EPSILON`
    inside the episode loop resets it to 1 every episode, so behaviour stays fully random;
  - -375 only when the pole falls; as printed, `done and steps < 200` also penalises the 200th
    step, where the time limit ends the episode;
  - values below the grid clip to its first bin; as printed, np.digitize(...) - 1 gives -1 there,
    which indexes the last bin;
  - a fall is a terminal state, with no bootstrap; the printed update bootstraps from it too."""
AS_WRITTEN = """\
Running the CartPole lab as written. This reproduces the printed code, bugs included (the default
runs it as intended):
  - epsilon stays 1: `epsilon = EPSILON` inside the episode loop undoes the decay every episode,
    so every training action is random (Q-learning still learns from them: it is off-policy);
  - `done and steps < 200` gives -375 at the 200th step too, when the time limit ends the episode;
  - np.digitize(...) - 1 sends values below the first edge to index -1, the last bin;
  - the update bootstraps through falls: a wrapper reports them as truncations, so TabularQ
    bootstraps from the state after the fall, as the printed update does."""


class DigitizeWrapAround(gym.ObservationWrapper):
    """Reproduce ``np.digitize(x, bins) - 1`` below the first edge: index -1, i.e. the last bin.

    Values below ``low`` are moved to ``high``, which ``DiscretizeObservation`` puts in the last bin,
    so ``Q[index]`` reads the same cell as the lab's ``Q[-1]``. Put it inside ``DiscretizeObservation``.

    :param env: the env with the raw Box observations
    :param low: the grid's lower bounds (the lab's first edges)
    :param high: the grid's upper bounds
    """

    def __init__(self, env: gym.Env, low: Sequence[float], high: Sequence[float]) -> None:
        super().__init__(env)
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)

    def observation(self, observation: Any) -> Any:
        wrapped = np.where(observation < self.low, self.high, observation)
        return wrapped.astype(observation.dtype)


class TerminatedAsTruncated(gym.Wrapper):
    """Report a termination as a truncation, so that TabularQ bootstraps from the terminal state.

    TabularQ's target is ``r`` when an episode terminates and ``r + gamma * max Q(s')`` when it is
    truncated (``s'`` is the terminal observation). The lab's CartPole update has no terminal
    check, so it always bootstraps: reporting every end as a truncation reproduces it. Put it
    outside ``DiscretizeObservation`` and any reward shaping, which need the true signal.
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, False, terminated or truncated, info


class StepsBelowPenalty(gym.Wrapper):
    """The lab's ``if done and steps < 200: reward = -375``, verbatim, for any time limit.

    ``steps`` counts the steps before the current one. On CartPole-v0 (200 steps) this equals
    ``EarlyTerminationPenalty(env, -375, penalize_truncation=True)``; on CartPole-v1 (500 steps) a
    fall after step 200 and the time limit at 500 are not penalised.

    :param env: the env
    :param penalty: the reward of a penalised step
    :param steps: penalise an episode's end while fewer than this many steps came before it
    """

    def __init__(self, env: gym.Env, penalty: float = PENALTY, steps: int = LAB_STEPS) -> None:
        super().__init__(env)
        self.penalty = penalty
        self.steps = steps
        self._count = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._count = 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and self._count < self.steps:
            reward = self.penalty
        self._count += 1
        return obs, reward, terminated, truncated, info


def time_limit(env_id: str) -> int:
    """The env's time limit: 200 steps for CartPole-v0, 500 for CartPole-v1."""
    spec = gym.spec(env_id)
    assert spec.max_episode_steps is not None
    return int(spec.max_episode_steps)


def make_train_env(env_id: str, as_written: bool) -> gym.Env:
    """The lab's training env: its grid and its -375, as intended or as written."""
    env = gym.make(env_id)
    if as_written:
        if time_limit(env_id) == LAB_STEPS:
            env = EarlyTerminationPenalty(env, PENALTY, penalize_truncation=True)
        else:
            env = StepsBelowPenalty(env, PENALTY, LAB_STEPS)
        env = DigitizeWrapAround(env, LAB_GRID["low"], LAB_GRID["high"])
    else:
        env = EarlyTerminationPenalty(env, PENALTY)
    env = DiscretizeObservation(env, **LAB_GRID)
    return TerminatedAsTruncated(env) if as_written else env


def make_test_env(env_id: str, as_written: bool) -> gym.Env:
    """The lab's test env: the same grid (wrap-around included as written), no reward shaping."""
    env = gym.make(env_id)
    if as_written:
        env = DigitizeWrapAround(env, LAB_GRID["low"], LAB_GRID["high"])
    return DiscretizeObservation(env, **LAB_GRID)


def make_lab_model(env_id: str, as_written: bool, seed: int) -> TabularQ:
    """``TabularQ`` with the lab's settings (the ``lab`` preset of CartPole-v0) on ``env_id``."""
    if env_id == "CartPole-v0" and not as_written:
        return TabularQ(env_id, preset="lab", seed=seed)
    hyperparameters = dict(LAB_PRESET.hyperparameters)  # type: ignore[union-attr]
    if as_written:
        hyperparameters.update(exploration_initial_eps=1.0, exploration_final_eps=1.0)
    return TabularQ(make_train_env(env_id, as_written), seed=seed, **hyperparameters)


class LabTestPrinter(BaseCallback):
    """Print the lab's three test lines after each test of a :class:`PeriodicEvalCallback`.

    List it after the evaluation callback, which appends a record to ``history`` at each test.

    :param tests: the evaluation callback
    """

    def __init__(self, tests: PeriodicEvalCallback) -> None:
        super().__init__()
        self.tests = tests
        self._printed = 0

    def _on_step(self) -> bool:
        for record in self.tests.history[self._printed :]:
            print(f"Testing at Episode {record['episode']}:")
            print(f"\t Successful Runs: {sum(record['successes'])}/{len(record['successes'])}")
            print(f"\t Average Steps: {np.mean(record['episode_lengths'])}")
        self._printed = len(self.tests.history)
        return True


@dataclasses.dataclass
class Run:
    """One trained model with its greedy tests and final evaluation."""

    name: str
    model: TabularQ
    tests: PeriodicEvalCallback
    evaluation: Evaluation
    episodes: int

    def summary(self) -> str:
        steps = f"{self.episodes} episodes ({self.model.num_timesteps:,} steps)"
        solved = describe_solved(self.tests.history, f"{self.episodes} episodes")
        return f"{self.name}, {steps}: {self.evaluation.describe()}; {solved}"


def _tests(env: gym.Env, limit: int, test_every: int, test_runs: int) -> PeriodicEvalCallback:
    # The lab's test_model: a run that lasts to the time limit is a success.
    return PeriodicEvalCallback(
        seeded_vec_env(env, TEST_SEED),
        eval_every_episodes=test_every,
        n_eval_episodes=test_runs,
        success_threshold=limit,
        verbose=0,
    )


def _final(model: TabularQ, env: gym.Env, limit: int, n_episodes: int) -> Evaluation:
    return greedy_evaluation(model, env, n_episodes, lambda _return, length, _terminated: length >= limit)


def train_lab(
    env_id: str = "CartPole-v0",
    episodes: int = EPISODES,
    as_written: bool = False,
    seed: int = 0,
    test_every: int = TEST_INTERVAL,
    test_runs: int = N_TEST_RUNS,
    eval_episodes: int = N_TEST_RUNS,
) -> Run:
    """Train with the lab's settings for ``episodes`` episodes, testing as the lab does.

    :param env_id: ``"CartPole-v0"`` (the lab's) or ``"CartPole-v1"``
    :param episodes: training episodes (the lab's 50,000)
    :param as_written: reproduce the printed code's bugs
    :param seed: the model's seed
    :param test_every: test every this many training episodes (the lab's 5000)
    :param test_runs: greedy episodes per test (the lab's 100)
    :param eval_episodes: greedy episodes of the final evaluation
    """
    limit = time_limit(env_id)
    model = make_lab_model(env_id, as_written, seed)
    tests = _tests(make_test_env(env_id, as_written), limit, test_every, test_runs)
    callbacks: list[BaseCallback] = [StopAfterEpisodes(episodes)]
    if not as_written:
        # The lab's START_EPSILON_DECAYING = 1 and END_EPSILON_DECAYING = EPISODES // 2.
        callbacks.append(EpsilonScheduleCallback(1.0, 0.0, decay_episodes=episodes // 2 - 1, start_episode=1))
    callbacks += [tests, LabTestPrinter(tests)]
    model.learn(episodes * limit + 1, callback=callbacks)
    evaluation = _final(model, make_test_env(env_id, as_written), limit, eval_episodes)
    return Run("Lab", model, tests, evaluation, episodes)


def train_preset(
    env_id: str = "CartPole-v0",
    timesteps: int = 100_000,
    seed: int = 0,
    test_every: int = TEST_INTERVAL,
    test_runs: int = N_TEST_RUNS,
    eval_episodes: int = N_TEST_RUNS,
) -> Run:
    """Train ``TabularQ(env_id)``, the package's default preset, for ``timesteps`` env steps.

    The preset decays epsilon over the first half of its steps, so it gets a step budget, not an
    episode budget; it is tested like the lab.

    :param env_id: ``"CartPole-v0"`` or ``"CartPole-v1"``
    :param timesteps: training env steps
    :param seed: the model's seed
    :param test_every: test every this many training episodes
    :param test_runs: greedy episodes per test
    :param eval_episodes: greedy episodes of the final evaluation
    """
    limit = time_limit(env_id)
    model = TabularQ(env_id, seed=seed)
    tests = _tests(model.make_env(), limit, test_every, test_runs)
    model.learn(timesteps, callback=[tests, LabTestPrinter(tests)])
    evaluation = _final(model, model.make_env(), limit, eval_episodes)
    return Run("Preset 'default'", model, tests, evaluation, int(model._episode_num))


def explore(env_id: str, seed: int = 0) -> None:
    """Print the spaces, the lab's grid bounds and a random episode, as the lab's first cells do."""
    env = gym.make(env_id)
    state, _ = env.reset(seed=seed)
    print(state)
    print("State space Low: ", env.observation_space.low)  # type: ignore[attr-defined]
    print("State space High: ", env.observation_space.high)  # type: ignore[attr-defined]
    names = ("cart position", "cart velocity", "pole angle", "pole angular velocity")
    print("The lab's grid, 20 bins per dimension (TabularQ('CartPole-v0', preset='lab')), over:")
    for name, low in zip(names, LAB_GRID["low"], strict=True):
        print(f"  {name}: +-{-low:g}")
    print("The velocities are unbounded (inf here, 3.4e38 in the lab's gym): the lab truncates them")
    print("to +-4. The top bin starts at the upper bound; values beyond clip to the edge bins.")

    env = make_train_env(env_id, as_written=False)
    grid = find_discretizer(env)
    assert grid is not None
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    done, step_index, reward = False, 0, 0.0
    while not done:
        action = env.action_space.sample()  # get a random action from the set of actions
        obs, reward, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        step_index += 1
    d_state = grid.unravel(int(obs))
    state_text = ",".join(str(k) for k in d_state)
    print(f"Step: {step_index - 1} State ({state_text}) Reward: {reward}")
    print(f"Random actions: the pole {'fell' if terminated else 'stayed up'} after {step_index} steps.")


def tests_figure(runs: Sequence[Run], x: str) -> Figure:
    """The runs' greedy tests side by side: mean steps (with quartiles) and successful runs.

    :param runs: the runs
    :param x: ``"timestep"`` for runs matched on env steps, ``"episode"`` for runs matched on episodes
    """
    figure = Figure(figsize=(12, 4.5), layout="constrained")
    left, right = figure.subplots(1, 2)
    for run in runs:
        plot_learning_curve(run.tests.history, x=x, ax=left, label=run.name, title="Greedy tests: steps")
        plot_success_rate(
            run.tests.history, x=x, ax=right, label=run.name, title="Greedy tests: successful runs"
        )
    left.set_ylabel("steps (the unshaped return)")
    return figure


def visits_figure(runs: Sequence[Run], dims: tuple[int, int] = (2, 3)) -> Figure:
    """The runs' visit maps side by side, over one range of the two dims and on one colour scale."""
    figure = Figure(figsize=(6 * len(runs), 4.5), layout="constrained")
    axes = figure.subplots(1, len(runs), squeeze=False)[0]
    grids = [run.model.discretizer for run in runs]
    others = tuple(d for d in range(4) if d not in dims)
    top = 1.0
    for run, grid in zip(runs, grids, strict=True):
        assert grid is not None
        counts = run.model.policy.visits.sum(axis=-1).reshape(grid.bins).sum(axis=others)
        top = max(top, float(counts.max()))
    low = [min(float(g.low[d]) for g in grids if g is not None) for d in dims]
    high = [max(float(g.high[d]) for g in grids if g is not None) for d in dims]
    for ax, run in zip(axes, runs, strict=True):
        plot_visit_map(run.model, dims=dims, ax=ax, vmax=top, title=f"State visits ({run.name})")
        # The widest of the grids' ranges: the same place is the same state in every panel.
        ax.set_xlim(low[0], high[0])
        ax.set_ylim(low[1], high[1])
    return figure


def save_pictures(lab: Run, preset: Run, out: pathlib.Path) -> list[pathlib.Path]:
    """Save the tests' learning curves and the visit maps as PNG; return the paths.

    The preset had as many env steps as the lab, so the curves are drawn against env steps.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "cartpole_tests.png", out / "cartpole_visits.png"]
    tests_figure((lab, preset), x="timestep").savefig(paths[0])
    visits_figure((lab, preset)).savefig(paths[1])
    return paths


def save_mode_pictures(intended: Run, written: Run, out: pathlib.Path) -> list[pathlib.Path]:
    """Save the tests and visits of the lab as intended and as written (as many episodes each)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "cartpole_modes_tests.png", out / "cartpole_modes_visits.png"]
    tests_figure((intended, written), x="episode").savefig(paths[0])
    visits_figure((intended, written)).savefig(paths[1])
    return paths


# --quick: a check that everything runs (the episodes before epsilon falls are short); explicit options win.
QUICK = {"episodes": 1000, "test_every": 250, "test_runs": 20, "eval_episodes": 20}
FULL = {
    "episodes": EPISODES,
    "test_every": TEST_INTERVAL,
    "test_runs": N_TEST_RUNS,
    "eval_episodes": N_TEST_RUNS,
}


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=(
            "The course lab's CartPole Q-learning with tabular_sb3, as intended or --as-written, then "
            "the package's default preset beside it. At the lab's 50,000 episodes this takes "
            "minutes (about ten as intended, and as long again for the preset); --episodes 10000 "
            "shows the lab's lesson in a few, and --quick checks that everything runs."
        )
    )
    parser.add_argument("--env", choices=ENV_IDS, default="CartPole-v0", help="CartPole-v0 (the lab's) or v1")
    parser.add_argument("--episodes", type=int, help="training episodes (default: the lab's 50000)")
    parser.add_argument("--as-written", action="store_true", help="reproduce the lab's code as printed")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("lab_outputs"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the models")
    parser.add_argument("--test-every", type=int, help="test every N episodes (default: the lab's 5000)")
    parser.add_argument("--test-runs", type=int, help="greedy episodes per test (default: the lab's 100)")
    parser.add_argument("--eval-episodes", type=int, help="final evaluation episodes (default: 100)")
    parser.add_argument(
        "--preset-steps",
        type=int,
        default=None,
        help="the preset's env steps (default: as many as the lab run)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a check that everything runs: 1000 episodes, a test of 20 runs every 250, a final "
        "evaluation of 20 (options given explicitly win over it)",
    )
    args = parser.parse_args(argv)
    for name, value in (QUICK if args.quick else FULL).items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.episodes < 4:
        parser.error("--episodes must be at least 4 (epsilon decays from episode 1 to EPISODES // 2)")
    for name in ("test_every", "test_runs", "eval_episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be positive")
    if args.preset_steps is not None and args.preset_steps < 1:
        parser.error("--preset-steps must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, Run]:
    """Run the lab from the command line's arguments; return the two runs."""
    args = parse_args(argv)
    check_picture_modules(render=False)  # the PNGs, before minutes of training
    limit = time_limit(args.env)
    print(AS_WRITTEN if args.as_written else INTENDED)
    if args.quick:
        print(f"\n--quick: {args.episodes} episodes, tests of {args.test_runs} runs every {args.test_every}")
    print(f"\n== Exploring {args.env} (a successful run lasts {limit} steps, its time limit)")
    explore(args.env, args.seed)

    budget = {"seed": args.seed, "test_every": args.test_every, "test_runs": args.test_runs}
    print(f"\n== Q-learning with the lab's settings, {args.episodes} episodes")
    lab = train_lab(args.env, args.episodes, args.as_written, eval_episodes=args.eval_episodes, **budget)
    steps = args.preset_steps or lab.model.num_timesteps
    same = "" if args.preset_steps else " (as many as the lab's run)"
    print(f"\n== The package's default preset, TabularQ({args.env!r}), {steps:,} steps{same}")
    preset = train_preset(args.env, steps, eval_episodes=args.eval_episodes, **budget)

    print("\n== Pictures")
    for path in save_pictures(lab, preset, args.out):
        print(f"wrote {path}")

    mode = "as written" if args.as_written else "as intended"
    solved = f"the first test with all {args.test_runs} runs successful"
    print(f"\n== Summary ({args.env}, {mode}; 'solved': {solved})")
    lab.name = f"Lab ({mode})"
    print(lab.summary())
    print(preset.summary())
    return {"lab": lab, "preset": preset}


if __name__ == "__main__":
    main(sys.argv[1:])
