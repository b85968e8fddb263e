"""The optimised learn loop learns exactly what a plain, textbook Q-learning loop learns."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import LinearSchedule

from tabular_sb3 import TabularQ
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.schedules import PerVisitStepSize


def reference_q_learning(env_id: str, preset: str, steps: int, seed: int, **hyperparameters) -> np.ndarray:
    """Q-learning written the obvious way: numpy rows, one draw at a time, no caches.

    It consumes the generator in the order TabularQ documents: one uniform per decision, then one
    more for a random action or for breaking a greedy tie.
    """
    model = TabularQ(env_id, preset=preset, seed=seed, **hyperparameters)  # builds the same env and spaces
    env = make_vec_env(model.env_spec.make_env, n_envs=1, seed=seed)
    q_init = model.q_init
    table = np.zeros(model.q_table.shape).reshape(-1, model.policy.n_actions)
    rng = np.random.default_rng(seed)
    if isinstance(q_init, tuple):
        table[...] = rng.uniform(q_init[0], q_init[1], size=model.q_table.shape).reshape(table.shape)
    else:
        table[...] = q_init
    schedule = LinearSchedule(
        model.exploration_initial_eps, model.exploration_final_eps, model.exploration_fraction
    )
    lr, gamma = model.learning_rate, model.gamma
    visits = np.zeros(table.shape, dtype=np.int64)
    env.seed(seed)
    obs = env.reset()
    epsilon = schedule(1.0) if model.exploration_fraction > 0 else model.exploration_final_eps
    for t in range(1, steps + 1):
        state = model.policy.obs_to_index(obs)[0][0]
        if rng.random() < epsilon:
            action = int(rng.random() * table.shape[1])
        else:
            best = np.flatnonzero(table[state] == table[state].max())
            action = int(best[0]) if len(best) == 1 else int(best[int(rng.random() * len(best))])
        obs, rewards, dones, infos = env.step(np.array([action]))
        if not dones[0]:
            target = rewards[0] + gamma * table[model.policy.obs_to_index(obs)[0][0]].max()
        elif infos[0]["TimeLimit.truncated"]:
            terminal = model.policy.obs_to_index(infos[0]["terminal_observation"])[0][0]
            target = rewards[0] + gamma * table[terminal].max()
        else:
            target = rewards[0]
        visits[state, action] += 1
        rate = lr
        if isinstance(lr, PerVisitStepSize):  # an entry's n-th update, as the docs define it
            n = int(visits[state, action])
            rate = max(lr.initial * (lr.offset / (lr.offset + n - 1)) ** lr.power, lr.floor)
        table[state, action] = table[state, action] + rate * (float(target) - table[state, action])
        if model.exploration_fraction > 0:
            epsilon = schedule(1.0 - t / steps)
    return table.reshape(model.q_table.shape)


@pytest.mark.parametrize(
    ("env_id", "preset", "hyperparameters"),
    [
        ("FrozenLake-v1", "default", {}),
        ("Taxi-v4", "default", {"q_init": (-1.0, 1.0)}),
        ("MountainCar-v0", "grid", {}),
        ("MountainCar-v0", "grid", {"exploration_initial_eps": 0.5, "exploration_fraction": 0.5}),
        ("CartPole-v1", "default", {"q_init": (0.0, 0.5)}),  # per-visit step sizes
        ("CartPole-v1", "default", {"learning_rate": 0.1}),
    ],
)
def test_learn_equals_the_reference_loop(env_id, preset, hyperparameters):
    steps = 3_000
    found = get_preset(env_id, preset)
    env = make_vec_env(found.env_spec().make_env, n_envs=1, seed=5)
    model = TabularQ(env, seed=5, **{**found.hyperparameters, **hyperparameters}).learn(steps)
    expected = reference_q_learning(env_id, preset, steps, seed=5, **hyperparameters)
    np.testing.assert_array_equal(model.q_table, expected)
