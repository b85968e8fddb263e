"""Watkins's Q(lambda) with replacing traces: a hand-computed table and a plain reference loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import TinyChain
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import TabularQ
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tile_coding import TileCoding


def _greedy_chain(env: gym.Env, trace_lambda: float) -> TabularQ:
    model = TabularQ(
        env,
        learning_rate=0.5,
        gamma=0.9,
        trace_lambda=trace_lambda,
        exploration_initial_eps=0.0,
        exploration_final_eps=0.0,
    )
    initial = np.array([[0.2, 0.1], [0.0, 0.3], [0.0, 0.0]])
    model.set_parameters({"policy": {"q_table": initial}}, exact_match=False)
    return model


def test_golden_q_lambda_table_on_the_chain():
    """Three greedy steps of Q(0.5) on TinyChain, every update written out by hand."""
    model = _greedy_chain(TinyChain(), trace_lambda=0.5)
    model.learn(3)
    lr, decay = 0.5, 0.9 * 0.5
    # t1: stay in state 0 (0.2 > 0.1), reward -1; the trace of (0, 0) is 1, then decays to 0.45.
    delta = -1 + 0.9 * 0.2 - 0.2
    q00 = 0.2 + lr * delta
    # t2: move right (0.1 > q00), reward 0, to state 1; the old pair gets its decayed share.
    delta = 0 + 0.9 * 0.3 - 0.1
    q01 = 0.1 + lr * delta
    q00 = q00 + lr * delta * decay
    # t3: into the goal, reward 1, terminal: no bootstrap, and the traces carry it two steps back.
    delta = 1 - 0.3
    q11 = 0.3 + lr * delta
    q01 = q01 + lr * delta * decay
    q00 = q00 + lr * delta * decay**2
    np.testing.assert_allclose(model.q_table, [[q00, q01], [0.0, q11], [0.0, 0.0]], rtol=0, atol=1e-15)
    assert not model._traces.any()  # cleared at the episode's end


def test_traces_do_not_cross_episode_boundaries():
    with_traces = _greedy_chain(TinyChain(), trace_lambda=0.5).learn(5)
    # The second episode starts in state 0 again: its first update must not reach the first
    # episode's pairs, so (1, 1) changes only through its own TD errors.
    q11 = 0.3 + 0.5 * (1 - 0.3)
    assert with_traces.q_table[1, 1] == pytest.approx(q11 + 0.5 * (1 - q11))


def test_truncation_still_bootstraps_with_traces():
    model = _greedy_chain(TimeLimit(TinyChain(), max_episode_steps=2), trace_lambda=0.5).learn(2)
    lr = 0.5
    delta1 = -1 + 0.9 * 0.2 - 0.2
    q00 = 0.2 + lr * delta1
    delta2 = 0 + 0.9 * 0.3 - 0.1  # truncated in state 1: bootstraps from it anyway
    np.testing.assert_allclose(
        model.q_table[0], [q00 + lr * delta2 * 0.45, 0.1 + lr * delta2], rtol=0, atol=1e-15
    )


def reference_q_lambda(make_env, steps: int, seed: int, **hyperparameters) -> np.ndarray:
    """Watkins's Q(lambda) written plainly: dense traces, one draw at a time, the documented
    draw order (one uniform per decision, one more for a random action or a greedy tie)."""
    model = TabularQ(make_env(), seed=seed, **hyperparameters)
    env = make_vec_env(make_env, n_envs=1, seed=seed)
    policy = model.policy
    q = np.zeros(policy.q_rows.shape)
    rng = np.random.default_rng(seed)
    traces = np.zeros(q.size)
    lr, gamma, decay = model.learning_rate, model.gamma, model.gamma * model.trace_lambda
    epsilon = model.exploration_final_eps
    env.seed(seed)
    obs = env.reset()

    def rows_of(observation):
        rows = policy.obs_to_index(observation)[0][0]
        return list(np.atleast_1d(rows))

    def values(rows):
        return q[rows].sum(axis=0)

    for _ in range(steps):
        rows = rows_of(obs)
        current = values(rows)
        if rng.random() < epsilon:
            action = int(rng.random() * q.shape[1])
        else:
            best = np.flatnonzero(current == current.max())
            action = int(best[0]) if len(best) == 1 else int(best[int(rng.random() * len(best))])
        if current[action] != current.max():
            traces[:] = 0.0  # an exploratory action cuts the traces
        obs, rewards, dones, infos = env.step(np.array([action]))
        if not dones[0]:
            target = rewards[0] + gamma * values(rows_of(obs)).max()
        elif infos[0]["TimeLimit.truncated"]:
            target = rewards[0] + gamma * values(rows_of(infos[0]["terminal_observation"])).max()
        else:
            target = rewards[0]
        delta = float(target) - float(q[rows, action].sum())
        cells = np.asarray(rows) * q.shape[1] + action
        traces[cells] = 1.0
        flat = q.reshape(-1)
        flat[...] = flat + traces * (((1.0 / len(rows)) * delta) * lr)
        traces *= decay
        if dones[0]:
            traces[:] = 0.0
    return q.reshape(model.q_table.shape)


@pytest.mark.parametrize(
    ("make_env", "hyperparameters"),
    [
        (lambda: gym.make("FrozenLake-v1", is_slippery=False), {"exploration_final_eps": 0.3}),
        (lambda: gym.make("Taxi-v4"), {"exploration_final_eps": 0.2, "learning_rate": 0.5}),
        (
            lambda: TileCoding(gym.make("MountainCar-v0"), tiles=4, n_tilings=4),
            {"exploration_final_eps": 0.1, "gamma": 1.0, "learning_rate": 0.5},
        ),
    ],
    ids=["frozen-lake", "taxi", "mountain-car-tiles"],
)
def test_q_lambda_with_exploration_equals_the_reference_loop(make_env, hyperparameters):
    hyperparameters = {"trace_lambda": 0.8, "exploration_fraction": 0.0, **hyperparameters}
    model = TabularQ(make_vec_env(make_env, n_envs=1, seed=3), seed=3, **hyperparameters).learn(2_000)
    expected = reference_q_lambda(make_env, 2_000, seed=3, **hyperparameters)
    np.testing.assert_array_equal(model.q_table, expected)


class OneStepBandit(gym.Env):
    """One state, one action, episodes of one step with rewards 1, 2, 3, 6, 1, 2, ..."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(1)
    rewards = (1.0, 2.0, 3.0, 6.0)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.count = getattr(self, "count", -1) + 1
        return 0, {}

    def step(self, action):
        return 0, self.rewards[self.count % 4], True, False, {}


