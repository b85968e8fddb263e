"""The exact optimum (value iteration on ``P``), its callback, and Q* as the oracle of learning."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import KVWriter, Logger

from tabular_sb3 import TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.common.optimality import OPTIMALITY_KEYS, OptimalityCallback, optimality_figures
from tabular_sb3.common.optimum import Transitions, initial_state_distribution, value_iteration
from tabular_sb3.common.schedules import PerVisitStepSize


class TinyMDP(gym.Env):
    """Four states, two actions, computable by hand.

    0: action 0 goes to 1 (reward 0); action 1 ends with reward 1.
    1: action 0 ends with reward 10 half the time, else goes back to 0; action 1 stays, reward -1.
    2: terminal (entered only by ending transitions). 3: a loop of reward 0 that nothing enters.
    """

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(2)

    def __init__(self, loop_reward: float = 0.0) -> None:
        self.P: dict[int, dict[int, list[tuple[float, int, float, bool]]]] = {
            0: {0: [(1.0, 1, 0.0, False)], 1: [(1.0, 2, 1.0, True)]},
            1: {0: [(0.5, 2, 10.0, True), (0.5, 0, 0.0, False)], 1: [(1.0, 1, -1.0, False)]},
            2: {0: [(1.0, 2, 0.0, True)], 1: [(1.0, 2, 0.0, True)]},
            3: {0: [(1.0, 3, loop_reward, False)], 1: [(1.0, 3, loop_reward, False)]},
        }
        self.initial_state_distrib = np.array([1.0, 0.0, 0.0, 0.0])


def reference_q_star(env: gym.Env, gamma: float, sweeps: int) -> np.ndarray:
    """Q* by plain loops over ``P``, independent of the module under test."""
    table = env.unwrapped.P  # type: ignore[attr-defined]
    q = np.zeros((len(table), len(table[0])))
    for _ in range(sweeps):
        v = q.max(axis=1)
        for s, row in table.items():
            for a, outcomes in row.items():
                q[s, a] = sum(p * (r + (0.0 if done else gamma * v[s2])) for p, s2, r, done in outcomes)
    return q


def test_value_iteration_matches_the_hand_computed_values() -> None:
    # gamma 1/2: V(0) = V(1) / 2 and V(1) = 5 + V(0) / 4, so V(1) = 40/7 and V(0) = 20/7.
    optimum = value_iteration(TinyMDP(), gamma=0.5)
    expected = np.array([[20 / 7, 1.0], [40 / 7, -1 + 0.5 * 40 / 7], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(optimum.q, expected, atol=1e-11)
    np.testing.assert_allclose(optimum.v, expected.max(axis=1), atol=1e-11)
    assert optimum.optimal.tolist() == [[True, False], [True, False], [True, True], [True, True]]
    assert optimum.terminal.tolist() == [False, False, True, False]
    np.testing.assert_array_equal(optimum.initial, [1.0, 0.0, 0.0, 0.0])


def test_policy_values_solve_the_bellman_equation_of_the_policy() -> None:
    optimum = value_iteration(TinyMDP(), gamma=0.5)
    # Ending at once from 0 is worth 1; staying in 1 is worth -1 / (1 - 1/2) = -2.
    np.testing.assert_allclose(optimum.policy_values(np.array([1, 1, 0, 0])), [1.0, -2.0, 0.0, 0.0])
    assert optimum.value_gap(np.array([1, 1, 0, 0])) == pytest.approx(20 / 7 - 1, abs=1e-11)
    assert optimum.value_gap(optimum.q.argmax(axis=1)) == pytest.approx(0.0, abs=1e-11)


def test_epsilon_greedy_values_match_the_hand_computed_ones() -> None:
    # epsilon 1/2 with two actions: V(s) = 3/4 max + 1/4 min. With gamma 1/2 that gives
    # V(1) = 454/103 and V(0) = 196/103 (state 0 still prefers going to 1, state 1 ending).
    optimum = value_iteration(TinyMDP(), gamma=0.5, epsilon=0.5)
    v0, v1 = 196 / 103, 454 / 103
    expected = np.array([[0.5 * v1, 1.0], [5 + 0.25 * v0, -1 + 0.5 * v1], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(optimum.q, expected, atol=1e-11)
    np.testing.assert_allclose(optimum.v[:2], [v0, v1], atol=1e-11)
    assert optimum.optimal[:2].tolist() == [[True, False], [True, False]]
    # Epsilon-greedy around the greedy actions is the best epsilon-greedy policy: its values are V.
    np.testing.assert_allclose(optimum.policy_values(optimum.q.argmax(axis=1)), optimum.v, atol=1e-11)
    assert optimum.value_gap(optimum.q.argmax(axis=1)) == pytest.approx(0.0, abs=1e-11)
    with pytest.raises(ValueError, match="epsilon must lie in"):
        value_iteration(TinyMDP(), gamma=0.5, epsilon=1.5)


def test_undiscounted_values_of_looping_policies() -> None:
    optimum = value_iteration(TinyMDP(), gamma=1.0)
    # With gamma 1: V(1) = 5 + V(0) / 2 and V(0) = V(1), so both are 10.
    np.testing.assert_allclose(optimum.v, [10.0, 10.0, 0.0, 0.0], atol=1e-9)
    assert optimum.q[1, 1] == pytest.approx(9.0, abs=1e-9)
    # Staying in 1 costs -1 forever: no finite value there nor from 0; the reward-free loop 3 is 0.
    values = optimum.policy_values(np.array([0, 1, 0, 0]))
    assert np.isnan(values[0])
    assert np.isnan(values[1])
    assert values[3] == 0.0
    assert optimum.value_gap(np.array([0, 1, 0, 0])) == float("inf")
    np.testing.assert_allclose(optimum.policy_values(np.zeros(4, dtype=np.int64)), [10.0, 10.0, 0.0, 0.0])


def test_value_iteration_refuses_a_cycle_that_earns_forever() -> None:
    with pytest.raises(ValueError, match="did not converge in 50 sweeps"):
        value_iteration(TinyMDP(loop_reward=1.0), gamma=1.0, max_iterations=50)
    assert value_iteration(TinyMDP(loop_reward=1.0), gamma=0.5).v[3] == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("env_id", "gamma"), [("FrozenLake-v1", 0.99), ("Taxi-v4", 0.9), ("CliffWalking-v1", 1.0)]
)
def test_value_iteration_agrees_with_plain_loops_on_toy_text(env_id: str, gamma: float) -> None:
    env = gym.make(env_id)
    optimum = value_iteration(env, gamma=gamma)
    np.testing.assert_allclose(optimum.q, reference_q_star(env, gamma, optimum.iterations + 50), atol=1e-9)
    distribution = initial_state_distribution(env)
    assert distribution is not None
    assert distribution.sum() == pytest.approx(1.0)
    assert optimum.value_gap(optimum.q.argmax(axis=1)) == pytest.approx(0.0, abs=1e-8)


class NoTable(gym.Env):
    observation_space = spaces.Discrete(2)
    action_space = spaces.Discrete(2)


class BoxWithTable(TinyMDP):
    observation_space = spaces.Box(0.0, 1.0, (1,))  # type: ignore[assignment]


def with_table(change: Any) -> TinyMDP:
    env = TinyMDP()
    change(env.P)
    return env


@pytest.mark.parametrize(
    ("env", "error", "match"),
    [
        (NoTable(), TypeError, "has no transition table P"),
        (BoxWithTable(), TypeError, "needs a Discrete observation_space"),
        (with_table(lambda p: p.pop(3)), ValueError, "an entry for each of the 4 states"),
        (with_table(lambda p: p[0].pop(1)), ValueError, r"P\[0\] must have an entry for each of the 2"),
        (with_table(lambda p: p[0].update({1: []})), ValueError, r"P\[0\]\[1\] must be a non-empty"),
        (with_table(lambda p: p[0].update({1: [(1.0, 9, 0.0, True)]})), ValueError, "next state"),
        (with_table(lambda p: p[0].update({1: [(0.7, 2, 0.0, True)]})), ValueError, "sum to 0.7"),
        (with_table(lambda p: p[0].update({1: [(1.0, 2, np.nan, True)]})), ValueError, "finite"),
        (with_table(lambda p: p[0].update({1: [(1.0, 2)]})), ValueError, "not a .prob, next_state"),
        # float(10**400) overflows: refused as a reward, not raised as an OverflowError.
        (
            with_table(lambda p: p[0].update({1: [(1.0, 2, 10**400, True)]})),
            ValueError,
            r"P\[0\]\[1\] has a reward <an int of about 401 digits> that is not a finite",
        ),
        (
            with_table(lambda p: p[0].update({1: [(10**400, 2, 0.0, True)]})),
            ValueError,
            "probability <an int of about 401 digits> outside",
        ),
        # bool("no") is True: a terminated flag that is not a bool is refused, not read as true.
        (
            with_table(lambda p: p[0].update({1: [(1.0, 2, 1.0, "no")]})),
            TypeError,
            "terminated='no' .str., not a bool",
        ),
        (
            with_table(lambda p: p[0].update({1: [(1.0, 2, 1.0, 2)]})),
            TypeError,
            "terminated=2 .int., not a bool",
        ),
        (with_table(lambda p: p[0].update({1: [(1.0, 2, 1.0, None)]})), TypeError, "terminated=None"),
    ],
)
def test_value_iteration_refuses_bad_envs(env: gym.Env, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        value_iteration(env, gamma=0.9)


def test_flags_of_zero_and_one_are_read_as_terminated() -> None:
    as_ints = with_table(lambda p: [outcomes.__setitem__(i, (*o[:3], int(o[3])))
                                    for row in p.values() for outcomes in row.values()
                                    for i, o in enumerate(outcomes)])  # fmt: skip
    assert np.array_equal(value_iteration(as_ints, gamma=0.9).q, value_iteration(TinyMDP(), gamma=0.9).q)


@pytest.mark.parametrize(
    "distribution",
    [
        [np.nan, 0.0, 0.0, 0.0],
        [np.nan, np.nan, np.nan, np.nan],
        [np.inf, 0.0, 0.0, 0.0],
        [10**400, 0, 0, 0],
        ["a", "b", "c", "d"],
    ],
    ids=["one-nan", "all-nan", "inf", "huge-int", "strings"],
)
def test_a_start_distribution_that_is_not_probabilities_is_refused(distribution: list) -> None:
    env = TinyMDP()
    env.initial_state_distrib = distribution  # type: ignore[assignment]
    with pytest.raises(ValueError, match="initial_state_distrib must be"):
        initial_state_distribution(env)
    with pytest.raises(ValueError, match="initial_state_distrib must be"):
        value_iteration(env, gamma=0.9)  # rather than a value gap of 0.0 later


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gamma": 1.5}, "gamma must lie in"),
        ({"gamma": 0.9, "tolerance": 0.0}, "tolerance must lie in"),
        ({"gamma": 0.9, "max_iterations": 0}, "max_iterations"),
    ],
)
def test_value_iteration_refuses_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        value_iteration(TinyMDP(), **kwargs)


def test_policy_values_refuse_bad_actions() -> None:
    optimum = value_iteration(TinyMDP(), gamma=0.5)
    with pytest.raises(ValueError, match="actions must be 4 integers"):
        optimum.policy_values(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match=r"actions must lie in 0\.\.1"):
        optimum.policy_values(np.array([0, 2, 0, 0]))
    assert Transitions.from_env(TinyMDP()).terminal_states().tolist() == [False, False, True, False]


def constant_step_model(env: gym.Env, gamma: float, epsilon: float) -> TabularQ:
    """TabularQ with step size 1 and a constant epsilon: an env object takes no preset's schedule."""
    return TabularQ(
        env,
        learning_rate=1.0,
        gamma=gamma,
        exploration_initial_eps=epsilon,
        exploration_final_eps=epsilon,
        seed=0,
    )


