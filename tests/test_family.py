"""The tabular family beside TabularQ: SARSA, Expected SARSA, Double Q-learning, Dyna-Q (every
algorithm of the registry runs the shared tests).

Each rule is pinned by a table written out by hand; the algorithms are then run through SB3's
own tools, like TabularQ.
"""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from conftest import TinyChain
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.callbacks import EvalCallback, StopTrainingOnMaxEpisodes
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from tabular_sb3 import DoubleQ, DynaQ, ExpectedSARSA, NStepSARSA, TabularQ, TabularSARSA
from tabular_sb3.algorithms import TABULAR_ALGORITHMS, get_algorithm
from tabular_sb3.common.tabular.explorer import expected_value
from tabular_sb3.common.tabular.td_write import StepWrite, TDStats
from tabular_sb3.double_q.double_q import DoubleQLearning
from tabular_sb3.expected_sarsa.expected_sarsa import ExpectedSARSARule

# Every registered algorithm beside TabularQ: a newly registered one is run by these tests too.
FAMILY = [algo for algo in TABULAR_ALGORITHMS.values() if algo is not TabularQ]
LR, GAMMA = 0.5, 0.9
INITIAL = np.array([[0.2, 0.1], [0.0, 0.3], [0.0, 0.0]])


def _rule_model(q_rows: np.ndarray, epsilon: float = 0.0, **tables: np.ndarray) -> SimpleNamespace:
    """What a rule reads of its model: gamma, epsilon, the acting table (and Double Q's two)."""
    return SimpleNamespace(
        gamma=GAMMA, exploration_rate=epsilon, policy=SimpleNamespace(q_rows=q_rows), **tables
    )


def _chain_model(algo: type, env: gym.Env | None = None) -> TabularQ:
    model = algo(
        env or TinyChain(),
        learning_rate=LR,
        gamma=GAMMA,
        exploration_initial_eps=0.0,
        exploration_final_eps=0.0,
        seed=0,
    )
    model.set_parameters({"policy": {"q_table": INITIAL}}, exact_match=False)
    if isinstance(model, DoubleQ):
        model.q_table_a[...] = model.q_table_b[...] = INITIAL
    return model


def test_sarsa_on_the_chain_by_hand():
    """SARSA chooses the next action from the table before the update, as Sutton & Barto's does."""
    model = _chain_model(TabularSARSA).learn(5)
    q00 = 0.2 + LR * (-1 + GAMMA * 0.2 - 0.2)  # stayed; the next action (chosen first) stays again
    q00 = q00 + LR * (-1 + GAMMA * 0.1 - q00)  # stayed again; the next action moves (0.1 > q00)
    q01 = 0.1 + LR * (0 + GAMMA * 0.3 - 0.1)  # moved to 1; the next action moves
    q11 = 0.3 + LR * (1 - 0.3)  # into the goal: learned at once
    expected = np.array([[q00, q01], [0.0, q11], [0.0, 0.0]])
    np.testing.assert_array_equal(model.q_table, expected)
    # The fifth step (0 -> 1) waits for its next action, which the next call chooses.
    model.learn(1, reset_num_timesteps=False)
    expected[0, 1] = q01 + LR * (0 + GAMMA * q11 - q01)
    expected[1, 1] = q11 + LR * (1 - q11)  # and that step reaches the goal
    np.testing.assert_array_equal(model.q_table, expected)


def test_sarsa_differs_from_q_learning_where_the_book_says():
    q_learning, sarsa = _chain_model(TabularQ).learn(5), _chain_model(TabularSARSA).learn(5)
    assert q_learning.policy.visits[0, 0] == 1
    assert sarsa.policy.visits[0, 0] == 2


def test_sarsa_truncation_takes_the_epsilon_greedy_expectation():
    model = _chain_model(TabularSARSA, TimeLimit(TinyChain(), max_episode_steps=1)).learn(1)
    q00 = 0.2 + LR * (-1 + GAMMA * expected_value([0.2, 0.1], 0.0) - 0.2)
    assert model.q_table[0, 0] == q00


def test_expected_sarsa_rule_by_hand():
    q_rows = INITIAL.copy()
    write = StepWrite(q_rows, np.zeros((3, 2), dtype=np.int64), TDStats())
    rule = ExpectedSARSARule(_rule_model(q_rows, epsilon=0.4), None, write)
    rule.learn(0, [0], 1, 0.0, [1], LR)
    expected_next = 0.6 * 0.3 + 0.4 * (0.0 + 0.3) / 2  # greedy share, and the uniform share
    assert q_rows[0, 1] == 0.1 + LR * (0.0 + GAMMA * expected_next - 0.1)
    rule.learn_final(0, [1], 1, 1.0, None, LR)  # terminal: no bootstrap
    assert q_rows[1, 1] == 0.3 + LR * (1.0 - 0.3)


