"""The vector path: Gymnasium vector envs, the adapter's autoreset rule, batched updates, MountainCar."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import greedy_return
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
    ProgressBarCallback,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv

from tabular_sb3 import DiscretizeObservation, TabularPolicy, TabularQ
from tabular_sb3.common import kernels
from tabular_sb3.common.eval_callback import PeriodicEvalCallback
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tile_coding import TileSpace
from tabular_sb3.tabular_q import batched as vector_learn
from tabular_sb3.tabular_q import batched_rule
from tabular_sb3.tabular_q.updates import TDStats
from tabular_sb3.tabular_q.vector_adapter import VectorEnvAdapter
from tabular_sb3.tabular_q.vector_step import VectorStep
from tabular_sb3.vector import (
    MOUNTAIN_CAR_ID,
    DiscretizeVectorObservation,
    MountainCarVectorEnv,
    make_vector_env,
)

# The CartPole grid and settings of the learning test: the cart's position and velocity matter over
# 500 steps, and a step size annealed to 0.01 settles on a policy that balances (after 3M steps, 21
# seeds of 24 reach a greedy mean of 475 over 20 episodes; seed 0 reaches 500).
CARTPOLE_GRID = {"bins": (3, 3, 6, 12), "low": [-2.4, -2.0, -0.21, -2.0], "high": [2.4, 2.0, 0.21, 2.0]}
CARTPOLE_SETTINGS = {
    "gamma": 0.999,
    "learning_rate": LinearSchedule(0.5, 0.01, 1.0),
    "exploration_fraction": 0.3,
    "exploration_final_eps": 0.01,
}


def cartpole_envs(n_envs: int) -> DiscretizeVectorObservation:
    envs = gym.make_vec("CartPole-v1", num_envs=n_envs, vectorization_mode="vector_entry_point")
    return DiscretizeVectorObservation(envs, **CARTPOLE_GRID)  # type: ignore[arg-type]


class Chain(gym.Env):
    """Deterministic: obs counts the steps (from 0); every step pays 1; terminates at ``length``."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, length: int = 3, n_actions: int = 1) -> None:
        self.length = length
        self.observation_space = spaces.Discrete(8)  # one space for every length up to 7
        self.action_space = spaces.Discrete(n_actions)
        self._position = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self._position = 0
        return self._position, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        self._position += 1
        return self._position, 1.0, self._position == self.length, False, {}


def sync_chains(
    lengths: list[int], mode: AutoresetMode, max_episode_steps: int | None = None
) -> SyncVectorEnv:
    def make(length: int) -> Any:
        def thunk() -> gym.Env:
            env: gym.Env = Chain(length)
            if max_episode_steps is not None:
                env = gym.wrappers.TimeLimit(env, max_episode_steps)
            return env

        return thunk

    return SyncVectorEnv([make(length) for length in lengths], autoreset_mode=mode)


