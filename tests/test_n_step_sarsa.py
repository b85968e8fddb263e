"""NStepSARSA (Sutton & Barto, section 7.2): n_steps=1 is TabularSARSA bit for bit; n_steps > 1
matches a plain-Python n-step SARSA written from the book's pseudocode, draws and all; the windows
resume exactly through the model file, which checks them; bad arguments are refused."""

from __future__ import annotations

import io
import itertools
import json
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import model_members, rezip
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from tabular_sb3 import NStepSARSA, TabularSARSA
from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.tabular.explorer import DRAW_BLOCK, EpsilonGreedy
from tabular_sb3.common.tabular.sb3_path import make_write


class Corridor(gym.Env):
    """States 0..size-1 in a row, from 0: action 0 left (a wall at 0), action 1 right. Each step
    costs ``-cost``; reaching the right end gives +``goal`` and terminates."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, size: int = 6, cost: float = 1.0, goal: float = 5.0) -> None:
        self.observation_space = spaces.Discrete(size)
        self.action_space = spaces.Discrete(2)
        self.size, self.cost, self.goal = size, cost, goal
        self.state = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.state = 0
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        self.state = max(0, self.state - 1) if int(action) == 0 else self.state + 1
        if self.state == self.size - 1:
            return self.state, self.goal, True, False, {}
        return self.state, -self.cost, False, False, {}


def corridor(limit: int = 9) -> gym.Env:
    return TimeLimit(Corridor(), max_episode_steps=limit)


# ------------------------------------------------------------------ the book's algorithm by hand
class Draws:
    """The explorer's stream, by hand: uniform draws in blocks; a decision takes one draw, and a
    second for a random action or a greedy tie (the package's EpsilonGreedy convention)."""

    def __init__(self, seed: int) -> None:
        self.rng, self.buffer, self.position = np.random.default_rng(seed), [], 0

    def choose(self, values: list[float], epsilon: float) -> int:
        if self.position >= len(self.buffer) - 1:
            self.buffer = self.buffer[self.position :] + self.rng.random(DRAW_BLOCK).tolist()
            self.position = 0
        first, second = self.buffer[self.position], self.buffer[self.position + 1]
        if first < epsilon:
            self.position += 2
            return int(second * len(values))
        ties = [a for a, v in enumerate(values) if v == max(values)]
        self.position += 1 if len(ties) == 1 else 2
        return ties[0] if len(ties) == 1 else ties[int(second * len(ties))]


def hand_n_step_sarsa(env: gym.Env, n: int, steps: int, alpha: float, gamma: float, eps: float, seed: int):
    """Sutton & Barto's n-step SARSA (section 7.2, the boxed pseudocode), for ``steps`` env steps.

    A time-limit truncation ends the episode like a terminal state, except that each return still
    waiting bootstraps from the epsilon-greedy expectation at the last observation. Updates not yet
    due when the budget ends stay undone (the package keeps them waiting).
    """
    q = [[0.0] * env.action_space.n for _ in range(env.observation_space.n)]
    draws, ends = Draws(seed), {"terminated": 0, "truncated": 0}
    done_steps = 0
    while done_steps < steps:
        s_list, a_list, r_list = [env.reset()[0]], [draws.choose(q[0], eps)], [0.0]
        t, big_t = 0, None
        while True:
            s, r, terminated, truncated, _ = env.step(a_list[t])
            done_steps += 1
            s_list.append(s)
            r_list.append(r)
            if terminated or truncated:
                ends["terminated" if terminated else "truncated"] += 1
                big_t = t + 1
                for tau in range(max(0, t - n + 1), big_t):
                    g = sum(gamma ** (i - tau - 1) * r_list[i] for i in range(tau + 1, big_t + 1))
                    if truncated:
                        values = q[s_list[big_t]]
                        expectation = (1 - eps) * max(values) + eps * (sum(values) / len(values))
                        g += gamma ** (big_t - tau) * expectation
                    q[s_list[tau]][a_list[tau]] += alpha * (g - q[s_list[tau]][a_list[tau]])
                break
            if done_steps == steps:
                return q, ends
            a_list.append(draws.choose(q[s], eps))
            tau = t - n + 1
            if tau >= 0:
                g = sum(gamma ** (i - tau - 1) * r_list[i] for i in range(tau + 1, tau + n + 1))
                g += gamma**n * q[s_list[tau + n]][a_list[tau + n]]
                q[s_list[tau]][a_list[tau]] += alpha * (g - q[s_list[tau]][a_list[tau]])
            t += 1
    return q, ends


def constant_model(algo: type, env: Any, **kwargs: Any) -> Any:
    hyper = dict(learning_rate=0.3, gamma=0.9, exploration_initial_eps=0.2, exploration_final_eps=0.2)
    return algo(env, **{**hyper, **kwargs})


@pytest.mark.parametrize("n", [1, 2, 3, 5, 20])
@pytest.mark.parametrize("seed", [0, 4])
def test_n_step_sarsa_matches_the_books_pseudocode_by_hand(n, seed):
    steps = 300  # many episodes, terminated and truncated, and a window left waiting at the end
    model = constant_model(NStepSARSA, corridor(), n_steps=n, seed=seed).learn(steps)
    expected, ends = hand_n_step_sarsa(corridor(), n, steps, 0.3, 0.9, 0.2, seed)
    assert min(ends.values()) >= 1  # both kinds of episode end were learned
    assert model._episode_num == sum(ends.values())
    np.testing.assert_array_equal(model.q_table, np.array(expected))


def hand_vec_n_step_sarsa(n_envs: int, n: int, steps: int, alpha: float, gamma: float, eps: float, seed: int):
    """The same rule on a VecEnv by hand, in the package's order: every env's action is chosen
    (one stream of draws, env by env), then each env's full window learns its oldest pair, then the
    envs step and each env's transition joins its own window (flushed if its episode ended)."""
    envs = [corridor() for _ in range(n_envs)]
    q = [[0.0] * 2 for _ in range(envs[0].observation_space.n)]
    draws = Draws(seed)
    states = [env.reset()[0] for env in envs]
    windows: list[list[tuple]] = [[] for _ in envs]

    def write(window: list[tuple], target: float) -> None:
        s, a = window.pop(0)[:2]
        q[s][a] += alpha * (target - q[s][a])

    for _ in range(steps // n_envs):
        actions = [draws.choose(q[s], eps) for s in states]
        for env, window in enumerate(windows):
            if len(window) == n:
                g = sum(gamma**k * window[k][2] for k in range(n))
                write(window, g + gamma**n * q[window[-1][3]][actions[env]])
        for env, window in enumerate(windows):
            s, r, terminated, truncated, _ = envs[env].step(actions[env])
            window.append((states[env], actions[env], r, s))
            while window and (terminated or truncated):
                g = sum(gamma**k * window[k][2] for k in range(len(window)))
                if truncated:
                    values = q[s]
                    g += gamma ** len(window) * ((1 - eps) * max(values) + eps * (sum(values) / len(values)))
                write(window, g)
            states[env] = envs[env].reset()[0] if terminated or truncated else s
    return q


@pytest.mark.parametrize("n", [1, 3, 6])
def test_each_env_of_a_vec_env_learns_its_own_window_by_hand(n):
    model = constant_model(NStepSARSA, DummyVecEnv([corridor] * 3), n_steps=n, seed=5).learn(600)
    expected = hand_vec_n_step_sarsa(3, n, 600, 0.3, 0.9, 0.2, 5)
    np.testing.assert_array_equal(model.q_table, np.array(expected))


# ------------------------------------------------------------------ n_steps=1 is SARSA
ONE_STEP_CASES = {
    "CliffWalking": ("CliffWalking-v1", 1, {}),
    "FrozenLake": ("FrozenLake-v1", 1, {}),
    "Taxi": ("Taxi-v4", 1, {}),
    "Blackjack-tuple": ("Blackjack-v1", 1, {}),
    "CartPole-grid": ("CartPole-v1", 1, {}),
    "MountainCar-tiles": ("MountainCar-v0", 1, {"trace_lambda": 0.0}),
    "CliffWalking-float32": ("CliffWalking-v1", 1, {"policy_kwargs": {"dtype": "float32"}}),
    "FrozenLake-3envs": ("FrozenLake-v1", 3, {}),
    "Taxi-2envs": ("Taxi-v4", 2, {}),
}


@pytest.mark.parametrize("case", list(ONE_STEP_CASES))
def test_one_step_is_sarsa_bit_for_bit(case):
    env_id, n_envs, kwargs = ONE_STEP_CASES[case]

    def env():
        return env_id if n_envs == 1 else make_vec_env(env_id, n_envs=n_envs, seed=0)

    sarsa = TabularSARSA(env(), seed=1, **kwargs).learn(4_000)
    kwargs.pop("trace_lambda", None)  # NStepSARSA drops the preset's lambda itself
    one_step = NStepSARSA(env(), seed=1, n_steps=1, **kwargs).learn(4_000)
    assert np.count_nonzero(sarsa.policy.visits) > 10
    np.testing.assert_array_equal(one_step.q_table, sarsa.q_table)
    np.testing.assert_array_equal(one_step.policy.visits, sarsa.policy.visits)
    assert one_step.q_table.dtype == sarsa.q_table.dtype


def test_one_step_is_sarsa_across_calls_and_a_reset():
    sarsa, one_step = (
        TabularSARSA("CliffWalking-v1", seed=2),
        NStepSARSA("CliffWalking-v1", seed=2, n_steps=1),
    )
    for model in (sarsa, one_step):
        model.learn(777).learn(500, reset_num_timesteps=False).learn(300)  # the last call flushes
    np.testing.assert_array_equal(one_step.q_table, sarsa.q_table)


# ------------------------------------------------------------------ the windows
def test_each_env_keeps_its_own_window_of_at_most_n():
    model = NStepSARSA(make_vec_env("CliffWalking-v1", n_envs=3, seed=0), n_steps=5, seed=0).learn(301)
    assert len(model._windows) == 3
    assert all(1 <= len(window) <= 5 for window in model._windows)
    for window in model._windows:  # consecutive transitions of one env's episode
        assert all(later[0] == earlier[3] for earlier, later in itertools.pairwise(window))


def test_a_terminal_step_flushes_the_window_without_bootstrap():
    # A 3-step corridor walked right: -1, -1, +5; with n=5 nothing is learned before the end.
    model = constant_model(
        NStepSARSA,
        Corridor(size=4),
        n_steps=5,
        seed=0,
        exploration_initial_eps=0.0,
        exploration_final_eps=0.0,
    )
    model.set_parameters({"policy": {"q_table": np.array([[0.0, 1.0]] * 4)}}, exact_match=False)
    model.learn(2)
    assert model._windows[0][-1][3] == [2]
    np.testing.assert_array_equal(model.q_table[:, 1], [1.0] * 4)
    model.learn(1, reset_num_timesteps=False)
    returns = (-1 + 0.9 * -1 + 0.9**2 * 5, -1 + 0.9 * 5, 5.0)
    np.testing.assert_array_equal(model.q_table[:3, 1], [1 + 0.3 * (g - 1) for g in returns])
    assert model._windows == [[]]


# ------------------------------------------------------------------ resume and the file
RESUME_CASES = {
    "CliffWalking-n8-2envs": ("CliffWalking-v1", 8, 2),
    "FrozenLake-n3": ("FrozenLake-v1", 3, 1),
    "MountainCar-tiles-n4": ("MountainCar-v0", 4, 1),
}


@pytest.mark.parametrize("case", list(RESUME_CASES))
def test_learn_save_load_learn_equals_one_learn(case, tmp_path):
    env_id, n, n_envs = RESUME_CASES[case]

    def model():
        env = env_id if n_envs == 1 else make_vec_env(env_id, n_envs=n_envs, seed=0)
        return NStepSARSA(env, n_steps=n, seed=3, learning_rate=0.2, exploration_fraction=0.0)

    whole = model().learn(3_000)
    first = model().learn(1_602)  # a multiple of the envs' number: one call's steps are n_envs each
    assert any(first._windows), "the first call must leave transitions waiting"
    first.save(tmp_path / "model.zip")
    loaded = NStepSARSA.load(tmp_path / "model.zip", env=first.get_env(), force_reset=False)
    assert loaded._windows == first._windows
    loaded.learn(1_398, reset_num_timesteps=False)
    np.testing.assert_array_equal(loaded.q_table, whole.q_table)
    np.testing.assert_array_equal(loaded.policy.visits, whole.policy.visits)
    assert loaded._windows == whole._windows


def test_a_resumed_run_with_decaying_schedules_equals_the_one_in_memory(tmp_path):
    in_memory = NStepSARSA("Taxi-v4", n_steps=6, seed=0).learn(2_000)
    saved = NStepSARSA("Taxi-v4", n_steps=6, seed=0).learn(2_000)
    saved.save(tmp_path / "model.zip")
    loaded = NStepSARSA.load(tmp_path / "model.zip", env=saved.get_env(), force_reset=False)
    in_memory.learn(1_500, reset_num_timesteps=False)
    loaded.learn(1_500, reset_num_timesteps=False)
    np.testing.assert_array_equal(loaded.q_table, in_memory.q_table)


def test_a_reset_env_learns_the_loaded_windows_at_once(tmp_path):
    """Their episodes will not go on: each waiting transition is learned when the next call starts."""
    NStepSARSA("CliffWalking-v1", n_steps=4, seed=0).learn(999).save(tmp_path / "model.zip")
    loaded = NStepSARSA.load(tmp_path / "model.zip", env=gym.make("CliffWalking-v1"))  # force_reset
    waiting = [(rows[0], action) for rows, action, *_ in loaded._windows[0]]
    assert len(waiting) == 4
    visits = loaded.policy.visits.copy()
    for row, action in waiting:
        visits[row, action] += 1
    loaded.learn(1)  # one step: its transition waits
    np.testing.assert_array_equal(loaded.policy.visits, visits)
    assert len(loaded._windows[0]) == 1


def test_a_model_loaded_on_more_envs_saves_its_windows_for_its_next_learn(tmp_path):
    NStepSARSA("CliffWalking-v1", n_steps=4, seed=0).learn(999).save(tmp_path / "one.zip")
    three = NStepSARSA.load(tmp_path / "one.zip", env=make_vec_env("CliffWalking-v1", n_envs=3))
    three.save(tmp_path / "three.zip")  # before it learns: the one env's window is kept
    reloaded = NStepSARSA.load(tmp_path / "three.zip", env=make_vec_env("CliffWalking-v1", n_envs=3))
    assert reloaded._windows == NStepSARSA.load(tmp_path / "one.zip")._windows
    assert len(reloaded._windows[0]) == 4
    reloaded.learn(30)  # they are flushed (their episode does not go on), then each env has its own
    assert len(reloaded._windows) == 3


def _window_edit(edit: Any) -> Any:
    def change(data: dict[str, Any]) -> None:
        edit(data["n_step_windows"][0])

    return change


FILE_DEFECTS = {
    "n_steps 0": (lambda d: d.update(n_steps=0), r"n_steps must be >= 1"),
    "n_steps a bool": (lambda d: d.update(n_steps=True), r"n_steps must be an int"),
    "no windows": (lambda d: d.pop("n_step_windows"), r"lacks the fields \['n_step_windows'\]"),
    "a window per env": (
        lambda d: d.update(n_step_windows=[]),
        r"n_step_windows must be a non-empty list of lists of transitions",
    ),
    "too long for n": (
        _window_edit(lambda w: w.extend([dict(w[-1], rows=w[-1]["next_rows"])] * 1)),
        r"n_step_windows\[0\] holds 4 transitions, more than n_steps=3",
    ),
    "row out of range": (
        _window_edit(lambda w: w[0].update(rows=[48])),
        r"n_step_windows\[0\]\[0\]\.rows\[0\] must be <= 47, got 48",
    ),
    "action out of range": (
        _window_edit(lambda w: w[1].update(action=4)),
        r"n_step_windows\[0\]\[1\]\.action must be <= 3, got 4",
    ),
    "a reward not a number": (
        _window_edit(lambda w: w[2].update(reward="-1")),
        r"n_step_windows\[0\]\[2\]\.reward must be a finite number",
    ),
    "a missing key": (_window_edit(lambda w: w[0].pop("lr")), r"n_step_windows\[0\]\[0\] must be an object"),
    "a broken chain": (
        _window_edit(lambda w: w[1].update(rows=[(w[0]["next_rows"][0] + 1) % 48])),
        r"n_step_windows\[0\]\[1\]\.rows must be the state the transition before it reached",
    ),
}


@pytest.mark.parametrize("defect", list(FILE_DEFECTS))
def test_a_damaged_window_is_refused_naming_it(defect):
    model = NStepSARSA("CliffWalking-v1", n_steps=3, seed=0).learn(500)
    assert len(model._windows[0]) == 3
    stored = model_members(model)
    data = json.loads(stored["data"])
    edit, message = FILE_DEFECTS[defect]
    edit(data)
    with pytest.raises(InvalidModelFile, match=message):
        NStepSARSA.load(rezip(stored, data))


def test_the_file_holds_n_steps_and_the_windows_as_json():
    model = NStepSARSA("CliffWalking-v1", n_steps=3, seed=0).learn(500)
    data = json.loads(model_members(model)["data"])
    assert data["n_steps"] == 3
    assert data["pending_updates"] is None  # SARSA's one-transition form is not used
    assert [len(window) for window in data["n_step_windows"]] == [3]
    assert set(data["n_step_windows"][0][0]) == {"rows", "action", "reward", "next_rows", "lr"}
    assert NStepSARSA.load(io.BytesIO(rezip(model_members(model), data).getvalue())).n_steps == 3


# ------------------------------------------------------------------ refusals
@pytest.mark.parametrize(
    ("n_steps", "error", "message"),
    [
        (0, ValueError, r"n_steps must be between 1 and 10000, got 0"),
        (-3, ValueError, r"n_steps must be between 1 and 10000, got -3"),
        (10**9, ValueError, r"n_steps must be between 1 and 10000, got 1000000000"),
        (2.0, TypeError, r"n_steps must be an int, got float"),
        (True, TypeError, r"n_steps must be an int, got bool"),
        ("4", TypeError, r"n_steps must be an int, got str"),
        (None, TypeError, r"n_steps must be an int, got NoneType"),
    ],
)
def test_bad_n_steps_are_refused(n_steps, error, message):
    with pytest.raises(error, match=message):
        NStepSARSA("FrozenLake-v1", n_steps=n_steps)


def test_n_steps_defaults_to_four():
    assert NStepSARSA("FrozenLake-v1").n_steps == 4


def test_traces_are_refused_and_the_presets_lambda_dropped():
    with pytest.raises(ValueError, match="NStepSARSA has no eligibility traces"):
        NStepSARSA("FrozenLake-v1", trace_lambda=0.9)
    assert NStepSARSA("MountainCar-v0").trace_lambda == 0.0


def test_the_vector_path_is_refused_naming_the_way_out():
    envs = gym.make_vec("FrozenLake-v1", num_envs=2)
    with pytest.raises(ValueError, match=r"NStepSARSA has no batched update rule.*make_vec_env"):
        NStepSARSA(envs)


def test_load_cannot_change_n_steps(tmp_path):
    NStepSARSA("FrozenLake-v1", n_steps=3).save(tmp_path / "model.zip")
    with pytest.raises(TypeError, match=r"load\(\) cannot change \['n_steps'\]"):
        NStepSARSA.load(tmp_path / "model.zip", n_steps=5)
    assert NStepSARSA.load(tmp_path / "model.zip").n_steps == 3


# ------------------------------------------------------------------ Figure 7.4's point
@pytest.mark.parametrize("n", [1, 2, 4, 8, 20])
def test_one_episode_strengthens_the_last_n_actions(n):
    """Sutton & Barto's Figure 7.4: after a first episode whose only reward is at its end, one-step
    SARSA has strengthened one action, n-step SARSA the last n of the path."""
    env = Corridor(size=12, cost=0.0, goal=1.0)
    model = NStepSARSA(
        env, n_steps=n, learning_rate=0.5, gamma=0.9, exploration_initial_eps=0.0, exploration_final_eps=0.0
    )
    # Right is greedy everywhere by a hair, so the path is the 11 steps right.
    model.set_parameters({"policy": {"q_table": np.array([[0.0, 1e-9]] * 12)}}, exact_match=False)
    model.learn(1_000, callback=StopTrainingOnMaxEpisodes(max_episodes=1))
    assert model.num_timesteps == 11
    strengthened = np.flatnonzero(model.q_table[:, 1] > 1e-6)
    assert strengthened.tolist() == list(range(11 - min(n, 11), 11))


# ------------------------------------------------------------------ learning
OPEN_GRID = ["SFFFFFFF"] + ["FFFFFFFF"] * 6 + ["FFFFFFFG"]  # FrozenLake without holes: 14 steps


def first_episodes_steps(n: int, seed: int, episodes: int = 20) -> int:
    env = gym.make("FrozenLake-v1", desc=OPEN_GRID, is_slippery=False, max_episode_steps=400)
    model = NStepSARSA(
        env,
        n_steps=n,
        learning_rate=0.1,
        gamma=0.95,
        exploration_initial_eps=0.1,
        exploration_final_eps=0.1,
        q_init=0.0,
        seed=seed,
    )
    model.learn(10**6, callback=StopTrainingOnMaxEpisodes(max_episodes=episodes))
    assert len(model.ep_info_buffer) == episodes
    return sum(int(info["l"]) for info in model.ep_info_buffer)


def test_more_steps_propagate_the_goal_faster():
    """Sutton & Barto's section 7.2 claim, on an open 8x8 grid whose only reward is the goal's:
    n=4 needs fewer steps over the first 20 episodes than one-step SARSA. Over seeds 0-9, 10-19
    and 20-29 the ratio of the means was 0.50, 0.49 and 0.53; the test asks for 0.75."""
    seeds = range(10)
    one_step = np.mean([first_episodes_steps(1, seed) for seed in seeds])
    four_step = np.mean([first_episodes_steps(4, seed) for seed in seeds])
    assert four_step < 0.75 * one_step


def test_no_next_action_flushes_every_window_as_a_reset_does():
    """The rule's contract (``after_actions(None)``: no action will follow) learns what waits with
    the expectation, as the start of a call that resets the env does."""

    def rule_of(model: NStepSARSA) -> Any:
        policy = model.policy
        write = make_write(model, 2, policy.q_rows, policy.visits.reshape(policy.q_rows.shape))
        return model._make_rule(EpsilonGreedy(policy.n_actions, model._rng, []), write)

    def learned() -> NStepSARSA:
        return NStepSARSA(make_vec_env("CliffWalking-v1", n_envs=2, seed=0), n_steps=5, seed=0).learn(1_000)

    ended, reset = learned(), learned()
    assert all(len(window) == 5 for window in ended._windows)
    rule_of(ended).after_actions(None, None)
    reset._continues_episode = False
    rule_of(reset).start()
    assert ended._windows == [[], []]
    assert reset._windows == [[], []]
    np.testing.assert_array_equal(ended.q_table, reset.q_table)
    assert not np.array_equal(ended.q_table, learned().q_table)
