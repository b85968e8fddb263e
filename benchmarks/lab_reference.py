"""The course lab's own Q-learning loops, copied by hand onto Gymnasium, as a reference for the examples.

``examples/mountain_car_lab.py`` and ``examples/cartpole_lab.py`` run the lab with ``TabularQ``;
this script runs the lab's printed loops themselves (numpy tables, ``np.digitize``, the lab's
epsilon bookkeeping), so the two can be compared seed for seed. Only the API changes: Gymnasium's
``reset`` and ``step`` return ``(obs, info)`` and five values, and ``done`` is
``terminated or truncated``. Random draws come from ``np.random.default_rng(seed)``.

- ``mountaincar``: the lab's ``QLearning(env, Q, 0.2, 0.9, 0.8, 2000)`` with Q ~ U(-1, 1), then 100
  greedy episodes. ``--goal-step`` replaces the lab's ``Q[s, a] = reward`` at the goal by a step of
  the learning rate towards it, as ``TabularQ`` does.
- ``cartpole``: the lab's CartPole loop (lr 0.1, gamma 0.95, 50,000 episodes, 100 test runs every
  5000 episodes, Q ~ U(-2, 0) as the ``lab`` preset), as printed with ``--as-written`` and with the
  bugs fixed otherwise (see ``examples/cartpole_lab.py``).

Run: ``python benchmarks/lab_reference.py mountaincar --seeds 0 1 2`` or
``python benchmarks/lab_reference.py cartpole --as-written``. Pure Python: about 10 s per
MountainCar seed, and 2 to 6 minutes per CartPole run.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np


def mountain_car(seed: int, episodes: int = 2000, goal_step: bool = False) -> tuple[list[float], np.ndarray]:
    """The lab's MountainCar loop; returns the 100-episode averages and 100 greedy returns."""
    rng = np.random.default_rng(seed)
    env = gym.make("MountainCar-v0")
    low = env.observation_space.low  # type: ignore[attr-defined]
    high = env.observation_space.high  # type: ignore[attr-defined]

    def discretize_state(state: np.ndarray) -> np.ndarray:
        return np.round((state - low) * np.array([10, 100]), 0).astype(int)

    num_states = np.round((high - low) * np.array([10, 100]), 0).astype(int) + 1
    q = rng.uniform(low=-1, high=1, size=(num_states[0], num_states[1], 3))
    learning, discount, epsilon = 0.2, 0.9, 0.8
    epsilon_d = epsilon / episodes
    reward_list: list[float] = []
    ave_reward_list: list[float] = []
    for i in range(episodes):
        state, _ = env.reset(seed=seed if i == 0 else None)
        state_adj = discretize_state(state)
        done, tot_reward = False, 0.0
        while not done:
            if rng.random() < 1 - epsilon:
                action = int(np.argmax(q[state_adj[0], state_adj[1]]))
            else:
                action = int(rng.integers(0, 3))
            state2, reward, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            state2_adj = discretize_state(state2)
            cell = (state_adj[0], state_adj[1], action)
            if done and state2[0] >= 0.5:
                q[cell] = q[cell] + learning * (reward - q[cell]) if goal_step else reward
            else:
                q[cell] += learning * (reward + discount * np.max(q[state2_adj[0], state2_adj[1]]) - q[cell])
            tot_reward += float(reward)
            state_adj = state2_adj
        if epsilon > 0:
            epsilon -= epsilon_d
        reward_list.append(tot_reward)
        if (i + 1) % 100 == 0:
            ave_reward_list.append(float(np.mean(reward_list)))
            reward_list = []
    returns = []
    for k in range(100):
        state, _ = env.reset(seed=10_000 + k)
        done, total = False, 0.0
        while not done:
            state_adj = discretize_state(state)
            state, reward, terminated, truncated, _ = env.step(int(np.argmax(q[state_adj[0], state_adj[1]])))
            done = terminated or truncated
            total += float(reward)
        returns.append(total)
    return ave_reward_list, np.array(returns)


def cartpole(seed: int, as_written: bool, episodes: int = 50_000) -> list[tuple[int, int, float]]:
    """The lab's CartPole loop; returns (episode, successful runs, average steps) of each test."""
    rng = np.random.default_rng(seed)
    env, test_env = gym.make("CartPole-v0"), gym.make("CartPole-v0")
    bins = [np.linspace(-b, b, 20) for b in (4.8, 4.0, 0.418, 4.0)]

    def discretize_state(state: np.ndarray) -> tuple[int, ...]:
        index = [int(np.digitize(state[i], bins[i]) - 1) for i in range(4)]  # -1 will turn bin into index
        return tuple(index) if as_written else tuple(max(k, 0) for k in index)

    q_table = rng.uniform(-2, 0, size=(20, 20, 20, 20, 2))
    lr, discount = 0.1, 0.95
    start, end = 1, episodes // 2
    epsilon_decay_value = 1.0 / (end - start)
    epsilon = 1.0
    tests = []
    first_test = True
    for episode in range(episodes):
        state, _ = env.reset(seed=seed if episode == 0 else None)
        discrete = discretize_state(state)
        done, steps = False, 0
        if as_written:
            epsilon = 1.0  # the printed `epsilon = EPSILON`, inside the episode loop
        while not done:
            action = int(np.argmax(q_table[discrete])) if rng.random() < 1 - epsilon else int(rng.integers(2))
            state, reward, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            new = discretize_state(state)
            penalised = (done and steps < 200) if as_written else terminated
            if penalised:
                reward = -375
            cell = (*discrete, action)
            bootstrap = as_written or not terminated
            target = reward + discount * np.max(q_table[new]) if bootstrap else reward
            q_table[cell] = (1 - lr) * q_table[cell] + lr * target
            discrete = new
            steps += 1
        if end >= episode >= start:
            epsilon -= epsilon_decay_value
        if (episode + 1) % 5000 == 0:
            lengths = []
            for _ in range(100):
                state, _ = test_env.reset(seed=20_000 if first_test else None)
                first_test = False
                discrete, done, length = discretize_state(state), False, 0
                while not done:
                    state, _, terminated, truncated, _ = test_env.step(int(np.argmax(q_table[discrete])))
                    done = terminated or truncated
                    discrete = discretize_state(state)
                    length += 1
                lengths.append(length)
            tests.append((episode + 1, sum(length >= 200 for length in lengths), float(np.mean(lengths))))
            print(f"  episode {episode + 1}: {tests[-1][1]}/100 successful, average steps {tests[-1][2]}")
    return tests


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("lab", choices=["mountaincar", "cartpole"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--as-written", action="store_true", help="cartpole: the printed code, bugs included")
    parser.add_argument("--goal-step", action="store_true", help="mountaincar: Q steps towards r at the goal")
    args = parser.parse_args()
    for seed in args.seeds:
        started = time.perf_counter()
        if args.lab == "mountaincar":
            averages, returns = mountain_car(seed, goal_step=args.goal_step)
            print(
                f"seed {seed}: last average {averages[-1]}, greedy mean {returns.mean():.2f}, "
                f"success {(returns > -200).mean():.2f} ({time.perf_counter() - started:.0f} s)"
            )
        else:
            tests = cartpole(seed, args.as_written)
            print(f"seed {seed}: final test {tests[-1]} ({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