class StartAnywhere(gym.Wrapper):
    """Start each episode in a random state of ``states``: Q* does not depend on where episodes
    start, and starting anywhere spreads the visits that a start by the cliff concentrates."""

    def __init__(self, env: gym.Env, states: list[int]) -> None:
        super().__init__(env)
        self.states = np.asarray(states)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        _, info = self.env.reset(seed=seed, options=options)
        state = int(self.env.unwrapped.np_random.choice(self.states))
        self.env.unwrapped.s = state  # type: ignore[attr-defined]
        return state, info


def taxi() -> gym.Env:
    return gym.make("Taxi-v4")


def cliff_walking_from_anywhere() -> gym.Env:
    # A short time limit ends the random walks stuck by the cliff; truncation still bootstraps.
    off_cliff = [s for s in range(48) if not 37 <= s <= 47]
    return StartAnywhere(gym.make("CliffWalking-v1", max_episode_steps=30), off_cliff)


@pytest.mark.parametrize(
    ("make_env", "gamma", "epsilon", "steps"),
    [
        # Taxi's 300 random starts spread the visits over 2,400 pairs; epsilon 0.1 concentrates
        # them on the learned routes: 400k steps bring 115 entries to 1,000 visits.
        (taxi, 0.99, 0.1, 400_000),
        # Random actions from random starts: 300k steps bring 115 of the 148 entries there.
        (cliff_walking_from_anywhere, 1.0, 1.0, 300_000),
    ],
)
def test_q_learning_with_step_size_one_reaches_q_star_on_deterministic_envs(
    make_env: Any, gamma: float, epsilon: float, steps: int
) -> None:
    # With step size 1 on a deterministic env, an update writes its target exactly: an entry
    # visited often is Q* to rounding. Only Q-learning's max target has this fixed point (SARSA's
    # follows the exploring policy), so this test is TabularQ's alone.
    env = make_env()
    model = constant_step_model(env, gamma, epsilon).learn(steps)
    often = model.policy.visits >= 1_000
    assert np.count_nonzero(often) >= 100, "the budget must bring at least 100 entries to 1,000 visits"
    q_star = reference_q_star(env, gamma, 400)
    np.testing.assert_allclose(model.q_table[often], q_star[often], rtol=0, atol=1e-9)


