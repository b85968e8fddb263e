"""Gymnasium wrappers around the grid (:class:`DiscretizeObservation`), the course lab's CartPole
reward shaping (:class:`EarlyTerminationPenalty`), Acrobot's joint angles (:class:`AcrobotAngles`),
the table of wrappers an env description may name, and helpers that find a wrapper inside an env."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ActType, ObsType

from tabular_sb3.common.checks import is_real, shown
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.grid import to_float

__all__ = [
    "OBSERVATION_WRAPPERS",
    "AcrobotAngles",
    "DiscretizeObservation",
    "EarlyTerminationPenalty",
    "describe_grid_difference",
    "find_discretizer",
    "find_wrapper_attribute",
]


class DiscretizeObservation(
    gym.ObservationWrapper[Any, ActType, ObsType],
    gym.utils.RecordConstructorArgs,
):
    """Discretizes a Box observation into ``Discrete(prod(bins))`` or ``MultiDiscrete(bins)``.

    A drop-in for :class:`gymnasium.wrappers.DiscretizeObservation`, which it shadows: the same
    positional arguments, spaces (row-major flattening), ``revert_observation`` and attributes.
    Where the two differ:

    * Infinite bounds (CartPole's velocities) are accepted with finite ``low=``/``high=`` for those
      dimensions; Gymnasium refuses such spaces.
    * NaN raises ``ValueError`` naming the dimension; Gymnasium puts it in the top bin.
    * Values outside the grid clip to the edge bins, as in Gymnasium, and are counted per dimension
      in ``clip_counts``, so a too-narrow grid shows up.
    * Bins are exact and half-open in float64, where Gymnasium's clip to ``high - 1e-8`` sends a
      range narrower than ``1e-8`` to one bin (Gymnasium #1716).
    * Besides uniform bins, explicit ``edges=`` and the course lab's rounding grid ``spacing=``.
    * The grid is a :class:`~tabular_sb3.common.discretizer.Discretizer` (in ``discretizer``) with a
      plain-JSON ``config()``, which model files record.

    Under a ``SubprocVecEnv`` the counts live in the worker: read them with
    ``vec_env.get_attr("clip_counts")``.

    :param env: the environment, whose observation space must be a ``gymnasium.spaces.Box``.
    :param bins: uniform bins, an int or one int per dimension; may be ``None`` when ``edges`` or
        ``spacing`` is given.
    :param multidiscrete: if True, observations are int64 arrays of per-dimension indices in
        ``MultiDiscrete(bins)``; otherwise flat row-major ints in ``Discrete(prod(bins))``.
    :param low: finite lower bounds replacing the box's, a scalar or one per dimension (``None``
        entries keep the box's); required for unbounded dimensions.
    :param high: as ``low``, for the upper bounds.
    :param edges: per-dimension interior edges, strictly increasing and inside ``(low, high)``.
    :param spacing: cell widths of the course lab's rounding grid, ``round((obs - low) / spacing)``
        computed exactly like the course lab (in the box's dtype, then float64).

    The course lab's MountainCar grid and a uniform CartPole grid with bounds for its velocities:

    >>> import gymnasium as gym
    >>> env = DiscretizeObservation(gym.make("MountainCar-v0"), spacing=(0.1, 0.01))
    >>> env.observation_space, env.discretizer.bins
    (Discrete(285), (19, 15))
    >>> obs, _ = env.reset(seed=42)
    >>> obs, env.discretizer.unravel(obs)
    (127, (8, 7))
    >>> env = DiscretizeObservation(
    ...     gym.make("CartPole-v1"), 20, low=[-4.8, -4.0, -0.418, -4.0], high=[4.8, 4.0, 0.418, 4.0]
    ... )
    >>> env.observation_space
    Discrete(160000)
    >>> obs, _ = env.reset(seed=0)
    >>> env.discretizer.unravel(obs)
    (10, 9, 8, 9)
    >>> env.clip_counts.tolist()
    [0, 0, 0, 0]
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        bins: int | Sequence[int] | None = None,
        multidiscrete: bool = False,
        *,
        low: float | Sequence[float | None] | np.ndarray | None = None,
        high: float | Sequence[float | None] | np.ndarray | None = None,
        edges: Sequence[Sequence[float]] | None = None,
        spacing: float | Sequence[float] | None = None,
    ) -> None:
        if not isinstance(multidiscrete, (bool, np.bool_)):
            raise TypeError(f"multidiscrete must be a bool, got {shown(multidiscrete)}")
        gym.utils.RecordConstructorArgs.__init__(
            self, bins=bins, multidiscrete=multidiscrete, low=low, high=high, edges=edges, spacing=spacing
        )
        gym.ObservationWrapper.__init__(self, env)
        try:
            self.discretizer = Discretizer.from_box(
                env.observation_space, bins, low=low, high=high, edges=edges, spacing=spacing
            )
        except TypeError as error:
            if isinstance(env.observation_space, spaces.Box):
                raise
            raise TypeError(
                f"DiscretizeObservation needs a Box observation space, got {env.observation_space}"
            ) from error
        self.multidiscrete = bool(multidiscrete)
        grid_bins = np.array(self.discretizer.bins, dtype=np.int64)
        self.observation_space: spaces.Space[Any] = (
            spaces.MultiDiscrete(grid_bins)
            if self.multidiscrete
            else spaces.Discrete(self.discretizer.n_states)
        )
        box_dtype = env.observation_space.dtype
        self._revert_dtype = box_dtype if box_dtype is not None and box_dtype.kind == "f" else np.float64

    # Gymnasium's attribute names, so code written against its wrapper keeps working.
    @property
    def bins(self) -> np.ndarray:
        """Number of bins per dimension (Gymnasium's attribute)."""
        return np.array(self.discretizer.bins, dtype=np.int64)

    @property
    def low(self) -> np.ndarray:
        """The grid's lower bounds, the box's or the ``low=`` given (Gymnasium's attribute)."""
        return np.array(self.discretizer.low, dtype=np.float64)

    @property
    def high(self) -> np.ndarray:
        """The grid's upper bounds, the box's or the ``high=`` given (Gymnasium's attribute)."""
        return np.array(self.discretizer.high, dtype=np.float64)

    @property
    def n_dims(self) -> int:
        """Number of dimensions (Gymnasium's attribute)."""
        return self.discretizer.n_dims

    @property
    def bin_edges(self) -> list[np.ndarray]:
        """Interior edges per dimension (Gymnasium's attribute)."""
        return list(self.discretizer.edges)

    @property
    def clip_counts(self) -> np.ndarray:
        """Per-dimension number of values clipped so far (outside ``[low, high]``, ``±inf`` included)."""
        return self.discretizer.clip_counts

    def config(self) -> dict[str, Any]:
        """The grid's plain-JSON config plus ``"output"``: ``"discrete"`` or ``"multidiscrete"``."""
        return {**self.discretizer.config(), "output": "multidiscrete" if self.multidiscrete else "discrete"}

    @staticmethod
    def check_config(config: Any) -> Discretizer:
        """Validate a :meth:`config` mapping (``ValueError`` naming the field) and return its grid."""
        if not isinstance(config, Mapping) or config.get("output") not in ("discrete", "multidiscrete"):
            raise ValueError("a DiscretizeObservation config needs 'output': 'discrete' or 'multidiscrete'")
        return Discretizer.from_config({key: value for key, value in config.items() if key != "output"})

    @classmethod
    def from_config(cls, env: gym.Env, config: Mapping[str, Any]) -> DiscretizeObservation:
        """Wrap ``env`` with the grid described by :meth:`config` (as stored in model files).

        :param env: the environment, with the Box space the config was made for
        :param config: the mapping :meth:`config` returned
        :return: the wrapper
        """
        grid, arguments = cls.rebuild_arguments(config)
        wrapper = cls(env, **arguments)
        if wrapper.discretizer != grid:
            raise ValueError(f"the config's grid does not fit {env.observation_space}: {config}")
        return wrapper

    @staticmethod
    def rebuild_arguments(config: Mapping[str, Any]) -> tuple[Discretizer, dict[str, Any]]:
        """The grid of a :meth:`config`, checked, and the constructor keywords that rebuild it.

        :param config: the mapping :meth:`config` returned
        :return: the grid and the keywords (``bins``, ``multidiscrete``, bounds, edges or spacing)
        """
        grid = DiscretizeObservation.check_config(config)
        arguments: dict[str, Any] = {
            "bins": list(grid.bins) if grid.mode == "uniform" else None,
            "multidiscrete": config["output"] == "multidiscrete",
            "low": list(grid.low),
            "high": list(grid.high),
        }
        if grid.mode == "edges":
            arguments["edges"] = [edge.tolist() for edge in grid.edges]
        elif grid.mode == "spacing":
            arguments["spacing"] = config["spacing"]
        return grid, arguments

    def observation(self, observation: ObsType) -> Any:
        """The bin of ``observation``: an int, or an int64 array with ``multidiscrete=True``.

        :param observation: a Box observation; out-of-range values are clipped and counted.
        :raises ValueError: if a value is NaN.
        """
        if self.multidiscrete:
            return np.array(self.discretizer.indices(observation), dtype=np.int64)
        return self.discretizer.index(observation)

    def revert_observation(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """The bounds ``(lows, highs)`` of the bin ``obs``, in the box's dtype, as Gymnasium returns them.

        :param obs: a flat index, or an array of per-dimension indices with ``multidiscrete=True``.
        """
        index = np.asarray(obs, dtype=np.int64).tolist() if self.multidiscrete else obs
        lows, highs = self.discretizer.revert(index)
        return lows.astype(self._revert_dtype), highs.astype(self._revert_dtype)


class EarlyTerminationPenalty(
    gym.Wrapper[ObsType, ActType, ObsType, ActType],
    gym.utils.RecordConstructorArgs,
):
    """Replaces the reward of the step that ends an episode early by a fixed ``penalty``.

    This is the course lab's CartPole shaping, ``if done and steps < 200: reward = -375``, which makes
    dropping the pole far worse than any +1 reward. There ``steps`` counts the steps *before* the
    current one, so on CartPole-v0 (200-step limit) the 200th step, a time-limit truncation, is
    penalised too: ``penalize_truncation=True`` reproduces that. The default penalises only
    ``terminated`` steps, the usual reading, since a truncated episode did not fail. (The course lab's
    ``steps < 200`` also exempts terminations after step 200, which only matters for limits above
    200, e.g. CartPole-v1's 500; that cut-off is not reproduced.) Wrap a ``Monitor`` *inside* this
    wrapper to log unshaped episode returns.

    :param env: the environment.
    :param penalty: the reward of a penalised step, a finite number (default -375.0, the course lab's).
    :param penalize_truncation: also penalise a step that ends the episode by truncation.

    >>> import gymnasium as gym
    >>> env = EarlyTerminationPenalty(gym.make("CartPole-v1"))
    >>> _ = env.reset(seed=0)
    >>> terminated, rewards = False, []
    >>> while not terminated:  # always push right: the pole falls within a few steps
    ...     _, reward, terminated, _, _ = env.step(1)
    ...     rewards.append(reward)
    >>> rewards[0], rewards[-1]
    (1.0, -375.0)
    """

    def __init__(
        self, env: gym.Env[ObsType, ActType], penalty: float = -375.0, penalize_truncation: bool = False
    ):
        if not is_real(penalty):
            raise TypeError(f"penalty must be a real number, got {shown(penalty)}")
        if not math.isfinite(to_float(penalty, "penalty")):
            raise ValueError(f"penalty must be finite, got {shown(penalty)}")
        if not isinstance(penalize_truncation, (bool, np.bool_)):
            raise TypeError(f"penalize_truncation must be a bool, got {shown(penalize_truncation)}")
        gym.utils.RecordConstructorArgs.__init__(
            self, penalty=penalty, penalize_truncation=penalize_truncation
        )
        gym.Wrapper.__init__(self, env)
        self.penalty = float(penalty)
        self.penalize_truncation = bool(penalize_truncation)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env; the reward becomes ``penalty`` if the step terminates (or truncates, if asked).

        :param action: the action, passed through unchanged.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or (truncated and self.penalize_truncation):
            reward = self.penalty
        return obs, reward, terminated, truncated, info


class AcrobotAngles(gym.ObservationWrapper[np.ndarray, ActType, np.ndarray], gym.utils.RecordConstructorArgs):
    """Acrobot's observation as its two joint angles and two angular velocities.

    Acrobot-v1 observes ``(cos t1, sin t1, cos t2, sin t2, dt1, dt2)``; this wrapper gives
    ``(t1, t2, dt1, dt2)``, the angles recovered with ``atan2(sin, cos)`` in ``[-pi, pi]``, the
    velocities as they are (within the env's own bounds). Tiles over the angles then cut the state
    space where the dynamics change, which tiles over the cosines and sines, 4 of 6 dimensions tied
    to 2 of them, do not. An env description names it as ``"AcrobotAngles"``.

    :param env: an env with Acrobot's ``Box`` of shape ``(6,)``

    >>> env = AcrobotAngles(gym.make("Acrobot-v1"))
    >>> env.observation_space.shape
    (4,)
    >>> obs, _ = env.reset(seed=0)
    >>> bool(abs(obs[0]) < 0.1 and abs(obs[1]) < 0.1)  # it starts hanging down, nearly at rest
    True
    """

    def __init__(self, env: gym.Env[np.ndarray, ActType]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Box) or space.shape != (6,):
            raise TypeError(
                f"AcrobotAngles needs Acrobot's observation space, a Box of shape (6,), got {space}"
            )
        velocity_high = np.asarray(space.high[4:], dtype=np.float64)
        high = np.concatenate([[math.pi, math.pi], velocity_high])
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """``(t1, t2, dt1, dt2)`` from ``(cos t1, sin t1, cos t2, sin t2, dt1, dt2)``, in float64.

        :param observation: an Acrobot observation
        """
        values = np.asarray(observation, dtype=np.float64)
        angles = np.arctan2(values[[1, 3]], values[[0, 2]])
        return np.concatenate([angles, values[4:]])


#: The observation wrappers an env description (``EnvSpec.observation_wrapper``) may name: a
#: closed table, so that a model file can only ask for one of these, never import a class.
OBSERVATION_WRAPPERS: dict[str, type[gym.ObservationWrapper]] = {"AcrobotAngles": AcrobotAngles}


def find_discretizer(env: Any) -> Discretizer | None:
    """The :class:`Discretizer` of the first :class:`DiscretizeObservation` inside ``env``, if any.

    :param env: a Gymnasium env (with wrappers) or an SB3 ``VecEnv`` (its first env is read)
    :return: the grid, or None when no ``DiscretizeObservation`` wraps the env
    """
    found = find_wrapper_attribute(env, DiscretizeObservation, "discretizer")
    return found if isinstance(found, Discretizer) else None


def find_wrapper_attribute(env: Any, wrapper_type: type, attribute: str) -> Any:
    """``attribute`` of the first ``wrapper_type`` wrapper inside ``env``, or None.

    :param env: a Gymnasium env (with wrappers) or an SB3 ``VecEnv`` (its first env is read, also
        across processes, where only the attribute's name can be asked for)
    :param wrapper_type: the wrapper class to look for
    :param attribute: the wrapper's attribute to return
    :return: the attribute's value, or None when no such wrapper wraps the env
    """
    if hasattr(env, "has_attr") and hasattr(env, "num_envs"):  # an SB3 VecEnv, maybe in subprocesses
        return env.get_attr(attribute, indices=[0])[0] if env.has_attr(attribute) else None
    while env is not None:
        if isinstance(env, wrapper_type):
            return getattr(env, attribute)
        env = getattr(env, "env", None)
    return None


def describe_grid_difference(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> str:
    """Name the fields in which two grid configs differ, e.g. ``"low: [-1.2, -0.07] != [-1.0, -0.07]"``."""
    keys = sorted((set(expected) | set(actual)) - {"output"})
    return "; ".join(
        f"{key}: {expected.get(key)!r} != {actual.get(key)!r}"
        for key in keys
        if expected.get(key) != actual.get(key)
    )
