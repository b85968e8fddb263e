"""Which spaces a table takes, and the table's shape for them."""

from __future__ import annotations

import math

from gymnasium import spaces

from tabular_sb3.common.tile_coding import TileSpace

__all__ = ["check_spaces", "observation_sizes", "space_parts", "table_shape"]

_NETWORK_POLICY_HINT = (
    "a Box observation space must be discretized first: wrap the env in tabular_sb3.DiscretizeObservation "
    "or tabular_sb3.common.tile_coding.TileCoding"
)


def space_parts(space: spaces.Space) -> list[spaces.Discrete] | None:
    """Split an observation space into its discrete components, or None if it cannot index a table."""
    if isinstance(space, spaces.Discrete):
        return [space]
    if isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1:
        return [spaces.Discrete(int(n), start=int(s)) for n, s in zip(space.nvec, space.start, strict=True)]
    if isinstance(space, spaces.Tuple) and all(isinstance(sub, spaces.Discrete) for sub in space.spaces):
        return list(space.spaces)  # type: ignore[arg-type]
    if isinstance(space, spaces.MultiBinary):
        return [spaces.Discrete(2)] * math.prod(space.shape)  # one of 2 ** n rows
    return None


def check_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Raise a ``TypeError`` naming the space unless a table can be built for these spaces.

    Observations may be ``Discrete`` (any ``start``), a 1-D ``MultiDiscrete``, a ``Tuple`` of
    ``Discrete``, or tile-coded (a :class:`~tabular_sb3.common.tile_coding.TileSpace`); actions must be
    ``Discrete`` (any ``start``).

    :param observation_space: the env's observation space
    :param action_space: the env's action space
    """
    if not isinstance(observation_space, TileSpace) and space_parts(observation_space) is None:
        hint = f"; {_NETWORK_POLICY_HINT}" if isinstance(observation_space, spaces.Box) else ""
        raise TypeError(
            "TabularQ needs a Discrete, MultiDiscrete, MultiBinary, Tuple-of-Discrete or tile-coded "
            f"(TileSpace) observation space, got observation_space={observation_space}{hint}"
        )
    if not isinstance(action_space, spaces.Discrete):
        raise TypeError(f"TabularQ needs a Discrete action space, got action_space={action_space}")


def observation_sizes(observation_space: spaces.Space, action_space: spaces.Space) -> tuple[int, ...]:
    """The table's leading axes: one per grid component, or (tilings, tiles per tiling)."""
    check_spaces(observation_space, action_space)
    if isinstance(observation_space, TileSpace):
        return (observation_space.n_tilings, observation_space.tiles_per_tiling)
    return tuple(int(part.n) for part in space_parts(observation_space) or [])


def table_shape(observation_space: spaces.Space, action_space: spaces.Space) -> tuple[int, ...]:
    """The Q-table's shape for these spaces: the observation components' sizes, then the actions.

    For a tile-coded space it is ``(n_tilings, tiles_per_tiling, n_actions)``: one weight per
    tiling, tile and action.

    :param observation_space: the observation space
    :param action_space: the action space
    :return: ``(*observation_sizes, n_actions)``
    """
    return (*observation_sizes(observation_space, action_space), int(action_space.n))  # type: ignore[attr-defined]