# At a constant epsilon the on-policy rules learn the values of the epsilon-greedy policy they
# follow, whose best greedy action can differ from Q*'s (FrozenLake's state 2); the off-policy
# ones learn Q* itself.
ON_POLICY = {"sarsa": 0.1, "expected_sarsa": 0.1, "n_step_sarsa": 0.1}
OFF_POLICY = {"tabular_q": 0.0, "double_q": 0.0}
# Dyna-Q's model keeps each pair's last outcome, as the book's tabular Dyna-Q does (it assumes a
# deterministic env): on the slippery lake its planning replays single samples, so its oracle is
# checked on deterministic envs (tests/test_dyna_q.py).
DETERMINISTIC_MODEL = {"dyna_q"}


def test_every_registered_algorithm_has_its_frozen_lake_oracle() -> None:
    assert set(TABULAR_ALGORITHMS) == set(ON_POLICY) | set(OFF_POLICY) | DETERMINISTIC_MODEL


@pytest.mark.parametrize("name", sorted(set(TABULAR_ALGORITHMS) - DETERMINISTIC_MODEL))
def test_greedy_action_is_optimal_on_slippery_frozen_lake(name: str) -> None:
    # Budget: 200k steps, epsilon from 1 to 0.1 over the first half then held, and a per-entry
    # step size 0.5 * (100 / (99 + n)) ** 0.8 after the n-th update. Exact ties count as optimal.
    # The oracle: Q* for the off-policy rules, the best 0.1-greedy policy's values for the others.
    epsilon = {**ON_POLICY, **OFF_POLICY}[name]
    env = gym.make("FrozenLake-v1")
    model = TABULAR_ALGORITHMS[name](
        env,
        learning_rate=PerVisitStepSize(0.5, power=0.8, offset=100),
        gamma=0.99,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.1,
        exploration_fraction=0.5,
        seed=0,
    ).learn(200_000)
    optimum = value_iteration(env, gamma=0.99, epsilon=epsilon)
    visited = (model.policy.visits > 0).any(axis=1) & ~optimum.terminal
    greedy, _ = model.predict(np.arange(16), deterministic=True)
    assert np.count_nonzero(visited) == 11  # every non-terminal state of the 4x4 lake but the goal's
    assert optimum.optimal[np.arange(16), greedy][visited].all()
    if epsilon == 0.0:  # and against the independent Q*
        q_star = reference_q_star(env, 0.99, 3_000)
        assert np.all(q_star[np.arange(16), greedy][visited] >= q_star.max(axis=1)[visited] - 1e-6)


