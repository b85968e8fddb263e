"""The vector path (a Gymnasium VectorEnv) for SARSA, Expected SARSA and Double Q-learning (every
algorithm of the registry with a batched rule; the others are refused there).

Each batched rule is pinned by a table computed by hand; the algorithms then learn on Gymnasium's
vector envs and are run through SB3's own tools.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import TinyChain
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from tabular_sb3 import DoubleQ, TabularPolicy, TabularQ, TabularSARSA
from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tabular import batched_write
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import expected_value, expected_values
from tabular_sb3.common.tabular.td_write import TDStats
from tabular_sb3.double_q.double_q import BatchedDoubleQLearning
from tabular_sb3.expected_sarsa.expected_sarsa import ExpectedSARSARule
from tabular_sb3.sarsa.sarsa import BatchedSARSA

# Every registered algorithm beside TabularQ with a batched rule; the others are refused here.
FAMILY = [algo for algo in TABULAR_ALGORITHMS.values() if algo is not TabularQ and algo.batched_rule]
#: The registry's algorithms without a batched rule (Dyna-Q: its planning is one update at a time;
#: n-step SARSA: its windows).
ONE_ENV_ONLY = [algo for algo in TABULAR_ALGORITHMS.values() if not algo.batched_rule]
GAMMA, LR, EPS = 0.5, 0.1, 0.4

# A batch of six envs on a 3-state, 2-action table: envs 0 and 1 take the same entry (0, 1), env 3
# terminates, env 4 is truncated by a time limit, env 5 is a NEXT_STEP reset step (no transition).
CELLS = np.array([1, 1, 2, 5, 3, 0])
REWARDS = np.array([1.0, 2.0, 0.0, 6.0, -1.0, 0.0], dtype=np.float32)
NEXT_ROWS = np.array([1, 2, 0, 0, 2, 0])
TERMINATED = np.array([False, False, False, True, False, False])
DONES = np.array([False, False, False, True, True, False])
REAL = np.array([True, True, True, True, True, False])
Q0 = [[1.0, 0.5], [0.0, 4.0], [2.0, 3.0]]


def table_policy(values: Any = Q0) -> TabularPolicy:
    policy = TabularPolicy(spaces.Discrete(3), spaces.Discrete(2))
    policy.q_table[...] = values
    return policy


def batched_rule(
    rule_class: type, policy: TabularPolicy, step_size: Any = None, n_envs: int = 6, **model: Any
):
    """The rule on a stand-in of its model (what a rule reads: gamma, epsilon, the tables, what
    waits from a previous call), started as ``learn`` starts it."""
    settings = {
        "exploration_rate": EPS,
        "_pending_updates": None,
        "_continues_episode": False,
        "n_envs": n_envs,
    }
    stand_in = SimpleNamespace(gamma=GAMMA, policy=policy, **{**settings, **model})
    write = BatchedWrite(
        policy.q_rows, policy.visits.reshape(policy.q_rows.shape), TDStats(), step_size, n_envs
    )
    rule = rule_class(stand_in, None, write)
    rule.start()
    return rule


def update(rule: Any) -> None:
    rule.learn_batch(CELLS, REWARDS, NEXT_ROWS, TERMINATED, DONES, REAL, 5, LR)


def expectation(values: list[float], epsilon: float) -> float:
    return (1 - epsilon) * max(values) + epsilon * ((values[0] + values[1]) / 2)


@pytest.fixture(params=["dense", "sparse"])
def layout(request, monkeypatch):
    if request.param == "sparse":
        monkeypatch.setattr(batched_write, "_DENSE_CELLS", 0)
    return request.param


# ------------------------------------------------------------------------- the rules by hand
def test_expected_sarsa_batch_by_hand(layout):
    policy = table_policy()
    update(batched_rule(ExpectedSARSARule, policy))
    e0, e1, e2 = (expectation(row, EPS) for row in Q0)
    d01 = [1.0 + GAMMA * e1 - 0.5, 2.0 + GAMMA * e2 - 0.5]  # the duplicates: their mean moves (0, 1)
    d10 = 0.0 + GAMMA * e0 - 0.0
    d21 = 6.0 - 3.0  # terminated: no bootstrap
    d11 = -1.0 + GAMMA * e2 - 4.0  # truncated: bootstraps as any other
    expected = [[1.0, 0.5 + (d01[0] + d01[1]) / 2 * LR], [d10 * LR, 4.0 + d11 * LR], [2.0, 3.0 + d21 * LR]]
    np.testing.assert_array_equal(policy.q_table, expected)
    assert policy.visits.tolist() == [[0, 2], [1, 1], [0, 1]]  # env 5 made no transition


def test_sarsa_batch_waits_for_the_next_actions_by_hand(layout):
    policy = table_policy()
    rule = batched_rule(BatchedSARSA, policy)
    update(rule)
    assert policy.q_table.tolist() == Q0  # the batch waits
    rule.model.exploration_rate = 0.0  # the truncation's expectation was taken at the epsilon of its step
    rule.after_actions(np.array([0, 1, 1, 0, 0, 1]), None)  # the next actions, one per env
    d01 = [1.0 + GAMMA * 0.0 - 0.5, 2.0 + GAMMA * 3.0 - 0.5]  # Q(1, 0) and Q(2, 1), from before
    d10 = 0.0 + GAMMA * 0.5 - 0.0  # Q(0, 1) before the batch moved it
    d21 = 6.0 - 3.0
    d11 = -1.0 + GAMMA * expectation(Q0[2], EPS) - 4.0
    expected = [[1.0, 0.5 + (d01[0] + d01[1]) / 2 * LR], [d10 * LR, 4.0 + d11 * LR], [2.0, 3.0 + d21 * LR]]
    np.testing.assert_array_equal(policy.q_table, expected)
    assert policy.visits.tolist() == [[0, 2], [1, 1], [0, 1]]
    assert rule.pending_state() is None


def test_sarsa_batch_at_the_end_of_learn_keeps_what_waits(layout):
    policy = table_policy()
    rule = batched_rule(BatchedSARSA, policy)
    update(rule)
    rule.finish()  # the episodes' last transitions are learned; the others keep waiting
    d21, d11 = 6.0 - 3.0, -1.0 + GAMMA * expectation(Q0[2], EPS) - 4.0
    np.testing.assert_array_equal(policy.q_table, [[1.0, 0.5], [0.0, 4.0 + d11 * LR], [2.0, 3.0 + d21 * LR]])
    waiting = [([0], 1, 1.0, [1], LR), ([0], 1, 2.0, [2], LR), ([1], 0, 0.0, [0], LR), None, None, None]
    assert rule.pending_state() == waiting
    # The next call continues the episodes: its first actions are their next ones.
    q = policy.q_table.copy()
    resumed = batched_rule(BatchedSARSA, policy, _pending_updates=waiting, _continues_episode=True)
    np.testing.assert_array_equal(policy.q_table, q)  # they wait for the next actions
    resumed.after_actions(np.array([1, 0, 0, 1, 1, 1]), None)
    d01 = [1.0 + GAMMA * q[1, 1] - 0.5, 2.0 + GAMMA * q[2, 0] - 0.5]
    d10 = 0.0 + GAMMA * q[0, 0] - 0.0
    q[0, 1] += (d01[0] + d01[1]) / 2 * LR
    q[1, 0] += d10 * LR
    np.testing.assert_array_equal(policy.q_table, q)


def test_sarsa_waiting_transitions_take_the_expectation_when_the_episodes_do_not_go_on():
    policy = table_policy()
    waiting = [None, ([0], 1, 1.0, [1], LR)]
    batched_rule(BatchedSARSA, policy, n_envs=2, _pending_updates=waiting, _continues_episode=False)
    expected = np.array(Q0)
    expected[0, 1] = 0.5 + (1.0 + GAMMA * expectation(Q0[1], EPS) - 0.5) * LR
    np.testing.assert_array_equal(policy.q_table, expected)


class Draws:
    """A stand-in for the model's generator: the uniform draws given, in order."""

    def __init__(self, draws: list[float]) -> None:
        self.draws, self.calls = draws, []

    def random(self, n: int) -> np.ndarray:
        self.calls.append(n)
        out, self.draws = self.draws[:n], self.draws[n:]
        return np.array(out)


