"""Action masks: the valid actions' choice and bootstraps, on both paths, checked by hand; the
sources (``action_masks()``, ``info["action_mask"]``, sb3-contrib's ``ActionMasker``); bad masks."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import DoubleQ, DynaQ, ExpectedSARSA, NStepSARSA, TabularQ, TabularSARSA
from tabular_sb3.common.masks import ActionMasker, check_masks, masked_expected_values
from tabular_sb3.common.tabular.explorer import EpsilonGreedy

ALGORITHMS = [TabularQ, TabularSARSA, ExpectedSARSA, DoubleQ]
MASKS = {0: [True, False, False], 1: [True, False, True], 2: [False, False, False]}


class ChainEnv(gym.Env):
    """s0 (one valid action, 0) -> s1 with reward 1; s1 (actions 0 and 2) -> the end, reward 0.

    :param mask: ``mask(state) -> flags``, what ``action_masks()`` returns (for hostile masks)
    :param info_masks: also report ``info["action_mask"]``
    """

    def __init__(self, mask: Any = None, info_masks: bool = False) -> None:
        self.observation_space, self.action_space = spaces.Discrete(3), spaces.Discrete(3)
        self.mask = mask or (lambda state: np.array(MASKS[state]))
        self.info_masks = info_masks
        self.state = 0

    def _info(self) -> dict[str, Any]:
        return {"action_mask": np.array(MASKS[self.state], dtype=np.int8)} if self.info_masks else {}

    def action_masks(self) -> Any:
        return self.mask(self.state)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.state = 0
        return 0, self._info()

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        if not MASKS[self.state][int(action)]:
            raise AssertionError(f"invalid action {action} taken in state {self.state}")
        reward = 1.0 if self.state == 0 else 0.0
        self.state += 1
        return self.state, reward, self.state == 2, False, self._info()


def chain_model(algorithm: type, env: Any, epsilon: float = 0.0) -> Any:
    model = algorithm(env, learning_rate=0.5, gamma=0.9, seed=0, q_init=0.0)
    model.exploration_initial_eps = model.exploration_final_eps = epsilon
    model.exploration_schedule = lambda _: epsilon
    # In s1 the invalid action 1 looks best: an unmasked bootstrap would read its 5.
    model.policy.q_table[1] = [1.0, 5.0, 2.0]
    if algorithm is DoubleQ:
        model.q_table_a[1], model.q_table_b[1] = [1.0, 5.0, 2.0], [3.0, 9.0, 0.5]
        model.policy.q_table[1] = (model.q_table_a[1] + model.q_table_b[1]) / 2
    return model


def check_by_hand(model: Any, algorithm: type) -> None:
    """Q(s0, 0) after one step from 0: half the way to the masked target (lr 0.5, gamma 0.9)."""
    if algorithm is DoubleQ:
        # Table A learned (argmax of A over {0, 2} is 2, valued by B: 0.5) or B (argmax 0, by A: 1).
        learned = {round(float(model.q_table_a[0, 0]), 9), round(float(model.q_table_b[0, 0]), 9)}
        assert learned in ({0.5 * (1 + 0.9 * 0.5), 0.0}, {0.5 * (1 + 0.9 * 1.0), 0.0})
        return
    # Q-learning and SARSA (greedy a' = 2): max over {1, 2} = 2; Expected SARSA at epsilon 0.5:
    # 0.5 * 2 + 0.5 * mean(1, 2) = 1.75 (the unmasked ones would read the invalid 5).
    next_value = 1.75 if algorithm is ExpectedSARSA else 2.0
    assert model.q_table[0, 0] == pytest.approx(0.5 * (1.0 + 0.9 * next_value), abs=1e-12)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("path", ["sb3", "vector"])
def test_the_bootstrap_reads_the_next_states_valid_actions_by_hand(algorithm: type, path: str) -> None:
    epsilon = 0.5 if algorithm is ExpectedSARSA else 0.0
    if path == "sb3":
        env: Any = ChainEnv()
    else:
        env = gym.vector.SyncVectorEnv([ChainEnv])
        env.reset(seed=0)
    model = chain_model(algorithm, env, epsilon)
    model.learn(2 if algorithm is TabularSARSA else 1)
    check_by_hand(model, algorithm)


def test_a_truncated_state_bootstraps_under_its_info_mask() -> None:
    env = gym.wrappers.TimeLimit(ChainEnv(info_masks=True), max_episode_steps=1)
    model = chain_model(TabularQ, env).learn(1)
    assert model.q_table[0, 0] == pytest.approx(0.5 * (1.0 + 0.9 * 2.0))  # s1 truncated, masked max


@pytest.mark.parametrize("wrapped", [False, True])
def test_a_truncated_state_without_an_info_mask(wrapped: bool) -> None:
    # Truncated at s1 before s1 was ever acted from: the VecEnv has reset the env, so without
    # info["action_mask"] the bootstrap reads every action (the documented fallback: 1 + 0.9 * 5);
    # the package's ActionMasker reports the truncated state's mask in info (1 + 0.9 * 2).
    env: Any = gym.wrappers.TimeLimit(ChainEnv(), max_episode_steps=1)
    if wrapped:
        env = ActionMasker(env, lambda e: e.get_wrapper_attr("action_masks")())
    model = chain_model(TabularQ, env).learn(1)
    assert model.q_table[0, 0] == pytest.approx(0.5 * (1.0 + 0.9 * (2.0 if wrapped else 5.0)))


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_info_masks_give_the_same_targets(algorithm: type) -> None:
    epsilon = 0.5 if algorithm is ExpectedSARSA else 0.0
    model = chain_model(algorithm, ChainEnv(mask=lambda s: np.ones(3, bool), info_masks=True), epsilon)
    model.learn(2 if algorithm is TabularSARSA else 1, use_masking="info")
    check_by_hand(model, algorithm)


@pytest.mark.parametrize(
    ("algorithm", "kwargs"),
    [(a, {}) for a in ALGORITHMS]
    + [(TabularQ, {"trace_lambda": 0.8}), (TabularSARSA, {"trace_lambda": 0.8})],
)
@pytest.mark.parametrize("n_envs", [1, 3])
def test_all_valid_masks_learn_exactly_what_no_masks_learn(
    algorithm: type, kwargs: dict, n_envs: int
) -> None:
    def run(mask_fn: Any) -> Any:
        wrapper = None if mask_fn is None else (lambda env: ActionMasker(env, mask_fn))
        env = make_vec_env("FrozenLake-v1", n_envs=n_envs, seed=0, wrapper_class=wrapper)
        return algorithm(env, seed=0, **kwargs).learn(3_000)

    masked, plain = run(lambda env: np.ones(4, dtype=bool)), run(None)
    np.testing.assert_array_equal(masked.q_table, plain.q_table)
    np.testing.assert_array_equal(masked.policy.visits, plain.policy.visits)


def taxi_masks() -> np.ndarray:
    base = gym.make("Taxi-v4").unwrapped
    return np.array([base.action_mask(s) for s in range(500)]).astype(bool)  # type: ignore[attr-defined]


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
@pytest.mark.parametrize("use", [True, "info"])
def test_every_autoreset_mode_masks_the_vector_path(mode: str, use: Any) -> None:
    kwargs = {"autoreset_mode": gym.vector.AutoresetMode(mode)}
    envs = gym.make_vec(
        "Taxi-v4", 3, vectorization_mode="sync", vector_kwargs=kwargs, wrappers=[ActionMasker]
    )
    envs.reset(seed=0)
    model = TabularSARSA(envs, seed=0).learn(2_000, use_masking=use)
    assert model.policy.visits[~taxi_masks()].sum() == 0


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("source", ["method", "info", "vector"])
def test_no_invalid_action_is_ever_taken_on_taxi(algorithm: type, source: str) -> None:
    valid = taxi_masks()
    if source == "vector":
        env: Any = gym.make_vec("Taxi-v4", num_envs=4, vectorization_mode="sync", wrappers=[ActionMasker])
        env.reset(seed=0)
    else:
        env = make_vec_env(
            "Taxi-v4", n_envs=2, seed=0, wrapper_class=ActionMasker if source == "method" else None
        )
    model = algorithm(env, seed=0).learn(4_000, use_masking="info" if source == "info" else True)
    assert model.policy.visits[~valid].sum() == 0
    assert model.policy.visits[valid].sum() >= 4_000 - 4


def test_use_masking_false_ignores_the_masks() -> None:
    env = make_vec_env("Taxi-v4", n_envs=1, seed=0, wrapper_class=ActionMasker)
    model = TabularQ(env, seed=0).learn(2_000, use_masking=False)
    assert model.policy.visits[~taxi_masks()].sum() > 0


def test_sb3_contribs_action_masker_is_read() -> None:
    wrappers = pytest.importorskip("sb3_contrib.common.wrappers")
    valid = taxi_masks()
    env = wrappers.ActionMasker(gym.make("Taxi-v4"), lambda env: env.unwrapped.action_mask(env.unwrapped.s))
    model = TabularQ(env, seed=0).learn(3_000)
    assert model.policy.visits[~valid].sum() == 0
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True, action_masks=env.action_masks())
    assert valid[obs, int(action)]


# ------------------------------------------------------------------ the explorer and predict
def test_the_explorer_draws_uniformly_among_the_valid_actions() -> None:
    explorer = EpsilonGreedy(5, np.random.default_rng(0), [])
    values = [0.0, 9.0, 1.0, 0.0, 0.0]  # the invalid 1 is the best
    chosen = [explorer.choose_valid([0], 1.0, lambda _: values, [0, 2, 4]) for _ in range(30_000)]
    counts = np.bincount(chosen, minlength=5) / len(chosen)
    np.testing.assert_allclose(counts[[0, 2, 4]], 1 / 3, atol=0.015)  # standard error 0.003
    assert counts[1] == counts[3] == 0
    greedy = {explorer.choose_valid([0], 0.0, lambda _: values, [0, 2, 4]) for _ in range(100)}
    assert greedy == {2}


def test_predict_chooses_among_the_valid_actions() -> None:
    model = TabularQ(ChainEnv(), seed=0)
    model.policy.q_table[1] = [1.0, 5.0, 2.0]
    action, _ = model.predict(1, deterministic=True, action_masks=[True, False, True])
    assert int(action) == 2
    actions, _ = model.predict(np.array([1, 1]), deterministic=True, action_masks=[[1, 0, 1], [1, 0, 0]])
    assert actions.tolist() == [2, 0]
    model.exploration_rate = 1.0
    drawn, _ = model.predict(
        np.ones(2_000, dtype=np.int64), action_masks=np.tile([True, False, True], (2_000, 1))
    )
    assert set(drawn.tolist()) == {0, 2}


@pytest.mark.parametrize(
    ("masks", "error", "match"),
    [
        ([True, False], ValueError, r"shape \(1, 3\)"),
        ([0.5, 1.0, 0.0], TypeError, "booleans"),
        ([2, 0, 1], ValueError, "0/1"),
        (["a", "b", "c"], TypeError, "booleans"),
        ([False, False, False], ValueError, "no valid action"),
    ],
)
def test_predict_refuses_bad_masks_before_any_draw(masks: Any, error: type, match: str) -> None:
    model = TabularQ(ChainEnv(), seed=0)
    model.predict(1)  # draws a block
    pending = list(model._pending_draws)
    with pytest.raises(error, match=match):
        model.predict(1, action_masks=masks)
    assert model._pending_draws == pending


# ------------------------------------------------------------------ hostile masks in learn
@pytest.mark.parametrize(
    ("mask", "error", "match"),
    [
        (lambda s: np.ones(4, bool), ValueError, r"action_masks\(\) must have shape"),
        (lambda s: np.ones(3) * 0.5, TypeError, "booleans"),
        (lambda s: np.zeros(3, bool) if s == 1 else np.array(MASKS[s]), ValueError, "no valid action"),
        (lambda s: "yes", TypeError, "booleans"),
    ],
)
@pytest.mark.parametrize("path", ["sb3", "vector"])
def test_learn_refuses_bad_masks_and_leaves_the_table(mask: Any, error: type, match: str, path: str) -> None:
    if path == "sb3":
        env: Any = ChainEnv(mask=mask)
    else:
        env = gym.vector.SyncVectorEnv([lambda: ChainEnv(mask=mask)])
        env.reset(seed=0)
    model = TabularQ(env, seed=0)
    before = model.q_table.copy()
    with pytest.raises(error, match=match):
        model.learn(10)
    np.testing.assert_array_equal(model.q_table, before)


@pytest.mark.parametrize("path", ["sb3", "vector"])
def test_a_mask_that_changes_inside_a_waiting_transition_is_refused(path: str) -> None:
    flip = {"on": False}
    mask = lambda s: np.array([True, False, False]) if flip["on"] and s == 1 else np.array(MASKS[s])  # noqa: E731
    env: Any = ChainEnv(mask=mask)
    if path == "vector":
        env = gym.vector.SyncVectorEnv([lambda: ChainEnv(mask=mask)])
        env.reset(seed=0)
    model = TabularSARSA(env, seed=0).learn(1)  # s0 -> s1, waiting for a' at s1
    model.learn(1, reset_num_timesteps=False)  # s1 -> the end: an unchanged mask goes on
    model.learn(1, reset_num_timesteps=True)  # a new episode: s0 -> s1 again
    flip["on"] = True
    before = model.q_table.copy()
    with pytest.raises(ValueError, match="changed between learn calls, inside a transition already taken"):
        model.learn(1, reset_num_timesteps=False)
    np.testing.assert_array_equal(model.q_table, before)
    model.learn(1)  # a new episode is fine


@pytest.mark.parametrize(("value", "error"), [("yes", ValueError), (1.5, TypeError), (None, TypeError)])
def test_learn_refuses_a_bad_use_masking(value: Any, error: type) -> None:
    with pytest.raises(error, match="use_masking must be"):
        TabularQ(ChainEnv(), seed=0).learn(1, use_masking=value)


def test_info_masking_needs_the_info_key() -> None:
    with pytest.raises(ValueError, match=r"use_masking='info' needs info\['action_mask'\]"):
        TabularQ(ChainEnv(), seed=0).learn(5, use_masking="info")


def test_check_masks_and_the_masked_expectation() -> None:
    assert check_masks(np.array([1, 0, 1], dtype=np.int8), 1, 3, "m").tolist() == [[True, False, True]]
    values, masks = np.array([[1.0, 5.0, 2.0], [0.0, 0.0, 4.0]]), np.array([[1, 0, 1], [0, 0, 0]], bool)
    np.testing.assert_allclose(masked_expected_values(values, 0.5, masks), [1.75, 0.0])
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        check_masks(np.ones((3, 3), bool), 2, 3, "m")


def test_an_algorithm_that_says_its_rule_reads_no_masks_is_refused_on_a_masked_env() -> None:
    class NewAlgorithm(TabularQ):
        supports_masks = False

    model = NewAlgorithm(ChainEnv(), seed=0)
    refusal = r"NewAlgorithm does not learn under action masks yet.*use_masking=False"
    with pytest.raises(ValueError, match=refusal):
        model.learn(5)
    assert model._active_explorer is None
    assert model.q_table.sum() == 0.0
    assert model.num_timesteps == 0


def test_maskable_ppo_style_user_code_runs_as_written() -> None:
    # sb3-contrib's documented loop, with TabularQ in MaskablePPO's place.
    wrappers = pytest.importorskip("sb3_contrib.common.wrappers")
    utils = pytest.importorskip("sb3_contrib.common.maskable.utils")

    def mask_fn(env: gym.Env) -> np.ndarray:
        return env.unwrapped.action_mask(env.unwrapped.s)  # type: ignore[attr-defined]

    env = wrappers.ActionMasker(gym.make("Taxi-v4"), mask_fn)
    model = TabularQ(env, learning_rate=0.5, seed=0)
    assert utils.is_masking_supported(model.get_env())
    model.learn(20_000, use_masking=True)
    vec_env = model.get_env()
    obs = vec_env.reset()
    valid = taxi_masks()
    for _ in range(50):
        action_masks = utils.get_action_masks(vec_env)
        action, _ = model.predict(obs, action_masks=action_masks)
        assert valid[int(obs[0]), int(action[0])]
        obs, _, _, _ = vec_env.step(action)


@pytest.mark.parametrize("use_masking", [True, "info"])
@pytest.mark.parametrize("reset_num_timesteps", [True, False])
@pytest.mark.parametrize("algorithm", [DynaQ, NStepSARSA])
def test_an_algorithm_without_masks_refuses_a_masked_env_and_learns_with_masking_off(
    algorithm: type, reset_num_timesteps: bool, use_masking: bool | str
) -> None:
    # Dyna-Q's model keeps next rows, not their valid actions; n-step SARSA's windows likewise.
    model = algorithm(make_vec_env("Taxi-v4", n_envs=1, seed=0, wrapper_class=ActionMasker), seed=0)
    model.learn(100, use_masking=False)
    before = (model.q_table.copy(), model._last_obs.copy(), model._rng.bit_generator.state)
    counters = (model.num_timesteps, model._episode_num, model._n_updates)
    with pytest.raises(ValueError, match=r"does not learn under action masks yet.*use_masking=False"):
        model.learn(100, reset_num_timesteps=reset_num_timesteps, use_masking=use_masking)
    # Refused before learn changed anything: the counters, the env's episode, the table, the stream.
    assert (model.num_timesteps, model._episode_num, model._n_updates) == counters
    np.testing.assert_array_equal(model.q_table, before[0])
    np.testing.assert_array_equal(model._last_obs, before[1])
    assert model._rng.bit_generator.state == before[2]
    model.learn(100, reset_num_timesteps=False, use_masking=False)
    assert model.num_timesteps == 200