class StubBoxVectorEnv(VectorEnv):
    """A vector env with a Box observation space that returns the observations it is given."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, box: spaces.Box, num_envs: int) -> None:
        self.num_envs = num_envs
        self.single_observation_space = box
        self.single_action_space = spaces.Discrete(2)
        self.observation_space = gym.vector.utils.batch_space(box, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.next_obs: np.ndarray = np.zeros((num_envs, *box.shape), dtype=box.dtype)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        return self.next_obs, {}

    def step(self, actions: Any) -> tuple[Any, ...]:
        zeros = np.zeros(self.num_envs, dtype=np.bool_)
        return self.next_obs, np.zeros(self.num_envs, dtype=np.float32), zeros, zeros, {}


# ------------------------------------------------------------------------------ MountainCar


def gymnasium_step(position: float, velocity: float, action: int) -> tuple[np.ndarray, float, bool]:
    env = gym.make("MountainCar-v0").unwrapped
    env.reset(seed=0)
    env.state = np.array([position, velocity], dtype=np.float64)  # type: ignore[attr-defined]
    obs, reward, terminated, _, _ = env.step(action)
    return obs, float(reward), terminated


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.one_of(st.floats(-1.2, 0.6), st.sampled_from([-1.2, -1.19, 0.49, 0.5, 0.6])),
            st.one_of(st.floats(-0.07, 0.07), st.sampled_from([-0.07, -0.001, 0.0, 0.001, 0.07])),
            st.integers(0, 2),
        ),
        min_size=1,
        max_size=16,
    )
)
def test_vector_mountain_car_steps_as_gymnasium(cases):
    envs = MountainCarVectorEnv(num_envs=len(cases))
    envs.reset(seed=0)
    envs.state = np.array([[p for p, _, _ in cases], [v for _, v, _ in cases]], dtype=np.float64)
    obs, rewards, terminated, truncated, _ = envs.step(np.array([a for _, _, a in cases]))
    for i, (position, velocity, action) in enumerate(cases):
        expected_obs, expected_reward, expected_terminated = gymnasium_step(position, velocity, action)
        np.testing.assert_allclose(obs[i], expected_obs, rtol=0, atol=1e-7)  # float32 rounding
        assert rewards[i] == expected_reward
        assert bool(terminated[i]) == expected_terminated
    assert obs.dtype == np.float32
    assert not truncated.any()


def test_vector_mountain_car_trajectories_follow_gymnasium():
    # Many steps from the same injected states with the same actions: the wall, the goal and the
    # time limit all come up, and NEXT_STEP resets follow each episode end.
    rng = np.random.default_rng(0)
    n_envs = 8
    envs = MountainCarVectorEnv(num_envs=n_envs)
    envs.reset(seed=1)
    singles = [gym.make("MountainCar-v0") for _ in range(n_envs)]
    start = np.stack([rng.uniform(-1.2, 0.5, n_envs), rng.uniform(-0.07, 0.07, n_envs)])
    envs.state = start.copy()
    for i, env in enumerate(singles):
        env.reset(seed=i)
        env.unwrapped.state = start[:, i].copy()  # type: ignore[attr-defined]
    ended = np.zeros(n_envs, dtype=np.bool_)
    saw_termination = saw_truncation = False
    for _ in range(260):
        actions = rng.integers(0, 3, n_envs)
        obs, rewards, terminated, truncated, _ = envs.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:
                # The vector env's reset step: a start position, zero velocity, nothing else.
                assert -0.6 <= obs[i, 0] <= -0.4
                assert obs[i, 1] == 0.0
                assert rewards[i] == 0.0
                assert not terminated[i]
                assert not truncated[i]
                single_obs, _ = env.reset(seed=i)
                env.unwrapped.state = envs.state[:, i].copy()  # type: ignore[attr-defined]
                continue
            single_obs, reward, single_terminated, single_truncated, _ = env.step(int(actions[i]))
            np.testing.assert_allclose(obs[i], single_obs, rtol=0, atol=1e-6)
            assert (rewards[i], bool(terminated[i]), bool(truncated[i])) == (
                reward,
                single_terminated,
                single_truncated,
            )
            saw_termination |= single_terminated
            saw_truncation |= single_truncated
            # Share the exact float64 state so that a last-bit cos difference cannot build up.
            env.unwrapped.state = envs.state[:, i].copy()  # type: ignore[attr-defined]
        ended = terminated | truncated
    assert saw_termination
    assert saw_truncation


@pytest.mark.parametrize("start", [(-0.6, -0.4), (0.5, 0.55)], ids=["default", "at the goal"])
def test_a_mountain_car_reset_step_is_never_an_episode_end(start):
    # Starts at the goal (reset options) would terminate at once if the reset step were a step.
    envs = MountainCarVectorEnv(num_envs=4, max_episode_steps=3)
    envs.reset(seed=0, options={"low": start[0], "high": start[1]})
    resets = 0
    for _ in range(12):
        pending = envs.prev_done.copy()
        obs, rewards, terminated, truncated, _ = envs.step(np.full(4, 2))  # push right, to the goal
        assert not (terminated | truncated)[pending].any()
        assert (rewards[pending] == 0.0).all()
        assert (obs[pending, 1] == 0.0).all()
        assert ((start[0] <= obs[pending, 0]) & (obs[pending, 0] <= start[1])).all()
        assert (envs.steps[pending] == 0).all()
        resets += int(pending.sum())
    assert resets >= 12  # every env reset at least three times


def test_mountain_car_is_registered_with_a_vector_entry_point():
    envs = gym.make_vec(MOUNTAIN_CAR_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, MountainCarVectorEnv)
    assert envs.unwrapped.max_episode_steps == 200
    single = gym.make(MOUNTAIN_CAR_ID)
    assert type(single.unwrapped).__name__ == "MountainCarEnv"
    assert single.spec.max_episode_steps == 200
    # Gymnasium's own MountainCar-v0 is left as it was.
    assert gym.spec("MountainCar-v0").vector_entry_point is None
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions must lie in"):
        envs.step(np.array([0, 1, 3, 1]))


# ------------------------------------------------------------------- the batched discretizer


@st.composite
def grid_and_batch(draw: Any) -> tuple[dict[str, Any], np.ndarray]:
    n_dims = draw(st.integers(1, 4))
    bins = draw(st.lists(st.integers(1, 7), min_size=n_dims, max_size=n_dims))
    low = draw(st.lists(st.floats(-10, 0, width=32), min_size=n_dims, max_size=n_dims))
    width = draw(st.lists(st.floats(0.5, 10, width=32), min_size=n_dims, max_size=n_dims))
    high = [lo + w for lo, w in zip(low, width, strict=True)]
    n_envs = draw(st.integers(1, 9))
    value = st.one_of(
        st.floats(-12, 12, width=32),
        st.sampled_from([math.inf, -math.inf]),
        st.sampled_from(low + high),  # on the bounds exactly
    )
    rows = draw(st.lists(st.lists(value, min_size=n_dims, max_size=n_dims), min_size=n_envs, max_size=n_envs))
    return {"bins": bins, "low": low, "high": high}, np.array(rows, dtype=np.float32)


@settings(max_examples=60, deadline=None)
@given(grid_and_batch(), st.booleans(), st.booleans())
def test_batched_discretizer_agrees_with_the_single_one(case, multidiscrete, fortran):
    grid, batch = case
    n_dims = batch.shape[1]
    box = spaces.Box(-np.inf, np.inf, shape=(n_dims,), dtype=np.float32)
    vector = DiscretizeVectorObservation(
        StubBoxVectorEnv(box, len(batch)), multidiscrete=multidiscrete, **grid
    )
    single = DiscretizeObservation(
        gym.make("CartPole-v1") if n_dims == 4 else _BoxEnv(box), multidiscrete=multidiscrete, **grid
    )
    assert vector.single_observation_space == single.observation_space
    assert vector.config() == single.config()
    vector.env.next_obs = np.asfortranarray(batch) if fortran else batch  # type: ignore[attr-defined]
    obs, *_ = vector.step(np.zeros(len(batch), dtype=np.int64))
    expected = [single.observation(row) for row in batch]
    np.testing.assert_array_equal(obs, np.array(expected, dtype=np.int64))
    np.testing.assert_array_equal(vector.clip_counts, single.clip_counts)


class _BoxEnv(gym.Env):
    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, box: spaces.Box) -> None:
        self.observation_space = box
        self.action_space = spaces.Discrete(2)


def test_batched_discretizer_discretizes_same_step_final_observations():
    box = gym.make("MountainCar-v0").observation_space
    envs = SyncVectorEnv(
        [lambda: gym.make("MountainCar-v0", max_episode_steps=3)] * 2, autoreset_mode="SameStep"
    )
    envs = DiscretizeVectorObservation(envs, bins=(10, 10))
    single = DiscretizeObservation(gym.make("MountainCar-v0"), bins=(10, 10))
    envs.reset(seed=0)
    for _ in range(3):
        obs, _, _, truncated, infos = envs.step(np.array([1, 1]))
    assert truncated.all()
    assert "final_obs" in infos
    assert all(isinstance(value, int) for value in infos["final_obs"])
    assert all(0 <= value < 100 for value in obs)
    assert box.shape == (2,)
    assert single.observation_space == envs.single_observation_space


def test_vector_env_with_a_box_space_must_be_discretized():
    envs = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(TypeError, match="DiscretizeVectorObservation"):
        TabularQ(envs)
    with pytest.raises(TypeError, match=r"gymnasium\.vector\.VectorEnv"):
        DiscretizeVectorObservation(gym.make("CartPole-v1"), bins=3)  # type: ignore[arg-type]


# -------------------------------------------------------------------------- autoreset modes


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_adapter_reports_each_episode_once(mode):
    # Envs of lengths 2 and 3 fall out of step, so resets and transitions mix in one batch.
    adapter = VectorEnvAdapter(sync_chains([2, 3], mode))
    assert adapter.autoreset_mode is mode
    obs = adapter.reset()
    assert obs.tolist() == [0, 0]
    transitions = {0: [], 1: []}
    episodes: dict[int, list[dict]] = {0: [], 1: []}
    last = obs
    n_real = 0
    for _ in range(13):
        step = adapter.step_batch(np.zeros(2, dtype=np.int64))
        n_real += step.n_real
        infos = step.infos(2)
        for i in range(2):
            real = step.real is None or bool(step.real[i])
            assert ("autoreset_step" in infos[i]) == (not real)
            if not real:
                # NEXT_STEP's reset step: the first observation, no reward, no end.
                assert mode is AutoresetMode.NEXT_STEP
                assert step.obs[i] == 0
                assert step.rewards[i] == 0.0
                assert not step.dones[i]
            else:
                reached = infos[i]["terminal_observation"] if step.dones[i] else step.obs[i]
                transitions[i].append((int(last[i]), int(reached), bool(step.dones[i])))
            if step.dones[i]:
                episodes[i].append(infos[i]["episode"])
                assert infos[i]["TimeLimit.truncated"] is False
                if mode is AutoresetMode.NEXT_STEP:  # the last observation; the reset comes next step
                    assert step.obs[i] == infos[i]["terminal_observation"] == [2, 3][i]
                else:  # SB3's rule: the next episode's first observation at once
                    assert step.obs[i] == 0
                    assert infos[i]["terminal_observation"] == [2, 3][i]
        last = step.obs
    # Every real transition moves one step along the chain; none goes from an end to a start.
    for i, length in enumerate([2, 3]):
        assert all(reached == start + 1 for start, reached, _ in transitions[i])
        assert [end for _, _, end in transitions[i]] == [
            (k % length) == length - 1 for k in range(len(transitions[i]))
        ]
        assert [episode["l"] for episode in episodes[i]] == [length] * len(episodes[i])
        assert [episode["r"] for episode in episodes[i]] == [float(length)] * len(episodes[i])
    assert n_real == len(transitions[0]) + len(transitions[1])
    assert (n_real < 26) == (mode is AutoresetMode.NEXT_STEP)


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("max_episode_steps", [None, 2])
def test_every_autoreset_mode_learns_what_one_env_learns(mode, max_episode_steps):
    # Identical, synchronized envs with one action: every batch holds n_envs copies of one
    # transition, so the vector path must learn exactly what one env learns from the same
    # transitions. A NEXT_STEP reset step learned as a transition (end -> start, reward 0), or a
    # truncation not bootstrapped from the last observation, would change the table.
    n_envs, steps_per_env = 4, 40
    settings_ = {
        "learning_rate": 0.5,
        "gamma": 0.9,
        "exploration_initial_eps": 0.0,
        "exploration_final_eps": 0.0,
    }
    vector = TabularQ(sync_chains([3] * n_envs, mode, max_episode_steps), seed=0, **settings_)
    vector.learn(n_envs * steps_per_env)
    assert vector.num_timesteps == n_envs * steps_per_env
    one = TabularQ(
        DummyVecEnv([lambda: gym.wrappers.TimeLimit(Chain(3), max_episode_steps or 100)]), seed=0, **settings_
    )
    one.learn(steps_per_env)
    np.testing.assert_allclose(vector.q_table, one.q_table, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(vector.policy.visits, one.policy.visits * n_envs)
    assert vector._episode_num == one._episode_num * n_envs


# ---------------------------------------------------------------------------- exploration

PATHS = [False, *([True] if kernels.AVAILABLE else [])]


@pytest.mark.parametrize("compiled", PATHS, ids=lambda compiled: "compiled" if compiled else "numpy")
@pytest.mark.parametrize("n_actions", [2, 3])
def test_batched_epsilon_greedy_takes_each_action_with_its_probability(compiled, n_actions):
    # Row 0 has one best action (the last), row 1 ties on all of them.
    q_rows = np.zeros((2, n_actions))
    q_rows[0, -1] = 1.0
    epsilon, n_envs, repeats = 0.3, 1_000, 100
    explorer = batched_rule.BatchedEpsilonGreedy(q_rows, np.random.default_rng(0), n_envs, compiled=compiled)
    rows = np.repeat([0, 1], n_envs // 2)
    counts = np.zeros((2, n_actions))
    for _ in range(repeats):
        actions, cells = explorer.select_cells(rows, epsilon)
        np.testing.assert_array_equal(cells, rows * n_actions + actions)
        np.add.at(counts, (rows, actions), 1)
    frequencies = counts / counts.sum(axis=1, keepdims=True)
    greedy_row = np.full(n_actions, epsilon / n_actions)
    greedy_row[-1] += 1 - epsilon
    # 50,000 draws per row: a standard error of at most 0.0023 on each frequency.
    np.testing.assert_allclose(frequencies, [greedy_row, np.full(n_actions, 1 / n_actions)], atol=0.01)


# ---------------------------------------------------------------------------- duplicates


def test_duplicates_move_by_the_mean_of_their_td_errors():
    policy = TabularPolicy(spaces.Discrete(3), spaces.Discrete(2))
    policy.q_table[:] = [[1.0, 0.0], [0.0, 4.0], [2.0, 2.0]]
    stats = TDStats()
    learner = batched_rule.BatchedQLearning(policy, gamma=0.5, stats=stats, n_envs=5)
    before = policy.q_table.copy()
    # Three envs take (0, 1), two take (1, 0); every TD error comes from the table before the batch.
    cells = np.array([1, 1, 2, 1, 2])
    rewards = np.array([1.0, 2.0, 0.0, 6.0, -1.0], dtype=np.float32)
    next_rows = np.array([1, 2, 0, 0, 1])
    terminated = np.array([False, False, False, True, False])
    learner.update(cells, rewards, next_rows, terminated, lr=0.1)
    deltas_01 = [1 + 0.5 * 4 - 0, 2 + 0.5 * 2 - 0, 6 - 0]
    deltas_10 = [0 + 0.5 * 1 - 0, -1 + 0.5 * 4 - 0]
    expected = before.copy()
    expected[0, 1] += 0.1 * np.mean(deltas_01)
    expected[1, 0] += 0.1 * np.mean(deltas_10)
    np.testing.assert_allclose(policy.q_table, expected, rtol=1e-15)
    assert policy.visits.tolist() == [[0, 3], [2, 0], [0, 0]]
    learner.flush_losses()
    huber = [0.5 * d * d if abs(d) < 1 else abs(d) - 0.5 for d in deltas_01 + deltas_10]
    assert stats.count == 5
    assert stats.loss_sum == pytest.approx(sum(huber))


class SameStateVectorEnv(VectorEnv):
    """Every env sits in state 0 with one action; at step k env i is paid ``i + k * num_envs``, and
    its episode ends at once."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self.single_observation_space = spaces.Discrete(1)
        self.single_action_space = spaces.Discrete(1)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.calls = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        return np.zeros(self.num_envs, dtype=np.int64), {}

    def step(self, actions: Any) -> tuple[Any, ...]:
        n = self.num_envs
        done = np.ones(n, dtype=np.bool_)
        final = np.empty(n, dtype=object)
        final[:] = [0] * n
        infos = {"final_obs": final, "_final_obs": done}
        rewards = np.arange(n, dtype=np.float32) + self.calls * n
        self.calls += 1
        return np.zeros(n, dtype=np.int64), rewards, done, ~done, infos


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_duplicates_on_a_tiny_env_do_not_multiply_the_step_size(monkeypatch, dense, dtype):
    if not dense:
        monkeypatch.setattr(batched_rule, "_DENSE_CELLS", 0)
    n_envs, lr = 8, 0.5
    model = TabularQ(SameStateVectorEnv(n_envs), learning_rate=lr, policy_kwargs={"dtype": dtype}, seed=0)
    model.learn(n_envs)  # one batch: all 8 envs take the one (state, action), and end there
    assert model.q_table[0, 0] == pytest.approx(lr * 3.5)  # the mean reward; a scatter-add: lr * 28
    model.learn(n_envs, reset_num_timesteps=False)  # rewards 8..15, mean 11.5
    assert model.q_table[0, 0] == pytest.approx(lr * 3.5 + lr * (11.5 - lr * 3.5))
    assert model.policy.visits[0, 0] == 2 * n_envs