def test_double_q_batch_by_hand():
    table_a = np.array([[1.0, 0.5], [0.0, 4.0], [2.0, 2.0]])
    table_b = np.array([[0.0, 1.0], [3.0, 1.0], [1.0, 5.0]])
    policy = table_policy((table_a + table_b) / 2)
    # Picks A, B, A, B, A, and B for the reset step (u < 0.5 picks A): one draw per env.
    draws = Draws([0.1, 0.7, 0.2, 0.9, 0.3, 0.5])
    tables = {"q_table_a": table_a, "q_table_b": table_b, "q_table": policy.q_table, "_rng": draws}
    rule = batched_rule(BatchedDoubleQLearning, policy, **tables)
    tables = rule.tables  # the rule's stacked copy, which the model's attributes now view
    cells, rewards = np.array([1, 1, 1, 5, 3, 0]), np.array([1.0, 2.0, 3.0, 6.0, -1.0, 0.0])
    next_rows = np.array([1, 2, 2, 0, 2, 0])
    rule.learn_batch(cells, rewards, next_rows, TERMINATED, DONES, REAL, 5, LR)
    assert draws.calls == [6]
    a01 = [1.0 + GAMMA * 1.0 - 0.5, 3.0 + GAMMA * 1.0 - 0.5]  # A's best at 1 is 1, at 2 a tie: 0
    b01 = 2.0 + GAMMA * 2.0 - 1.0  # B's best at 2 is action 1, valued by A
    b21 = 6.0 - 5.0  # terminated
    a11 = -1.0 + GAMMA * 1.0 - 4.0  # truncated: bootstraps; A's best at 2 is 0, B's value 1
    expected_a = [[1.0, 0.5 + (a01[0] + a01[1]) / 2 * LR], [0.0, 4.0 + a11 * LR], [2.0, 2.0]]
    expected_b = [[0.0, 1.0 + b01 * LR], [3.0, 1.0], [1.0, 5.0 + b21 * LR]]
    np.testing.assert_array_equal(tables[0], expected_a)
    np.testing.assert_array_equal(tables[1], expected_b)
    np.testing.assert_array_equal(policy.q_table, (tables[0] + tables[1]) / 2)
    assert policy.visits.tolist() == [[0, 3], [0, 1], [0, 1]]  # a pair's visits, whichever table moved


