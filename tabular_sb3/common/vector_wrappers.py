"""The batched discretizer: :class:`DiscretizeObservation` for Gymnasium vector envs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv, VectorObservationWrapper, VectorWrapper
from gymnasium.vector.utils import batch_space

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.wrappers import DiscretizeObservation

__all__ = ["DiscretizeVectorObservation"]


class DiscretizeVectorObservation(VectorObservationWrapper):
    """Discretizes the Box observations of a vector env, a whole batch per call.

    The vector twin of :class:`~tabular_sb3.common.wrappers.DiscretizeObservation`: the same arguments,
    the same :class:`~tabular_sb3.common.discretizer.Discretizer` grid (in ``discretizer``), the same
    ``config()``, and the same observations, row by row (``Discretizer.index_batch`` agrees exactly
    with ``Discretizer.index``). Each env's observation becomes a flat index in
    ``Discrete(prod(bins))``, or with ``multidiscrete=True`` its per-dimension indices in
    ``MultiDiscrete(bins)``; ``single_observation_space`` is that space and ``observation_space``
    its batch.

    Gymnasium's ``VectorObservationWrapper`` refuses ``SAME_STEP`` autoreset, because it cannot see
    the final observations that such envs put in ``info["final_obs"]``; this wrapper discretizes
    those too, so it takes all three autoreset modes.

    A plain env with the same grid, e.g. to evaluate on, is
    ``DiscretizeObservation.from_config(gym.make(env_id), wrapper.config())``.

    :param env: a vector env whose single observation space is a ``gymnasium.spaces.Box``
    :param bins: uniform bins, an int or one int per dimension; may be ``None`` when ``edges`` or
        ``spacing`` is given
    :param multidiscrete: per-dimension indices (``MultiDiscrete(bins)``) instead of flat ones
    :param low: finite lower bounds replacing the box's, a scalar or one per dimension (``None``
        entries keep the box's); required for unbounded dimensions
    :param high: as ``low``, for the upper bounds
    :param edges: per-dimension interior edges, strictly increasing and inside ``(low, high)``
    :param spacing: cell widths of the course lab's rounding grid

    >>> import gymnasium as gym
    >>> envs = gym.make_vec("CartPole-v1", num_envs=3, vectorization_mode="vector_entry_point")
    >>> envs = DiscretizeVectorObservation(
    ...     envs, (1, 1, 6, 12), low=[-2.4, -3.0, -0.21, -3.5], high=[2.4, 3.0, 0.21, 3.5]
    ... )
    >>> envs.single_observation_space, envs.observation_space
    (Discrete(72), MultiDiscrete([72 72 72]))
    >>> obs, _ = envs.reset(seed=0)
    >>> obs.tolist()
    [42, 42, 41]
    """

    def __init__(
        self,
        env: VectorEnv,
        bins: int | Sequence[int] | None = None,
        multidiscrete: bool = False,
        *,
        low: float | Sequence[float | None] | np.ndarray | None = None,
        high: float | Sequence[float | None] | np.ndarray | None = None,
        edges: Sequence[Sequence[float]] | None = None,
        spacing: float | Sequence[float] | None = None,
    ) -> None:
        if not isinstance(env, VectorEnv):
            raise TypeError(
                f"DiscretizeVectorObservation wraps a gymnasium.vector.VectorEnv, got {type(env).__name__}; "
                "for a single env use DiscretizeObservation"
            )
        if not isinstance(multidiscrete, (bool, np.bool_)):
            raise TypeError(f"multidiscrete must be a bool, got {multidiscrete!r}")
        # VectorWrapper's __init__, not VectorObservationWrapper's, which refuses SAME_STEP envs:
        # step() below discretizes their final observations as well.
        VectorWrapper.__init__(self, env)
        single = env.single_observation_space
        if not isinstance(single, spaces.Box):
            raise TypeError(f"DiscretizeVectorObservation needs a Box single_observation_space, got {single}")
        self.discretizer = Discretizer.from_box(
            single, bins, low=low, high=high, edges=edges, spacing=spacing
        )
        self.multidiscrete = bool(multidiscrete)
        grid_bins = np.array(self.discretizer.bins, dtype=np.int64)
        self.single_observation_space = (
            spaces.MultiDiscrete(grid_bins)
            if self.multidiscrete
            else spaces.Discrete(self.discretizer.n_states)
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    @property
    def clip_counts(self) -> np.ndarray:
        """Per-dimension number of values clipped so far, summed over the envs."""
        return self.discretizer.clip_counts

    def config(self) -> dict[str, Any]:
        """The grid's plain-JSON config plus ``"output"``, as :meth:`DiscretizeObservation.config`."""
        return {**self.discretizer.config(), "output": "multidiscrete" if self.multidiscrete else "discrete"}

    @classmethod
    def from_config(cls, env: VectorEnv, config: Mapping[str, Any]) -> DiscretizeVectorObservation:
        """Wrap ``env`` with the grid of a :meth:`config` (or a ``DiscretizeObservation`` config).

        :param env: the vector env, with the Box single observation space the config was made for
        :param config: the mapping ``config()`` returned
        :return: the wrapper
        """
        grid, arguments = DiscretizeObservation.rebuild_arguments(config)
        wrapper = cls(env, **arguments)
        if wrapper.discretizer != grid:
            raise ValueError(f"the config's grid does not fit {env.single_observation_space}: {config}")
        return wrapper

    def observations(self, observations: Any) -> np.ndarray:
        """The bins of a batch: an int64 array of shape ``(num_envs,)``, or ``(num_envs, n_dims)``.

        :param observations: the batch of Box observations; values outside the grid are clipped
            and counted in ``clip_counts``
        :raises ValueError: if a value is NaN
        """
        if self.multidiscrete:
            return self.discretizer.indices_batch(observations)
        return self.discretizer.index_batch(observations)

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the envs and discretize the observations, and under ``SAME_STEP`` the final ones.

        :param actions: the batch of actions, passed through
        """
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        if "final_obs" in infos:
            infos = {**infos, "final_obs": self._final_observations(infos)}
        return self.observations(observations), rewards, terminations, truncations, infos

    def _final_observations(self, infos: dict[str, Any]) -> np.ndarray:
        # Gymnasium keeps final observations unbatched, in an object array masked by "_final_obs".
        final = np.array(infos["final_obs"], dtype=object, copy=True)
        mask = infos.get("_final_obs", np.array([value is not None for value in final]))
        for i in np.flatnonzero(mask):
            # One env's observation, as DiscretizeObservation.observation gives it.
            if self.multidiscrete:
                final[i] = np.array(self.discretizer.indices(final[i]), dtype=np.int64)
            else:
                final[i] = self.discretizer.index(final[i])
        return final
