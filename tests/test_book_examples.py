"""Sutton & Barto's Cliff Walking and maximization bias: the env, the example scripts, and the
orderings the book shows, on the scripts' quick settings."""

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

from tabular_sb3 import TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.common.optimum import value_iteration
from tabular_sb3.envs import MAXIMIZATION_BIAS_ID, MaximizationBiasEnv
from tabular_sb3.envs.maximization_bias import optimal_left_share

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"
if str(EXAMPLES) not in sys.path:
    sys.path.insert(0, str(EXAMPLES))
cliff_walking: Any = importlib.import_module("cliff_walking")
maximization_bias: Any = importlib.import_module("maximization_bias")
book_common: Any = importlib.import_module("book_common")


# ------------------------------------------------------------------ the env
def test_the_env_is_registered_and_follows_the_book() -> None:
    env = gym.make(MAXIMIZATION_BIAS_ID)
    assert env.reset(seed=0) == (0, {})
    masks = env.get_wrapper_attr("action_masks")
    assert masks().tolist() == [True, True] + [False] * 8  # A: left and right only
    assert env.step(1) == (2, 0.0, True, False, {"left": False})  # right from A ends at once
    assert not masks().any()
    env.reset()
    assert env.step(0) == (1, 0.0, False, False, {"left": True})  # left from A leads to B
    assert masks().all()  # B: ten actions
    state, reward, terminated, truncated, _ = env.step(9)
    assert (state, terminated, truncated) == (2, True, False)
    assert reward != 0.0


def test_reset_seeds_the_reward_draws_of_b() -> None:
    def rewards(seed: int, n: int = 20_000) -> np.ndarray:
        env = MaximizationBiasEnv()
        env.reset(seed=seed)
        drawn = []
        for _ in range(n):
            env.step(0)
            drawn.append(env.step(0)[1])
            env.reset()
        return np.asarray(drawn)

    first = rewards(3)
    np.testing.assert_array_equal(first, rewards(3))
    assert not np.array_equal(first, rewards(4))
    # N(-0.1, 1): over 20,000 draws the mean's standard error is 0.007 and the std's 0.005.
    assert first.mean() == pytest.approx(-0.1, abs=0.035)
    assert first.std() == pytest.approx(1.0, abs=0.025)


def test_the_optimal_epsilon_greedy_agent_goes_left_five_percent_of_the_time() -> None:
    # Greedy "right" in A, epsilon 0.1: a random action is "left" for one of A's two actions.
    env = MaximizationBiasEnv()
    env.reset(seed=0)
    model = TabularQ(env, exploration_initial_eps=0.1, exploration_final_eps=0.1, seed=0)
    model.policy.q_table[0, 1] = 1.0
    model.policy.q_table[0, 2:] = 5.0  # invalid in A: never chosen under A's mask
    masks = np.tile(env.action_masks(), (40_000, 1))
    actions, _ = model.predict(np.zeros(40_000, dtype=np.int64), deterministic=False, action_masks=masks)
    assert set(np.asarray(actions).tolist()) == {0, 1}
    share = np.mean(np.asarray(actions) == 0)
    assert optimal_left_share(0.1) == pytest.approx(0.05)
    assert share == pytest.approx(0.05, abs=0.005)  # standard error 0.0011


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (10, r"action must be one of 0\.\.9, got 10"),
        (-1, "action must be one of"),
        ("0", "action"),
        (2, r"action 2 is not valid in A, whose actions are 0 \(left\) and 1 \(right\)"),
    ],
)
def test_the_env_refuses_bad_actions(action: Any, match: str) -> None:
    env = MaximizationBiasEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_the_env_refuses_a_step_after_the_end_and_bad_parameters() -> None:
    env = MaximizationBiasEnv()
    env.reset(seed=0)
    env.step(1)
    with pytest.raises(ValueError, match="the episode has ended"):
        env.step(0)
    with pytest.raises(ValueError, match="std must lie in"):
        MaximizationBiasEnv(std=-1.0)
    with pytest.raises(TypeError, match="mean must be a finite number"):
        MaximizationBiasEnv(mean="low")  # type: ignore[arg-type]