def test_double_q_per_visit_step_sizes_count_the_pairs_visits():
    policy = table_policy(np.zeros((3, 2)))
    policy.visits[0, 1] = 1
    zeros = {"q_table_a": np.zeros((3, 2)), "q_table_b": np.zeros((3, 2)), "q_table": policy.q_table}
    step_size = PerVisitStepSize(1.0, power=1.0)
    rule = batched_rule(BatchedDoubleQLearning, policy, step_size, 2, _rng=Draws([0.1, 0.9]), **zeros)
    tables, done = rule.tables, np.ones(2, dtype=bool)
    rule.learn_batch(np.array([1, 1]), np.array([2.0, 4.0]), np.array([0, 0]), done, done, None, 2, LR)
    # Both moves take the pair's next step size, 1 / (1 + 1), counting its visits before the batch.
    assert tables[:, 0, 1].tolist() == [2.0 * 0.5, 4.0 * 0.5]
    assert policy.visits[0, 1] == 3


@pytest.mark.parametrize("epsilon", [0.0, 0.1, 0.5, 1.0])
def test_the_batched_expectation_is_the_one_env_expectation_bit_for_bit(epsilon):
    values = np.random.default_rng(0).normal(size=(50, 6)) * 10
    values[0] = 3.0  # a row of ties
    expected = [expected_value(row, epsilon) for row in values.tolist()]
    assert expected_values(values, epsilon).tolist() == expected


