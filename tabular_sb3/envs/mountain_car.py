"""MountainCar as a numpy vector env: Gymnasium's ``MountainCar-v0`` dynamics, all envs in one call.

Gymnasium ships a vector CartPole but no vector MountainCar, so ``gym.make_vec("MountainCar-v0")``
falls back to a ``SyncVectorEnv`` of Python envs. :class:`MountainCarVectorEnv` steps every env
with a handful of numpy operations instead, the way Gymnasium's ``CartPoleVectorEnv`` does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control import utils
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

__all__ = ["MountainCarVectorEnv"]


class MountainCarVectorEnv(VectorEnv):
    """``num_envs`` MountainCars (Gymnasium's ``MountainCar-v0``) stepped together with numpy.

    The dynamics are those of ``gymnasium.envs.classic_control.mountain_car.MountainCarEnv``,
    operation for operation and in float64 like it: ``velocity += (action - 1) * 0.001 +
    cos(3 * position) * -0.0025``, clipped to ±0.07; ``position += velocity``, clipped to
    [-1.2, 0.6], with the left wall zeroing a negative velocity; the episode terminates when
    ``position >= 0.5`` and ``velocity >= goal_velocity``. Each step's reward is -1, episodes start
    at a position drawn from U(-0.6, -0.4) with zero velocity, and are truncated after
    ``max_episode_steps`` steps (200, ``MountainCar-v0``'s ``TimeLimit``). Observations are
    float32, as Gymnasium's; only numpy's ``cos`` may differ from ``math.cos`` in the last bit.

    Autoreset is ``NEXT_STEP``, as in Gymnasium's ``CartPoleVectorEnv``: the step after an env's
    episode ended resets that env and returns its first observation, with reward 0 and
    ``terminated = truncated = False``; its action is ignored. All envs draw their start positions
    from the one generator ``np_random``, so a seed gives other episodes than ``num_envs`` seeded
    single envs would.

    ``state`` holds the positions and velocities, shape ``(2, num_envs)``; setting it injects states.
    Registered as ``tabular_sb3/MountainCar-v0`` (see :mod:`tabular_sb3.envs.registration`).

    :param num_envs: the number of envs
    :param max_episode_steps: the time limit, in steps
    :param goal_velocity: the velocity needed at the goal, as in ``MountainCarEnv``
    :param render_mode: only None: this env does not render

    >>> envs = MountainCarVectorEnv(num_envs=4)
    >>> obs, _ = envs.reset(seed=0)
    >>> obs.shape, obs.dtype, bool((obs[:, 1] == 0).all())
    ((4, 2), dtype('float32'), True)
    >>> obs, rewards, terminated, truncated, _ = envs.step(np.array([0, 1, 2, 1]))
    >>> rewards.tolist(), terminated.any(), truncated.any()
    ([-1.0, -1.0, -1.0, -1.0], np.False_, np.False_)
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int = 200,
        goal_velocity: float = 0.0,
        render_mode: str | None = None,
    ) -> None:
        for name, value in (("num_envs", num_envs), ("max_episode_steps", max_episode_steps)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if render_mode is not None:
            raise ValueError(
                f"MountainCarVectorEnv does not render, so render_mode must be None, got {render_mode!r}"
            )
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        self.min_position = -1.2
        self.max_position = 0.6
        self.max_speed = 0.07
        self.goal_position = 0.5
        self.goal_velocity = float(goal_velocity)
        self.force = 0.001
        self.gravity = 0.0025
        self.low = np.array([self.min_position, -self.max_speed], dtype=np.float32)
        self.high = np.array([self.max_position, self.max_speed], dtype=np.float32)
        self.single_observation_space = spaces.Box(self.low, self.high, dtype=np.float32)
        self.single_action_space = spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.state = np.zeros((2, self.num_envs), dtype=np.float64)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.prev_done = np.zeros(self.num_envs, dtype=np.bool_)
        self._reset_low, self._reset_high = -0.6, -0.4
        self._minus_one = np.full(self.num_envs, -1.0, dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env.

        :param seed: the seed of ``np_random``, which draws every env's start position
        :param options: ``{"low": ..., "high": ...}`` replaces the start positions' range, as in
            ``MountainCarEnv``
        :return: the observations, shape ``(num_envs, 2)``, and an empty info dict
        """
        super().reset(seed=seed)
        self._reset_low, self._reset_high = utils.maybe_parse_reset_bounds(options, -0.6, -0.4)
        self.state[0] = self.np_random.uniform(low=self._reset_low, high=self._reset_high, size=self.num_envs)
        self.state[1] = 0.0
        self.steps[:] = 0
        self.prev_done[:] = False
        return self.state.T.astype(np.float32), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every env (an env whose episode ended at the last step is reset instead).

        :param actions: one action in {0, 1, 2} per env
        :return: observations, rewards, terminations, truncations and an empty info dict
        """
        action = np.asarray(actions)
        if action.shape != (self.num_envs,) or action.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be {self.num_envs} integers, got an array of shape {action.shape} "
                f"and dtype {action.dtype}"
            )
        if action.min() < 0 or action.max() > 2:
            raise ValueError(f"actions must lie in {{0, 1, 2}}, got {action[(action < 0) | (action > 2)][0]}")
        position, velocity = self.state
        # MountainCarEnv's expressions, in its order: v += (a - 1) * force + cos(3 p) * (-gravity).
        velocity = velocity + ((action - 1) * self.force + np.cos(3 * position) * (-self.gravity))
        velocity = np.clip(velocity, -self.max_speed, self.max_speed)
        position = np.clip(position + velocity, self.min_position, self.max_position)
        velocity[(position == self.min_position) & (velocity < 0)] = 0.0
        self.steps += 1
        rewards = self._minus_one.copy()
        # The envs whose episode ended at the last step only reset now: a new start at rest, a step
        # count of 0 and a reward of 0 (their action is ignored). Training spreads the episode ends
        # out, so a few envs reset at most steps: their indices cost less to write through than the
        # mask.
        resetting = self.prev_done.nonzero()[0]
        if len(resetting):
            position[resetting] = self.np_random.uniform(self._reset_low, self._reset_high, len(resetting))
            velocity[resetting] = 0.0
            self.steps[resetting] = 0
            rewards[resetting] = 0.0
        # After the resets: a step count of 0 is no truncation, and a start below the goal (as in
        # the default range) no termination.
        terminated = (position >= self.goal_position) & (velocity >= self.goal_velocity)
        truncated = self.steps >= self.max_episode_steps
        if len(resetting) and self._reset_high >= self.goal_position:
            terminated[resetting] = False
        self.state = np.stack((position, velocity))
        self.prev_done = terminated | truncated
        return self.state.T.astype(np.float32), rewards, terminated, truncated, {}