# --------------------------------------------------------- the scripts' parts
def test_smoothing_is_a_trailing_mean() -> None:
    np.testing.assert_allclose(book_common.smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_the_greedy_path_of_q_star_runs_along_the_cliff() -> None:
    optimum = value_iteration(gym.make("CliffWalking-v1"), gamma=1.0)
    assert cliff_walking.greedy_path(optimum.q) == [36, *range(24, 36), 47]


def test_a_constant_model_takes_no_preset() -> None:
    model = book_common.constant_model("tabular_q", gym.make("CliffWalking-v1"), 0.1, 0.5, seed=0)
    assert (model.exploration_initial_eps, model.exploration_final_eps, model.gamma) == (0.1, 0.1, 1.0)
    assert model.learning_rate == 0.5
    assert model.env_spec is None


@pytest.mark.parametrize(
    ("script", "stem", "key"),
    [
        ("cliff_walking", "cliff_walking", "smoothed_return"),
        ("maximization_bias", "maximization_bias", "left_share"),
    ],
)
def test_the_scripts_write_their_figure_and_curves(
    tmp_path: pathlib.Path, script: str, stem: str, key: str
) -> None:
    module = {"cliff_walking": cliff_walking, "maximization_bias": maximization_bias}[script]
    module.main(["--runs", "2", "--episodes", "5", "--algos", "tabular_q", "--out", str(tmp_path)])
    data = json.loads((tmp_path / f"{stem}.json").read_text())
    assert len(data["algorithms"]["tabular_q"][key]) == 5  # one point per episode: stopped by episodes
    with Image.open(tmp_path / f"{stem}.png") as image:
        assert image.size[0] > 400


def test_the_scripts_run_every_registered_algorithm_by_default() -> None:
    assert book_common.algorithm_names() == list(TABULAR_ALGORITHMS)
    with pytest.raises(ValueError, match="unknown tabular algorithm 'ppo'"):
        book_common.algorithm_names(["ppo"])


# ------------------------------------------------------- the book's orderings
def combined_sem(first: dict[str, float], second: dict[str, float]) -> float:
    return float(np.hypot(first["sem"], second["sem"]))


def test_sarsa_settles_above_q_learning_on_cliff_walking() -> None:
    # The quick settings (4 runs of 150 episodes, settled = the last 100): the book's gap is about
    # 25, these runs give -31 against -48; the test asks for 10 and three standard errors (10).
    results = cliff_walking.cliff_experiment(["tabular_q", "sarsa"], runs=4, episodes=150)["algorithms"]
    q_learning, sarsa = results["tabular_q"]["settled_return"], results["sarsa"]["settled_return"]
    gap = sarsa["mean"] - q_learning["mean"]
    assert gap > max(10.0, 3 * combined_sem(sarsa, q_learning))
    assert results["tabular_q"]["greedy_path"] == [36, *range(24, 36), 47]  # along the cliff
    assert len(results["sarsa"]["greedy_path"]) > 14  # a safer, longer path


def test_double_q_goes_left_less_than_q_learning_early() -> None:
    # 200 runs of the first 100 episodes: Q-learning goes left about 75% of the time there, Double
    # Q about 21% (the book's figures). The test asks for a gap of 10 points and three standard
    # errors (about 6 points).
    results = maximization_bias.bias_experiment(["tabular_q", "double_q"], runs=200, episodes=100)[
        "algorithms"
    ]
    q_learning, double_q = results["tabular_q"]["early_left_share"], results["double_q"]["early_left_share"]
    gap = q_learning["mean"] - double_q["mean"]
    assert gap > max(0.1, 3 * combined_sem(q_learning, double_q))


def test_the_package_matches_a_hand_reproduction_of_the_books_mdp() -> None:
    # 100 runs of the first 100 episodes, the package's classes on the registered env against
    # plain numpy on the book's two-action A. One run's share has a std near 19 points (Q) and 16
    # (Double Q): three standard errors of the difference are about 8 and 7 points.
    results = maximization_bias.bias_experiment(["tabular_q", "double_q"], runs=100, episodes=100, hand=True)
    hand = results["hand_reproduction"]
    for package, by_hand, book in (
        ("tabular_q", "q_learning", 0.75),
        ("double_q", "double_q_learning", 0.21),
    ):
        found, expected = (
            results["algorithms"][package]["early_left_share"],
            hand[by_hand]["early_left_share"],
        )
        assert abs(found["mean"] - expected["mean"]) < 3 * combined_sem(found, expected)
        assert expected["mean"] == pytest.approx(book, abs=3 * expected["sem"] + 0.02)  # the book's figure