# ------------------------------------------------------------------------- through the loop
def chains(limits: list[int | None]) -> SyncVectorEnv:
    def make(limit: int | None) -> Any:
        return lambda: TinyChain() if limit is None else TimeLimit(TinyChain(), max_episode_steps=limit)

    return SyncVectorEnv([make(limit) for limit in limits], autoreset_mode=AutoresetMode.NEXT_STEP)


def chain_model(algo: type, envs: VectorEnv, **kwargs: Any) -> TabularQ:
    settings = {"exploration_initial_eps": 0.0, "exploration_final_eps": 0.0, "seed": 0}
    model = algo(envs, learning_rate=0.5, gamma=0.9, **{**settings, **kwargs})
    model.q_table[...] = [[0.2, 0.1], [0.0, 0.3], [0.0, 0.0]]
    if isinstance(model, DoubleQ):
        model.q_table_a[...] = model.q_table_b[...] = model.q_table
    return model


def test_sarsa_on_two_chains_by_hand():
    """Env 0 runs on; env 1's time limit truncates every episode after one step (NEXT_STEP)."""
    model = chain_model(TabularSARSA, chains([None, 1]))
    model.learn(3)  # step 1: both stay at 0 (-1); step 2: env 0 stays again, env 1 resets
    # Batch 1 is learned at step 2's choice: env 0's next action stays (0.2 > 0.1), env 1 takes the
    # expectation at its last state; both on (0, 0), so their mean moves it.
    q00 = 0.2 + ((-1 + 0.9 * 0.2 - 0.2) + (-1 + 0.9 * 0.2 - 0.2)) / 2 * 0.5
    assert model.q_table.tolist() == [[q00, 0.1], [0.0, 0.3], [0.0, 0.0]]
    assert model._pending_updates == [([0], 0, -1.0, [0], 0.5), None]  # step 2's waits
    assert model.policy.visits.tolist() == [[2, 0], [0, 0], [0, 0]]

    model.learn(1, reset_num_timesteps=False)  # step 3: both move to 1 (0.1 > q00), reward 0
    q00 = q00 + (-1 + 0.9 * 0.1 - q00) * 0.5  # the waiting one, with this call's first action
    q01 = 0.1 + (0 + 0.9 * 0.3 - 0.1) * 0.5  # env 1's truncation is learned when learn returns
    assert model.q_table.tolist() == [[q00, q01], [0.0, 0.3], [0.0, 0.0]]
    assert model._pending_updates == [([0], 1, 0.0, [1], 0.5), None]  # env 0's move waits

    model.learn(1)  # a new run: what waited takes the expectation (epsilon 0: the max), first
    q01 = q01 + (0 + 0.9 * 0.3 - q01) * 0.5
    q01 = q01 + (0 + 0.9 * 0.3 - q01) * 0.5  # then env 1's first step, truncated; env 0's waits
    assert model.q_table.tolist() == [[q00, q01], [0.0, 0.3], [0.0, 0.0]]


@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda mode: mode.name)
def test_sarsa_truncation_bootstraps_from_the_last_observation_in_every_autoreset_mode(mode):
    envs = SyncVectorEnv([lambda: TimeLimit(TinyChain(), max_episode_steps=1)], autoreset_mode=mode)
    model = chain_model(TabularSARSA, envs)
    model.q_table[0] = [0.1, 0.2]  # the greedy action moves to 1, where the time limit ends it
    model.learn(1)
    # Expected SARSA's target at state 1 (epsilon 0: its max), not at the next episode's state 0.
    assert model.q_table[0, 1] == 0.2 + (0 + 0.9 * 0.3 - 0.2) * 0.5
    assert model._pending_updates is None


@pytest.mark.parametrize("seed", [0, 1, 2, 7])
def test_double_q_draws_one_pick_per_env_after_the_actions(seed):
    model = chain_model(DoubleQ, chains([None, None]), seed=seed)
    before = model.q_table.copy()
    model.learn(2)  # one vector step: both envs stay at 0 (no exploration draws, no ties)
    reference = np.random.default_rng(seed)
    picks_b = reference.random(2) >= 0.5
    changed = [not np.array_equal(table, before) for table in (model.q_table_a, model.q_table_b)]
    assert changed == [not picks_b.all(), bool(picks_b.any())]
    assert model._rng.random() == reference.random()  # the stream goes on from there