@pytest.mark.parametrize("trace_lambda", [0.0, 0.5])
@pytest.mark.parametrize("power", [1.0, 0.5])
def test_per_visit_step_sizes_follow_each_entrys_visit_count(power, trace_lambda):
    step = PerVisitStepSize(1.0, power=power)
    model = TabularQ(OneStepBandit(), learning_rate=step, trace_lambda=trace_lambda, seed=0).learn(4)
    value = 0.0
    for n, reward in enumerate(OneStepBandit.rewards, start=1):
        value += (1.0 / n**power) * (reward - value)
    assert model.q_table[0, 0] == pytest.approx(value, abs=1e-15)
    if power == 1.0:
        assert model.q_table[0, 0] == pytest.approx(3.0)  # step 1/n averages the targets


def test_per_visit_step_sizes_of_an_array_are_the_scalar_ones_bit_for_bit():
    # numpy's vectorised power differs from Python's in the last bit for some of these counts.
    step = PerVisitStepSize(0.5, power=0.7, floor=0.01, offset=3)
    counts = np.arange(1, 2_002).reshape(-1, 3)
    expected = np.array([[step.at(int(count)) for count in row] for row in counts])
    np.testing.assert_array_equal(step.at_array(counts), expected)


@pytest.mark.parametrize("split", [1_000, 2_500, 4_000])
def test_per_visit_q_lambda_resumes_as_one_run(split):
    # Slippery FrozenLake, seed 1: with the old vectorised rates the split runs drifted apart.
    step = PerVisitStepSize(0.5, power=0.7, offset=3)
    # A constant epsilon: the schedule of a split run spans each call's own budget.
    kwargs = {"learning_rate": step, "trace_lambda": 0.9, "seed": 1}
    kwargs |= {"exploration_initial_eps": 0.2, "exploration_final_eps": 0.2}
    whole = TabularQ("FrozenLake-v1", **kwargs).learn(6_000)
    resumed = TabularQ("FrozenLake-v1", **kwargs).learn(split)
    resumed.learn(6_000 - split, reset_num_timesteps=False)
    np.testing.assert_array_equal(resumed.q_table, whole.q_table)


@pytest.mark.parametrize("trace_lambda", [-0.1, 1.5])
def test_trace_lambda_out_of_range(trace_lambda):
    with pytest.raises(ValueError, match="trace_lambda must lie in"):
        TabularQ(TinyChain(), trace_lambda=trace_lambda)
