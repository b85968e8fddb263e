# DynaQ hyperparameters for rl-zoo3:
#   python -m tabular_sb3.zoo train --algo dyna_q --env tabular_sb3/DynaMaze-v0
#
# The entries are tabular_q.yml's on discrete states, less trace_lambda (DynaQ has no eligibility
# traces), plus planning_steps, the simulated updates per real step: MountainCar-v0 and Acrobot-v1
# are left out, since their entries tile-code and DynaQ needs discrete states
# (tests/test_apps_registry.py checks that the rest agree). They are neither measured nor tuned for
# DynaQ: tabular-sb3 tune ENV_ID --algo dyna_q searches the hyperparameters (not planning_steps).
# The forms of learning_rate and the exploration values are those tabular_q.yml describes.
# tabular_sb3/DynaMaze-v0 has the book's settings (Sutton & Barto, Example 8.1).

tabular_sb3/DynaMaze-v0:
  policy: TabularPolicy
  planning_steps: 50
  n_timesteps: 3000
  learning_rate: 0.1
  gamma: 0.95
  exploration_initial_eps: 0.1
  exploration_final_eps: 0.1
  exploration_fraction: 0.0

CartPole-v1:
  policy: TabularPolicy
  planning_steps: 5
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

FrozenLake-v1:
  policy: TabularPolicy
  planning_steps: 5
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
  planning_steps: 5
  n_timesteps: 100000
  learning_rate: 0.5
  gamma: 0.99
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.1

CliffWalking-v1:
  policy: TabularPolicy
  planning_steps: 5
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
  planning_steps: 5
  n_timesteps: 200000
  # Undiscounted, with a small step size that averages the noisy rewards.
  learning_rate: 0.05
  gamma: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.5