@pytest.mark.parametrize("algo", [TabularQ, TabularSARSA])
def test_traces_stay_refused_on_the_vector_path(algo):
    with pytest.raises(ValueError, match=rf"trace_lambda=0.5 \({algo.__name__}'s eligibility traces\)"):
        algo(chains([None, None]), trace_lambda=0.5)


@pytest.mark.parametrize("algo", ONE_ENV_ONLY)
def test_a_registered_algorithm_without_a_batched_rule_is_refused_naming_the_way_out(algo):
    with pytest.raises(ValueError, match=f"{algo.__name__} has no batched update rule.*use an SB3 VecEnv"):
        algo(chains([None, None]))


def test_an_algorithm_without_a_batched_rule_is_refused():
    class OneEnvOnly(TabularSARSA):
        batched_rule = False

    with pytest.raises(ValueError, match="OneEnvOnly has no batched update rule"):
        OneEnvOnly(chains([None, None]))


@pytest.mark.parametrize("algo", ONE_ENV_ONLY)
def test_a_registered_algorithm_without_a_batched_rule_is_refused_before_learning(algo, tmp_path):
    with pytest.raises(ValueError, match=f"{algo.__name__} has no batched update rule"):
        algo(chains([None, None]))
    algo(TinyChain(), seed=0).learn(5).save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", env=chains([None, None]))
    before = loaded.q_table.copy()
    with pytest.raises(ValueError, match=f"{algo.__name__} has no batched update rule"):
        loaded.learn(10)
    np.testing.assert_array_equal(loaded.q_table, before)
    assert loaded.num_timesteps == 5


# ------------------------------------------------------------------------ learning, SB3 tools
def cliff_envs(n_envs: int = 8) -> VectorEnv:
    return gym.make_vec("CliffWalking-v1", num_envs=n_envs, vectorization_mode="sync")


def greedy_cliff_return(model: TabularQ) -> float:
    env = gym.make("CliffWalking-v1", max_episode_steps=200)
    mean, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True, warn=False)
    return float(mean)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("algo", FAMILY)
def test_every_member_learns_the_cliff_on_a_vector_env(algo, seed):
    model = algo(cliff_envs(), seed=seed).learn(50_000)
    # A random policy averages about -2,000 in 200 steps; the optimal path is -13, the safe one -17,
    # and a policy that never reaches the goal scores -200 or less. At this budget every member
    # reaches -13 to -17 on seeds 0 to 2.
    assert greedy_cliff_return(model) >= -50.0
    assert np.isfinite(model.q_table).all()


