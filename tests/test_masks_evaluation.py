"""Evaluation under action masks: the masked ``evaluate_policy`` and the exact optimum
restricted to the valid actions."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import DoubleQ, TabularQ
from tabular_sb3.common.evaluation import evaluate_policy
from tabular_sb3.common.masks import ActionMasker
from tabular_sb3.common.optimum import value_iteration
from tabular_sb3.envs import MAXIMIZATION_BIAS_ID


class Recorder(gym.Wrapper):
    """Keeps (observation, action) of every step."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.taken: list[tuple[int, int]] = []
        self._obs = 0

    def reset(self, **kwargs: Any) -> Any:
        self._obs, info = self.env.reset(**kwargs)
        return self._obs, info

    def step(self, action: Any) -> Any:
        self.taken.append((int(self._obs), int(action)))
        result = self.env.step(action)
        self._obs = result[0]
        return result


def test_masked_evaluation_never_takes_an_invalid_action_where_plain_one_would() -> None:
    env = gym.make(MAXIMIZATION_BIAS_ID)
    model = TabularQ(env, seed=0)
    model.policy.q_table[0] = [0.0, 1.0] + [5.0] * 8  # the invalid actions of A look best
    returns, lengths = evaluate_policy(model, env, n_eval_episodes=4, return_episode_rewards=True)
    assert returns == [0.0] * 4
    assert lengths == [1] * 4
    with pytest.raises(ValueError, match="not valid in A"):
        evaluate_policy(model, env, n_eval_episodes=1, use_masking=False)


@pytest.mark.parametrize("source", ["method", "info"])
def test_masked_evaluation_on_taxi(source: str) -> None:
    valid = np.array([gym.make("Taxi-v4").unwrapped.action_mask(s) for s in range(500)]).astype(bool)  # type: ignore[attr-defined]
    model = DoubleQ(ActionMasker(gym.make("Taxi-v4")), seed=0).learn(3_000)
    recorder = Recorder(gym.make("Taxi-v4"))
    env = ActionMasker(recorder) if source == "method" else recorder
    use = True if source == "method" else "info"
    mean, std = evaluate_policy(model, env, n_eval_episodes=3, deterministic=False, use_masking=use)
    assert np.isfinite(mean)
    assert std >= 0
    assert recorder.taken
    assert all(valid[s, a] for s, a in recorder.taken)


def test_masked_evaluation_splits_episodes_over_a_vec_env() -> None:
    env = make_vec_env("Taxi-v4", n_envs=3, seed=0, wrapper_class=ActionMasker)
    model = TabularQ(env, seed=0).learn(3_000)
    returns, lengths = evaluate_policy(model, env, n_eval_episodes=5, return_episode_rewards=True)
    assert len(returns) == len(lengths) == 5


def test_it_agrees_with_sb3_contribs_masked_evaluation() -> None:
    contrib = pytest.importorskip("sb3_contrib.common.maskable.evaluation")
    wrappers = pytest.importorskip("sb3_contrib.common.wrappers")
    model = TabularQ(ActionMasker(gym.make("Taxi-v4")), seed=0).learn(20_000)

    def env() -> gym.Env:
        made = wrappers.ActionMasker(gym.make("Taxi-v4"), lambda e: e.unwrapped.action_mask(e.unwrapped.s))
        made.reset(seed=3)
        return made

    ours = evaluate_policy(model, env(), n_eval_episodes=5, return_episode_rewards=True)
    theirs = contrib.evaluate_policy(model, env(), n_eval_episodes=5, return_episode_rewards=True, warn=False)
    assert ours == theirs


# ------------------------------------------------------------------ the optimum
class TwoStates(gym.Env):
    """s0: action 0 ends with 1, action 1 (invalid) ends with 10, action 2 goes to s1 with 0;
    s1: action 0 ends with 4 (the others invalid)."""

    observation_space, action_space = spaces.Discrete(2), spaces.Discrete(3)
    P = {
        0: {0: [(1.0, 0, 1.0, True)], 1: [(1.0, 0, 10.0, True)], 2: [(1.0, 1, 0.0, False)]},
        1: {0: [(1.0, 0, 4.0, True)], 1: [(1.0, 0, 9.0, True)], 2: [(1.0, 0, 9.0, True)]},
    }


MASKS = np.array([[True, False, True], [True, False, False]])


def test_the_optimum_is_restricted_to_the_valid_actions() -> None:
    plain, masked = value_iteration(TwoStates(), 1.0), value_iteration(TwoStates(), 1.0, action_masks=MASKS)
    assert plain.v.tolist() == [10.0, 9.0]
    assert masked.v.tolist() == [4.0, 4.0]  # s0 -> s1 -> 4, by hand
    assert masked.optimal.tolist() == [[False, False, True], [True, False, False]]
    # The epsilon-greedy values spread epsilon over the valid actions only, by hand:
    # V(s1) = 4; V(s0) = 0.9 * 4 + 0.1 * (1 + 4) / 2 = 3.85.
    soft = value_iteration(TwoStates(), 1.0, epsilon=0.1, action_masks=MASKS)
    np.testing.assert_allclose(soft.v, [3.85, 4.0])
    np.testing.assert_allclose(soft.policy_values(np.array([2, 0])), [3.85, 4.0])
    with pytest.raises(ValueError, match=r"actions\[0\] = 1 is not a valid action of state 0"):
        masked.policy_values(np.array([1, 0]))


def test_taxis_own_masks_are_read_with_true() -> None:
    env = gym.make("Taxi-v4")
    explicit = np.array([env.unwrapped.action_mask(s) for s in range(500)])  # type: ignore[attr-defined]
    by_itself = value_iteration(env, 0.99, epsilon=0.1, action_masks=True)
    np.testing.assert_array_equal(
        by_itself.v, value_iteration(env, 0.99, epsilon=0.1, action_masks=explicit).v
    )
    assert not by_itself.optimal[~explicit.astype(bool)].any()
    with pytest.raises(TypeError, match=r"action_mask\(state\)"):
        value_iteration(gym.make("FrozenLake-v1"), 0.99, action_masks=True)
    with pytest.raises(ValueError, match=r"shape \(500, 6\)"):
        value_iteration(env, 0.99, action_masks=np.ones((500, 5), bool))


def test_a_reward_threshold_is_sb3s_check() -> None:
    env = gym.make(MAXIMIZATION_BIAS_ID)
    model = TabularQ(env, seed=0)
    model.policy.q_table[0] = [0.0, 1.0] + [5.0] * 8
    assert evaluate_policy(model, env, n_eval_episodes=2, reward_threshold=-1.0) == (0.0, 0.0)
    with pytest.raises(AssertionError, match="Mean reward below threshold"):
        evaluate_policy(model, env, n_eval_episodes=2, reward_threshold=0.5)
    with pytest.raises(ValueError, match="use_masking must be"):
        evaluate_policy(model, env, use_masking="yes")