def test_per_visit_step_size_uses_the_next_visit_of_each_entry():
    model = TabularQ(SameStateVectorEnv(4), learning_rate=PerVisitStepSize(1.0, power=1.0), seed=0)
    model.learn(4)
    assert model.q_table[0, 0] == pytest.approx(1.5)  # at(0 + 1) = 1: the mean of 0, 1, 2, 3
    model.learn(4, reset_num_timesteps=False)
    assert model.q_table[0, 0] == pytest.approx(1.5 + (5.5 - 1.5) / 5)  # at(4 + 1) = 1/5


def test_non_finite_update_is_refused_and_leaves_the_table():
    policy = TabularPolicy(spaces.Discrete(2), spaces.Discrete(2))
    learner = batched_rule.BatchedQLearning(policy, gamma=0.9, stats=TDStats(), n_envs=2)
    with pytest.raises(ValueError, match="non-finite TD update"):
        learner.update(np.array([0, 3]), np.array([1.0, np.inf]), np.array([1, 1]), np.zeros(2, bool), lr=0.1)
    assert not policy.q_table.any()
    assert not policy.visits.any()


# ----------------------------------------------------------------------------- unsupported


def test_traces_and_tile_coding_are_refused_on_the_vector_path():
    with pytest.raises(ValueError, match=r"trace_lambda=0.5 .*not supported on the vector path"):
        TabularQ(cartpole_envs(2), trace_lambda=0.5)

    class TiledVectorEnv(SameStateVectorEnv):
        def __init__(self) -> None:
            super().__init__(2)
            self.single_observation_space = TileSpace(n_tilings=2, tiles_per_tiling=3)

    with pytest.raises(ValueError, match=r"tile coding .* not supported on the vector path"):
        TabularQ(TiledVectorEnv())