class Tables(BaseCallback):
    """Copies of the model's tables at every step (a callback sees them before the step is learned)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[list[np.ndarray]] = []

    def _on_step(self) -> bool:
        self.seen.append([table.copy() for table in tables_of(self.model)])
        return True


def tables_of(model: Any) -> list[np.ndarray]:
    return [model.q_table, model.policy.visits] + [getattr(model, name) for name in model.extra_tables]


# SB3 warns that the eval env (a DummyVecEnv) is not of the training env's type (the adapter).
@pytest.mark.filterwarnings("ignore:Training and eval env are not of the same type")
@pytest.mark.parametrize("algo", FAMILY)
def test_sb3_callbacks_evaluation_and_save_load_on_a_vector_env(algo, tmp_path):
    eval_env = Monitor(gym.make("CliffWalking-v1", max_episode_steps=50))
    evaluation = EvalCallback(eval_env, eval_freq=100, n_eval_episodes=2, log_path=str(tmp_path), verbose=0)
    prefix = algo.algorithm_name
    checkpoints = CheckpointCallback(save_freq=200, save_path=str(tmp_path), name_prefix=prefix)
    recorder = Tables()
    model = algo(cliff_envs(), seed=0).learn(
        4_000, callback=CallbackList([evaluation, checkpoints, recorder])
    )
    # Callbacks are called once per vector step (NEXT_STEP reset steps included, which add no timestep).
    vector_steps = len(recorder.seen)
    assert vector_steps >= 500
    assert len(evaluation.evaluations_results) == vector_steps // 100
    assert evaluation.evaluations_timesteps == sorted(set(evaluation.evaluations_timesteps))
    assert len(list(tmp_path.glob(f"{prefix}_*_steps.zip"))) == vector_steps // 200
    mean, _ = evaluate_policy(model, gym.make("CliffWalking-v1", max_episode_steps=50), 2, warn=False)
    assert -100.0 * 50 <= mean <= -13.0  # between the worst return in 50 steps and the optimal one
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model", env=cliff_envs())
    for ours, theirs in zip(tables_of(model), tables_of(loaded), strict=True):
        np.testing.assert_array_equal(ours, theirs)
    loaded.learn(800, reset_num_timesteps=False)
    assert 0 <= loaded.num_timesteps - (model.num_timesteps + 800) < 8  # the last step may go past
    assert loaded.policy.visits.sum() > model.policy.visits.sum()


@pytest.mark.parametrize("algo", FAMILY)
def test_a_vector_run_is_determined_by_its_seed(algo):
    first, second = (algo(cliff_envs(), seed=3).learn(3_000) for _ in range(2))
    for ours, theirs in zip(tables_of(first), tables_of(second), strict=True):
        np.testing.assert_array_equal(ours, theirs)
    other = algo(cliff_envs(), seed=4).learn(3_000)
    assert not np.array_equal(first.q_table, other.q_table)


@pytest.mark.parametrize("algo", FAMILY)
def test_a_saved_and_loaded_vector_run_resumes_exactly(algo, tmp_path):
    """SARSA's waiting batch, Double Q's tables and the model's draw stream are part of the file."""
    in_memory = algo(cliff_envs(), seed=0).learn(3_000)
    in_memory.learn(3_000, reset_num_timesteps=False)
    first_half = algo(cliff_envs(), seed=0).learn(3_000)
    if algo is TabularSARSA:
        assert first_half._pending_updates is not None  # envs in mid-episode wait for their action
    first_half.save(tmp_path / "half")
    resumed = algo.load(tmp_path / "half")
    resumed.set_env(first_half.get_env(), force_reset=False)
    resumed.learn(3_000, reset_num_timesteps=False)
    for ours, theirs in zip(tables_of(in_memory), tables_of(resumed), strict=True):
        np.testing.assert_array_equal(ours, theirs)
    assert resumed._rng.bit_generator.state == in_memory._rng.bit_generator.state


class InfiniteRewardAt(VectorEnv):
    """Two envs in state 0 or 1 (the action taken), paid 1 a step, until env 0 is paid ``inf`` at
    step ``at`` (counted from 1)."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, at: int) -> None:
        self.num_envs, self.at, self.calls = 2, at, 0
        self.single_observation_space = spaces.Discrete(2)
        self.single_action_space = spaces.Discrete(2)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, 2)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, 2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        return np.zeros(2, dtype=np.int64), {}

    def step(self, actions: Any) -> tuple[Any, ...]:
        self.calls += 1
        rewards = np.ones(2, dtype=np.float32)
        if self.calls == self.at:
            rewards[0] = np.inf
        no = np.zeros(2, dtype=np.bool_)
        return np.asarray(actions, dtype=np.int64), rewards, no, no, {}


@pytest.mark.parametrize("algo", FAMILY)
def test_a_non_finite_reward_is_refused_and_leaves_the_tables(algo):
    recorder = Tables()
    model = algo(InfiniteRewardAt(at=5), seed=0, exploration_final_eps=0.5)
    with pytest.raises(ValueError, match=r"at timestep 10: non-finite TD update of .*entry \d+: reward=inf"):
        model.learn(100, callback=recorder)
    assert len(recorder.seen) == 5  # the error comes before step 6 is taken
    for ours, seen in zip(tables_of(model), recorder.seen[-1], strict=True):
        np.testing.assert_array_equal(ours, seen)  # as the callback saw them at step 5
    assert recorder.seen[-1][1].sum() == 8  # steps 1 to 4 were learned