class Records(KVWriter):
    """A logger output that keeps what each dump wrote, and at which step."""

    def __init__(self) -> None:
        self.dumps: list[tuple[int, dict[str, Any]]] = []

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0) -> None:
        self.dumps.append((step, dict(key_values)))

    def close(self) -> None:
        pass


@pytest.mark.parametrize("n_envs", [1, 2])
def test_callback_dumps_each_evaluation_at_its_step(n_envs: int) -> None:
    records = Records()
    model = TabularQ(make_vec_env("FrozenLake-v1", n_envs=n_envs, seed=1), gamma=0.95, seed=1)
    model.set_logger(Logger(folder=None, output_formats=[records]))
    callback = OptimalityCallback(eval_freq=500)
    model.learn(3_000, callback=callback, log_interval=None)
    assert len(callback.history) == 6 // n_envs
    # As EvalCallback: each evaluation appears at its own step, the last one included.
    dumped = [
        (step, {key: values[key] for key in OPTIMALITY_KEYS})
        for step, values in records.dumps
        if OPTIMALITY_KEYS[0] in values
    ]
    assert dumped == callback.history
    assert all(values["time/total_timesteps"] == step for step, values in records.dumps)


def test_callback_logs_the_figures_in_learn(tmp_path: Any) -> None:
    env = gym.make("FrozenLake-v1")
    callback = OptimalityCallback(eval_freq=1_000)
    model = TabularQ(env, gamma=0.95, seed=1).learn(3_000, callback=callback, log_interval=None)
    assert [step for step, _ in callback.history] == [1_000, 2_000, 3_000]
    # Evaluate the final table (recorded, not dumped: the logger holds it), and recompute the
    # figures from it and an independent Q*.
    figures = callback.evaluate()
    logged = model.logger.name_to_value
    assert {key: logged[key] for key in OPTIMALITY_KEYS} == figures
    q_star = reference_q_star(env, 0.95, 2_000)
    visits = model.policy.visits
    errors = np.abs(model.q_table - q_star)[visits > 0]
    assert figures["eval/q_error_max"] == pytest.approx(errors.max(), abs=1e-9)
    assert figures["eval/q_error_mean"] == pytest.approx(errors.mean(), abs=1e-9)
    states = (visits > 0).any(axis=1)
    greedy = model.q_table.argmax(axis=1)
    optimal = q_star[np.arange(16), greedy] >= q_star.max(axis=1) - 1e-6
    assert figures["eval/optimal_action_rate"] == pytest.approx(optimal[states].mean())
    assert 0 < figures["eval/optimal_action_rate"] < 1  # after 3,000 steps: some right, some wrong
    assert figures["eval/value_gap"] > 0