def test_expected_sarsa_with_greedy_actions_is_q_learning():
    expected_sarsa, q_learning = _chain_model(ExpectedSARSA).learn(7), _chain_model(TabularQ).learn(7)
    np.testing.assert_array_equal(expected_sarsa.q_table, q_learning.q_table)


def test_double_q_rule_by_hand():
    """A moves with B's value of A's best next action, and the other way round."""
    q_rows, tables = np.zeros((3, 2)), np.zeros((2, 3, 2))
    picks = iter([0.1, 0.9, 0.1])  # A, B, A
    write = StepWrite(q_rows, np.zeros((3, 2), dtype=np.int64), TDStats())
    model = _rule_model(q_rows, q_table_a=tables[0], q_table_b=tables[1])
    rule = DoubleQLearning(model, SimpleNamespace(draw=lambda: next(picks)), write)
    rule.learn(0, [0], 1, 1.0, [1], LR)
    rule.learn(0, [1], 0, 2.0, [0], LR)  # B's best at 0 is action 0 (a tie: the lowest); A's value 0
    rule.learn(0, [0], 1, 1.0, [1], LR)  # A's best at 1 is action 0; B's value of it is 1
    a01 = LR * (1.0 + GAMMA * 0.0)  # B's value of A's best action at 1: 0
    b10 = LR * (2.0 + GAMMA * 0.0)  # A's value of B's best action at 0: 0
    a01 = a01 + LR * (1.0 + GAMMA * b10 - a01)
    np.testing.assert_array_equal(tables[0], [[0.0, a01], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(tables[1], [[0.0, 0.0], [b10, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(q_rows, (tables[0] + tables[1]) / 2)


def test_double_q_acts_on_the_mean_and_picks_both_tables():
    model = DoubleQ("FrozenLake-v1", seed=0).learn(3_000)
    np.testing.assert_array_equal(model.q_table, (model.q_table_a + model.q_table_b) * 0.5)
    changed_a = np.count_nonzero(model.q_table_a)
    changed_b = np.count_nonzero(model.q_table_b)
    assert changed_a > 0
    assert changed_b > 0


@pytest.mark.parametrize("algo", [algo for algo in FAMILY if not algo.supports_traces])
def test_algorithms_without_traces_refuse_a_lambda_and_drop_the_presets(algo):
    with pytest.raises(ValueError, match=f"{algo.__name__} has no eligibility traces"):
        algo("FrozenLake-v1", trace_lambda=0.9)
    if algo is DynaQ:  # MountainCar's preset is tile-coded, which Dyna-Q refuses (test_dyna_q.py)
        return
    assert algo("MountainCar-v0").trace_lambda == 0.0  # the default preset's Q(lambda) is dropped


def test_sarsa_lambda_learns_with_traces_not_cut_by_exploration():
    model = TabularSARSA("MountainCar-v0", seed=0)
    assert model.trace_lambda > 0.0  # the preset's lambda: SARSA(lambda)
    model.learn(600)
    assert np.count_nonzero(model.policy.visits) > 0
    assert np.isfinite(model.q_table).all()


def test_the_registry_names_every_algorithm():
    assert {name: algo.__name__ for name, algo in TABULAR_ALGORITHMS.items()} == {
        "tabular_q": "TabularQ",
        "sarsa": "TabularSARSA",
        "expected_sarsa": "ExpectedSARSA",
        "double_q": "DoubleQ",
        "n_step_sarsa": "NStepSARSA",
        "dyna_q": "DynaQ",
    }
    with pytest.raises(ValueError, match="unknown tabular algorithm 'sarsa_lambda'; known: tabular_q"):
        get_algorithm("sarsa_lambda")


# n-step returns carry each exploratory -10 into n targets: at the preset's step size 0.5,
# NStepSARSA (n=4) scored -114 to -8 over seeds 1-4 (100 evaluation episodes), at 0.2 4 to 7.
TAXI_SETTINGS = {"n_step_sarsa": {"learning_rate": 0.2}}


@pytest.mark.parametrize("algo", FAMILY)
def test_taxi_is_learned_by_every_member(algo):
    env_id = "Taxi-v4"
    model = algo(env_id, seed=1, **TAXI_SETTINGS.get(algo.algorithm_name, {})).learn(100_000)
    mean, _ = evaluate_policy(model, gym.make(env_id, max_episode_steps=200), n_eval_episodes=20, warn=False)
    # A random policy scores about -770 and an optimal one about 8. At this budget, over seeds 1 to 3,
    # Expected SARSA and Double Q reach 7 to 8; SARSA (on-policy, step size 0.5) -45 to -4.
    assert mean > -150.0


@pytest.mark.parametrize("algo", FAMILY)
def test_sb3_tools_drive_every_member(algo, tmp_path):
    env = make_vec_env("FrozenLake-v1", n_envs=2, seed=0)
    stop = StopTrainingOnMaxEpisodes(max_episodes=15, verbose=0)
    eval_env = Monitor(gym.make("FrozenLake-v1"))
    evaluate = EvalCallback(eval_env, eval_freq=100, n_eval_episodes=2, log_path=str(tmp_path))
    model = algo(env, seed=0).learn(5_000, callback=[stop, evaluate])
    assert model._episode_num >= 15
    assert model.num_timesteps < 5_000
    assert (tmp_path / "evaluations.npz").exists()
    for key in ("train/n_updates", "train/loss", "train/learning_rate"):
        assert key in model.logger.name_to_value
    action, _ = model.predict(np.int64(3), deterministic=True)
    assert isinstance(action, np.ndarray)
    assert action.shape == ()


@pytest.mark.parametrize("algo", [TabularQ, *FAMILY])
def test_learning_runs_are_reproducible(algo):
    first = algo("CliffWalking-v1", seed=3).learn(2_000)
    second = algo("CliffWalking-v1", seed=3).learn(2_000)
    np.testing.assert_array_equal(first.q_table, second.q_table)


@pytest.mark.parametrize(
    ("algo", "kwargs"),
    [
        (TabularSARSA, {}),
        (TabularSARSA, {"trace_lambda": 0.5}),
        (DoubleQ, {}),
        (DynaQ, {"planning_steps": 3}),
        (DynaQ, {"planning_steps": 2, "kappa": 0.01}),
        (NStepSARSA, {"n_steps": 4}),
    ],
)
def test_a_saved_and_loaded_run_resumes_exactly(algo, kwargs, tmp_path):
    """SARSA's waiting transitions, Double Q's two tables, n-step SARSA's windows and Dyna-Q's model
    are part of the file."""
    uninterrupted = algo("CliffWalking-v1", seed=0, **kwargs).learn(3_000)
    saved = algo("CliffWalking-v1", seed=0, **kwargs).learn(3_000)
    saved.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", env=saved.get_env(), force_reset=False)
    uninterrupted.learn(2_000, reset_num_timesteps=False)
    loaded.learn(2_000, reset_num_timesteps=False)
    np.testing.assert_array_equal(loaded.q_table, uninterrupted.q_table)
    for name in algo.extra_tables:
        np.testing.assert_array_equal(getattr(loaded, name), getattr(uninterrupted, name))
    for field in algo.extra_fields.values():  # the algorithm's own state, as the file stores it
        assert field.attribute is not None
        stored = field.to_json(getattr(loaded, field.attribute))
        assert stored == field.to_json(getattr(uninterrupted, field.attribute))


def test_sarsa_saves_its_waiting_transition_unless_excluded(tmp_path):
    model = TabularSARSA("CliffWalking-v1", seed=0).learn(101)
    assert model._pending_updates is not None
    model.save(tmp_path / "kept.zip")
    assert TabularSARSA.load(tmp_path / "kept.zip")._pending_updates == model._pending_updates
    model.save(tmp_path / "excluded.zip", exclude=["pending_updates"])
    assert TabularSARSA.load(tmp_path / "excluded.zip")._pending_updates is None


@pytest.mark.parametrize("algo", FAMILY)
def test_a_file_of_one_algorithm_is_refused_by_another(algo, tmp_path):
    algo("FrozenLake-v1", seed=0).learn(50).save(tmp_path / "model.zip")
    with pytest.raises(ValueError, match=f"holds a '{algo.algorithm_name}' model; TabularQ.load cannot"):
        TabularQ.load(tmp_path / "model.zip")
    TabularQ("FrozenLake-v1").save(tmp_path / "tabular_q.zip")
    with pytest.raises(ValueError, match=f"holds a 'tabular_q' model; {algo.__name__}.load cannot"):
        algo.load(tmp_path / "tabular_q.zip")
