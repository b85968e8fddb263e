# TabularQ hyperparameters for rl-zoo3:
#   python -m tabular_sb3.zoo train --algo tabular_q --env MountainCar-v0
#
# One file per algorithm, as rl-zoo3 keeps hyperparams/ALGO.yml: another algorithm of the registry
# (--algo sarsa, ...) reads hyperparams/ALGO.yml beside this one, and this file while it has none
# (it takes TabularQ's presets too).
#
# Each entry mirrors the env id's "default" preset in tabular_sb3/common/presets.py (tests/test_zoo.py
# checks that they agree): the discretizer or tile coder as an env_wrapper, a time limit as
# env_kwargs, and the preset's hyperparameters. rl-zoo3 builds the env itself, so the preset does not
# apply; everything it sets is written out here. Keys a preset leaves out take TabularQ's defaults.
#
# learning_rate is a number, "lin_X" (a linear decay from X to 0, saved as SB3's LinearSchedule) or a
# mapping of one schedule class to its arguments, e.g. {PerVisitStepSize: {initial: 0.5, offset: 500}};
# the launcher converts it (tabular_sb3.zoo.learning_rate_from_yml). The exploration values are
# numbers: TabularQ's epsilon decays linearly from exploration_initial_eps to exploration_final_eps
# over the first exploration_fraction of training, as DQN's.
#
# n_timesteps are budgets measured with the presets (greedy return over 50 episodes, 2 seeds), not
# tuned; tabular-sb3 tune ENV_ID searches the hyperparameters.

# Greedy return -118 and -107 after 100k steps.
MountainCar-v0:
  policy: TabularPolicy
  n_timesteps: 100000
  env_wrapper:
    - tabular_sb3.common.tile_coding.TileCoding: {tiles: 8, n_tilings: 8}
  learning_rate:
    PerVisitStepSize: {initial: 0.5, power: 1.0, floor: 0.05, offset: 500}
  gamma: 1.0
  trace_lambda: 0.95
  # Optimistic zero values with gamma=1 explore without random actions.
  exploration_initial_eps: 0.0
  exploration_final_eps: 0.0
  exploration_fraction: 0.0

# Greedy return 471 and 500 after 150k steps.
CartPole-v1:
  policy: TabularPolicy
  n_timesteps: 150000
  env_wrapper:
    # Pole angle x angular velocity; one bin each for the cart's position and velocity.
    - tabular_sb3.DiscretizeObservation:
        bins: [1, 1, 6, 12]
        low: [-2.4, -3.0, -0.21, -3.5]
        high: [2.4, 3.0, 0.21, 3.5]
  learning_rate:
    PerVisitStepSize: {initial: 0.5, power: 1.0, floor: 0.02, offset: 20}
  gamma: 0.99
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.0
  exploration_fraction: 0.5

# Greedy return -84 and -84 after 50k steps (the preset's check: -100 or better after 100k).
Acrobot-v1:
  policy: TabularPolicy
  n_timesteps: 100000
  env_wrapper:
    # The two joint angles from their cosines and sines, and the two velocities, then the tiles.
    - tabular_sb3.common.wrappers.AcrobotAngles
    - tabular_sb3.common.tile_coding.TileCoding: {tiles: 8, n_tilings: 8}
  learning_rate: 0.5
  gamma: 1.0
  trace_lambda: 0.9
  # Optimistic zero values with gamma=1 explore without random actions.
  exploration_initial_eps: 0.0
  exploration_final_eps: 0.0
  exploration_fraction: 0.0

# Greedy success 74% and 80% after 100k steps (the lake is slippery).
FrozenLake-v1:
  policy: TabularPolicy
  n_timesteps: 100000
  learning_rate: 0.1
  gamma: 0.99
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.3
  # The greedy success rate (the goal reached) over 100 episodes every 10k steps: FrozenLake sets no
  # info["is_success"], so rl-zoo3's own evaluation reports none. Its eval/mean_reward points are
  # logged among those of rl-zoo3's evaluation.
  callback:
    - tabular_sb3.common.eval_callback.PeriodicEvalCallback:
        eval_env: FrozenLake-v1
        eval_freq: 10000
        n_eval_episodes: 100
        verbose: 0

# Greedy return 8.1 and 7.3 after 100k steps.
Taxi-v4:
  policy: TabularPolicy
  n_timesteps: 100000
  learning_rate: 0.5
  gamma: 0.99
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.1

# Greedy return -13 (the shortest path) after 50k steps.
CliffWalking-v1:
  policy: TabularPolicy
  n_timesteps: 50000
  # The env has no time limit, so a greedy evaluation could loop forever.
  env_kwargs:
    max_episode_steps: 200
  learning_rate: 0.5
  gamma: 0.99
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.1

# Greedy return 0.22 and -0.06 after 200k steps (50 episodes: the returns are very noisy).
Blackjack-v1:
  policy: TabularPolicy
  n_timesteps: 200000
  # Undiscounted, with a small step size that averages the noisy rewards.
  learning_rate: 0.05
  gamma: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.5
