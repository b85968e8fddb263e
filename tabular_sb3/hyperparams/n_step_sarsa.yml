# NStepSARSA hyperparameters for rl-zoo3:
#   python -m tabular_sb3.zoo train --algo n_step_sarsa --env MountainCar-v0
#   python -m tabular_sb3.zoo train --algo n_step_sarsa --env CliffWalking-v1 --hyperparams n_steps:8
#
# The entries are tabular_q.yml's, since every tabular algorithm takes the same presets, less
# trace_lambda: NStepSARSA has no eligibility traces (its multi-step return is n_steps, 4 unless
# --hyperparams sets it) (tests/test_apps_registry.py checks that they agree). They are neither
# measured nor tuned for NStepSARSA: tabular-sb3 tune ENV_ID --algo n_step_sarsa searches the
# hyperparameters. The forms of learning_rate and the exploration values are those tabular_q.yml
# describes.

MountainCar-v0:
  policy: TabularPolicy
  n_timesteps: 100000
  env_wrapper:
    - tabular_sb3.common.tile_coding.TileCoding: {tiles: 8, n_tilings: 8}
  learning_rate:
    PerVisitStepSize: {initial: 0.5, power: 1.0, floor: 0.05, offset: 500}
  gamma: 1.0
  # Optimistic zero values with gamma=1 explore without random actions.
  exploration_initial_eps: 0.0
  exploration_final_eps: 0.0
  exploration_fraction: 0.0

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

Acrobot-v1:
  policy: TabularPolicy
  n_timesteps: 100000
  env_wrapper:
    # The two joint angles from their cosines and sines, and the two velocities, then the tiles.
    - tabular_sb3.common.wrappers.AcrobotAngles
    - tabular_sb3.common.tile_coding.TileCoding: {tiles: 8, n_tilings: 8}
  learning_rate: 0.5
  gamma: 1.0
  # Optimistic zero values with gamma=1 explore without random actions.
  exploration_initial_eps: 0.0
  exploration_final_eps: 0.0
  exploration_fraction: 0.0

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

Taxi-v4:
  policy: TabularPolicy
  n_timesteps: 100000
  learning_rate: 0.5
  gamma: 0.99
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.1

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

Blackjack-v1:
  policy: TabularPolicy
  n_timesteps: 200000
  # Undiscounted, with a small step size that averages the noisy rewards.
  learning_rate: 0.05
  gamma: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.5