def test_figures_of_a_table_set_to_q_star_and_to_its_opposite() -> None:
    env = gym.make("Taxi-v4")
    model = TabularQ(env, gamma=0.9, seed=0)
    optimum = value_iteration(env, gamma=0.9)
    model.policy.q_table[...] = optimum.q
    model.policy.visits[...] = 1
    figures = optimality_figures(model, optimum)
    assert figures["eval/q_error_max"] == 0.0
    assert figures["eval/optimal_action_rate"] == 1.0
    assert figures["eval/value_gap"] == pytest.approx(0.0, abs=1e-9)
    model.policy.q_table[...] = -optimum.q
    figures = optimality_figures(model, optimum)
    assert figures["eval/q_error_max"] == pytest.approx(2 * np.abs(optimum.q).max())
    assert figures["eval/optimal_action_rate"] < 0.5
    assert figures["eval/value_gap"] > 1.0


def test_callback_refuses_a_table_of_another_shape_and_bad_arguments() -> None:
    model = TabularQ(gym.make("FrozenLake-v1"), seed=0)
    with pytest.raises(ValueError, match=r"table has shape \(16, 4\) and the env's optimum \(500, 6\)"):
        model.learn(10, callback=OptimalityCallback(eval_freq=5, env="Taxi-v4"))
    with pytest.raises(ValueError, match="eval_freq"):
        OptimalityCallback(eval_freq=0)
    with pytest.raises(TypeError, match="env must be a Gymnasium env"):
        OptimalityCallback(env=3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs the callback set up"):
        OptimalityCallback().evaluate()
    for verbose in ("x", 1.5, None):
        with pytest.raises(TypeError, match="verbose must be an int"):
            OptimalityCallback(verbose=verbose)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="verbose must be >= 0"):
        OptimalityCallback(verbose=-1)