# ------------------------------------------------------------------------- callbacks, logs


class Recorder(BaseCallback):
    def __init__(self, stop_at: int | None = None) -> None:
        super().__init__()
        self.events: list[str] = []
        self.tables: list[np.ndarray] = []
        self.stop_at = stop_at
        self.seen_keys: set[str] = set()
        self.episode_infos: list[dict] = []

    def _on_training_start(self) -> None:
        self.events.append("training_start")
        assert "total_timesteps" in self.locals

    def _on_rollout_start(self) -> None:
        self.events.append("rollout_start")

    def _on_step(self) -> bool:
        self.events.append("step")
        self.tables.append(self.model.q_table.copy())
        self.seen_keys |= set(self.locals)
        infos, dones = self.locals["infos"], self.locals["dones"]
        assert isinstance(infos, list)
        assert len(infos) == self.training_env.num_envs
        self.episode_infos += [info for info, done in zip(infos, dones, strict=True) if done]
        return self.stop_at is None or self.n_calls < self.stop_at

    def _on_rollout_end(self) -> None:
        self.events.append("rollout_end")

    def _on_training_end(self) -> None:
        self.events.append("training_end")


def test_callbacks_follow_sb3_and_see_the_exact_table():
    settings_ = {"seed": 3, "exploration_fraction": 0.5}
    recorder = Recorder()
    model = TabularQ(cartpole_envs(8), **settings_).learn(4_000, callback=recorder)
    events = recorder.events
    assert events[0] == "training_start"
    assert events[1] == "rollout_start"
    assert events[-1] == "training_end"
    assert events[-2] == "rollout_end"
    assert events.count("rollout_start") == events.count("rollout_end")
    assert recorder.n_calls == events.count("step") == len(recorder.tables)
    assert {"self", "actions", "new_obs", "rewards", "dones", "infos", "real"} <= recorder.seen_keys
    assert recorder.episode_infos, "CartPole episodes end within 4,000 steps"
    for info in recorder.episode_infos:
        assert set(info["episode"]) == {"r", "l", "t"}
        assert info["episode"]["l"] == info["episode"]["r"]
        assert {"terminal_observation", "TimeLimit.truncated"} <= set(info)
    assert model._episode_num == len(recorder.episode_infos)
    assert list(model.ep_info_buffer or ())[-1] == recorder.episode_infos[-1]["episode"]
    # The table inside on_step at call k is the table of a run that stops at call k (before
    # learning that step): exactly what the previous k - 1 batches wrote.
    for stop_at in (1, 5, len(recorder.tables) // 2):
        stopped = TabularQ(cartpole_envs(8), **settings_).learn(4_000, callback=Recorder(stop_at=stop_at))
        np.testing.assert_array_equal(recorder.tables[stop_at - 1], stopped.q_table)


def test_default_callback_and_callback_list_learn_the_same_table():
    first = TabularQ(cartpole_envs(16), seed=1).learn(20_000)
    second = TabularQ(cartpole_envs(16), seed=1).learn(20_000, callback=CallbackList([Recorder()]))
    np.testing.assert_array_equal(first.q_table, second.q_table)
    assert first.num_timesteps == second.num_timesteps
    assert first._episode_num == second._episode_num


class DonesCounter(StopTrainingOnMaxEpisodes):
    """SB3's episode cap, as a subclass: it may read any local, so it gets SB3's infos too."""


class DeclaredNoInfos(BaseCallback):
    """A callback of one's own that declares it reads no infos (it counts the dones)."""

    reads_infos = False

    def __init__(self) -> None:
        super().__init__()
        self.dones = 0

    def _on_step(self) -> bool:
        self.dones += int(self.locals["dones"].sum())
        return True


class PeriodicEvalSubclass(PeriodicEvalCallback):
    """A subclass of a callback that declares no infos, declaring nothing itself."""


@pytest.mark.parametrize(
    ("make_callback", "expected"),
    [
        (lambda: None, False),
        (lambda: [ProgressBarCallback()], False),
        (lambda: [CheckpointCallback(10**9, "unused"), StopTrainingOnMaxEpisodes(10**9)], False),
        (lambda: EvalCallback(gym.make("CartPole-v1"), eval_freq=10**9), False),
        (lambda: PeriodicEvalCallback("CartPole-v1", eval_freq=10**9), False),
        (lambda: EvalCallback(gym.make("CartPole-v1"), callback_on_new_best=Recorder()), True),
        (lambda: [CheckpointCallback(10**9, "unused"), Recorder()], True),
        (lambda: DonesCounter(10**9), True),
        (lambda: lambda locals_, globals_: True, True),
        (lambda: DeclaredNoInfos(), False),
        (lambda: [DeclaredNoInfos(), StopTrainingOnMaxEpisodes(10**9)], False),
        (lambda: PeriodicEvalSubclass("CartPole-v1", eval_freq=10**9), True),
    ],
    ids=[
        "default",
        "progress bar",
        "sb3 list",
        "eval",
        "periodic eval",
        "eval child",
        "own",
        "subclass",
        "function",
        "declared",
        "declared in a list",
        "undeclared subclass",
    ],
)
def test_sb3_info_dicts_are_built_for_callbacks_that_may_read_them(make_callback, expected, monkeypatch):
    model = TabularQ(cartpole_envs(8), seed=0)
    assert vector_learn.reads_infos(model._init_callback(make_callback())) is expected
    built = []
    infos = VectorStep.infos
    monkeypatch.setattr(VectorStep, "infos", lambda step, n: built.append(n) or infos(step, n))
    updated = []
    update_locals = BaseCallback.update_locals
    monkeypatch.setattr(
        BaseCallback, "update_locals", lambda cb, step: updated.append(1) or update_locals(cb, step)
    )
    model.learn(2_000, callback=make_callback())
    assert bool(built) is expected
    assert len(updated) >= 2_000 // 8  # SB3's protocol: update_locals before every on_step
    assert model._episode_num == len(model.ep_info_buffer or ()) > 0  # episodes are counted in every case


def test_sb3_callbacks_see_the_dones_without_the_info_dicts():
    cap = StopTrainingOnMaxEpisodes(max_episodes=5)  # SB3 caps 5 episodes per env: 40 in all
    model = TabularQ(cartpole_envs(8), seed=0).learn(100_000, callback=cap)
    assert 40 <= cap.n_episodes < 40 + 8  # it stopped at the step where the 40th episode ended
    assert model.num_timesteps < 100_000
    assert "dones" in cap.locals
    assert "infos" not in cap.locals


def test_progress_bar_counts_timesteps(monkeypatch):
    # SB3's bar adds n_envs per step; NEXT_STEP reset steps are no timesteps, so it would run ahead.
    shown = []
    close = vector_learn.TimestepProgressBar._on_training_end

    def record_then_close(self: Any) -> None:
        shown.append(self.pbar.n)
        close(self)

    monkeypatch.setattr(vector_learn.TimestepProgressBar, "_on_training_end", record_then_close)
    model = TabularQ(cartpole_envs(8), seed=0)
    model.learn(2_000, progress_bar=True, callback=Recorder())
    assert shown == [model.num_timesteps]
    assert model.num_timesteps >= 2_000


def test_logs_dump_on_a_timestep_cadence(tmp_path, monkeypatch):
    monkeypatch.setattr(vector_learn, "LOG_EVERY_VECTOR_STEPS", 100)  # 1,000 in the package
    n_envs, log_interval = 2, 2
    model = TabularQ(cartpole_envs(n_envs), seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(900, log_interval=log_interval)
    lines = (tmp_path / "progress.csv").read_text().splitlines()
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
    every = log_interval * vector_learn.LOG_EVERY_VECTOR_STEPS * n_envs  # 400 timesteps
    steps = [int(row[header.index("time/total_timesteps")]) for row in rows]
    # The first step at or past each multiple (a step adds up to n_envs), then once at the end.
    assert [step // every for step in steps[:-1]] == [1, 2]
    assert steps[-1] == model.num_timesteps
    assert all(step % every < n_envs for step in steps[:-1])
    for key in (
        "rollout/ep_rew_mean",
        "rollout/ep_len_mean",
        "rollout/exploration_rate",
        "time/fps",
        "time/episodes",
        "train/learning_rate",
        "train/loss",
        "train/n_updates",
        "tabular/visited_fraction",
    ):
        assert key in header, key
    assert int(rows[-1][header.index("train/n_updates")]) == model.num_timesteps


def test_vector_path_is_seeded_by_the_model_alone():
    first = TabularQ(cartpole_envs(16), seed=5)
    np.random.seed(123)  # SB3 seeds numpy's global generator, but learning must not draw from it
    state = np.random.get_state()[1].copy()  # type: ignore[index]
    first.learn(10_000)
    np.testing.assert_array_equal(np.random.get_state()[1], state)  # type: ignore[index]
    second = TabularQ(cartpole_envs(16), seed=5).learn(10_000)
    np.testing.assert_array_equal(first.q_table, second.q_table)
    other = TabularQ(cartpole_envs(16), seed=6).learn(10_000)
    assert not np.array_equal(first.q_table, other.q_table)


# ------------------------------------------------------------ learning, evaluation, save/load


@pytest.mark.filterwarnings("ignore:Training and eval env are not of the same type")
def test_cartpole_on_the_vector_path_balances_for_500_steps(tmp_path):
    # Evaluated as SB3 expects: on plain gym.make("CartPole-v1") envs with the same grid, during
    # training (EvalCallback, PeriodicEvalCallback) and after it.
    plain = DiscretizeObservation(gym.make("CartPole-v1"), **CARTPOLE_GRID)  # type: ignore[arg-type]
    evaluation = PeriodicEvalCallback("CartPole-v1", eval_freq=1_000_000, n_eval_episodes=5, verbose=0)
    sb3_evaluation = EvalCallback(
        DiscretizeObservation(gym.make("CartPole-v1"), **CARTPOLE_GRID),  # type: ignore[arg-type]
        eval_freq=2_000,  # calls of on_step, i.e. vector steps
        n_eval_episodes=2,
        log_path=str(tmp_path),
        warn=False,
        verbose=0,
    )
    model = TabularQ(cartpole_envs(256), seed=0, **CARTPOLE_SETTINGS)
    model.learn(3_000_000, callback=[evaluation, sb3_evaluation])
    # A vector step adds up to 256 timesteps: each evaluation runs at the first step past its due time.
    assert [record["timestep"] // 1_000_000 for record in evaluation.history] == [1, 2, 3]
    assert len(sb3_evaluation.evaluations_timesteps) == model.num_timesteps // (2_000 * 256)
    assert greedy_return(model, lambda: plain, episodes=20) >= 475

    model.save(tmp_path / "cartpole")
    loaded = TabularQ.load(tmp_path / "cartpole")
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    assert loaded.discretizer == model.discretizer
    assert greedy_return(loaded, lambda: plain, episodes=3) == greedy_return(model, lambda: plain, episodes=3)
    # Training continues on a new vector env with the same grid.
    resumed = TabularQ.load(tmp_path / "cartpole", env=cartpole_envs(16), seed=1)
    resumed.learn(5_000)
    assert isinstance(resumed.get_env(), VectorEnvAdapter)
    assert resumed.num_timesteps >= 5_000


def test_make_vector_env_uses_the_presets_grid():
    envs = make_vector_env("CartPole-v1", num_envs=4)
    assert isinstance(envs, DiscretizeVectorObservation)
    preset_env = TabularQ("CartPole-v1").get_env()
    assert envs.discretizer == preset_env.get_attr("discretizer")[0]  # type: ignore[union-attr]
    model = TabularQ(make_vector_env("MountainCar-v0", num_envs=4), seed=0).learn(2_000)
    assert model.q_table.shape == (100, 3)
    with pytest.raises(ValueError, match="reward shaping"):
        make_vector_env("CartPole-v0", 2, preset="lab")


def test_adapter_answers_sb3_queries():
    adapter = VectorEnvAdapter(cartpole_envs(3))
    assert adapter.get_attr("discretizer")[0] is adapter.venv.discretizer  # type: ignore[attr-defined]
    assert adapter.has_attr("clip_counts")
    assert not adapter.has_attr("no_such_attribute")
    assert adapter.env_is_wrapped(DiscretizeVectorObservation) == [True] * 3
    synced = VectorEnvAdapter(sync_chains([2, 2], AutoresetMode.NEXT_STEP))
    assert synced.env_is_wrapped(gym.wrappers.TimeLimit) == [False, False]
    assert adapter.seed(7) == [7, 8, 9]
    first = adapter.reset()
    adapter.seed(7)
    np.testing.assert_array_equal(adapter.reset(), first)
    obs, rewards, _dones, infos = adapter.step(np.array([0, 1, 0]))
    assert obs.shape == (3,)
    assert rewards.dtype == np.float32
    assert len(infos) == 3


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("multidiscrete", [False, True])
def test_discretized_sync_envs_learn_in_every_mode(mode, multidiscrete):
    def sync_cars() -> DiscretizeVectorObservation:
        envs = SyncVectorEnv(
            [lambda: gym.make("MountainCar-v0", max_episode_steps=50)] * 4, autoreset_mode=mode
        )
        return DiscretizeVectorObservation(envs, (6, 6), multidiscrete=multidiscrete)

    model = TabularQ(sync_cars(), seed=0).learn(1_000)
    assert model.num_timesteps >= 1_000
    # 50-step episodes: every env ended 5 episodes within 1,000 transitions (not 4, as it would if
    # NEXT_STEP reset steps were counted as transitions).
    assert model._episode_num == 4 * (model.num_timesteps // 4 // 50)
    assert model.policy.visits.sum() == model.num_timesteps
    assert model.q_table.shape == ((6, 6, 3) if multidiscrete else (36, 3))
    model.set_env(sync_cars())  # a Gymnasium vector env is accepted here too
    model.learn(200, reset_num_timesteps=False)
    assert model.num_timesteps >= 1_200
