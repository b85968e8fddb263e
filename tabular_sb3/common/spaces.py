"""Gymnasium spaces, and observations of them, as JSON and back, for the model files.

Only the spaces a table can be indexed by are stored: ``Discrete``, 1-D ``MultiDiscrete``, ``Tuple``
of ``Discrete``, ``MultiBinary`` and :class:`~tabular_sb3.common.tile_coding.TileSpace`. Reading a space
checks every field, so a file cannot make the loader build anything else.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.checks import shown
from tabular_sb3.common.file_fields import (
    exact_keys,
    file_int,
    file_int_list,
    file_integer_dtype,
    file_object,
)
from tabular_sb3.common.tile_coding import TileSpace

__all__ = ["observation_from_json", "observation_to_json", "space_from_json", "space_to_json"]


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """Describe a ``Discrete``, 1-D ``MultiDiscrete``, ``Tuple``, ``MultiBinary`` or tile space as JSON.

    :param space: the space
    :return: JSON-ready data
    :raises TypeError: for any other space
    """
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start), "dtype": space.dtype.name}
    if isinstance(space, spaces.MultiDiscrete):
        return {
            "type": "MultiDiscrete",
            "nvec": space.nvec.tolist(),
            "start": space.start.tolist(),
            "dtype": space.dtype.name,
        }
    if isinstance(space, spaces.Tuple):
        return {"type": "Tuple", "spaces": [space_to_json(sub) for sub in space.spaces]}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": list(space.shape)}
    if isinstance(space, TileSpace):
        return {"type": "TileSpace", "n_tilings": space.n_tilings, "tiles_per_tiling": space.tiles_per_tiling}
    raise TypeError(f"cannot store {space} in a model file")


def space_from_json(data: Any, name: str) -> spaces.Space:
    """Rebuild a space from :func:`space_to_json`'s output; anything else is refused.

    :param data: the JSON data
    :param name: the field being read, for error messages
    :return: the space
    :raises InvalidModelFile: for anything but a space :func:`space_to_json` writes
    """
    fields = file_object(data, name)
    kind = fields.get("type")
    if kind == "Discrete":
        return _discrete_from_json(fields, name)
    if kind == "MultiDiscrete":
        exact_keys(name, fields, {"type", "nvec", "start", "dtype"})
        nvec = file_int_list(f"{name}.nvec", fields["nvec"], low=1)
        start = file_int_list(f"{name}.start", fields["start"])
        if len(nvec) != len(start) or not nvec:
            raise InvalidModelFile(f"{name}.nvec and {name}.start must be non-empty lists of one length")
        dtype = file_integer_dtype(f"{name}.dtype", fields["dtype"])
        for n, low in zip(nvec, start, strict=True):
            _check_fits(name, low, n, dtype)
        return spaces.MultiDiscrete(nvec, start=start, dtype=dtype)
    if kind == "MultiBinary":
        exact_keys(name, fields, {"type", "n"})
        shape = file_int_list(f"{name}.n", fields["n"], low=1)
        # The table guard comes later; 64 bits already make more rows than any table can hold.
        if not shape or math.prod(shape) > 64:
            raise InvalidModelFile(f"{name}.n must be a non-empty list of at most 64 bits in all")
        return spaces.MultiBinary(shape)
    if kind == "Tuple":
        exact_keys(name, fields, {"type", "spaces"})
        parts = fields["spaces"]
        if not isinstance(parts, list) or not parts:
            raise InvalidModelFile(f"{name}.spaces must be a non-empty list")
        # Only Discrete parts are read, so nesting cannot recurse.
        return spaces.Tuple([_discrete_from_json(sub, f"{name}.spaces[{i}]") for i, sub in enumerate(parts)])
    if kind == "TileSpace":
        exact_keys(name, fields, {"type", "n_tilings", "tiles_per_tiling"})
        return TileSpace(
            file_int(f"{name}.n_tilings", fields["n_tilings"], low=1),
            file_int(f"{name}.tiles_per_tiling", fields["tiles_per_tiling"], low=1),
        )
    raise InvalidModelFile(f"{name} has an unsupported space type {shown(kind, 80)}")


def _discrete_from_json(data: Any, name: str) -> spaces.Discrete:
    fields = file_object(data, name)
    if fields.get("type") != "Discrete":
        raise InvalidModelFile(f"{name} must be a Discrete space, got type {shown(fields.get('type'), 80)}")
    exact_keys(name, fields, {"type", "n", "start", "dtype"})
    n = file_int(f"{name}.n", fields["n"], low=1)
    start = file_int(f"{name}.start", fields["start"])
    dtype = file_integer_dtype(f"{name}.dtype", fields["dtype"])
    _check_fits(name, start, n, dtype)
    return spaces.Discrete(n, start=start, dtype=dtype)


def _check_fits(name: str, start: int, n: int, dtype: np.dtype) -> None:
    # Gymnasium stores n, start and the largest value in the space's dtype.
    bounds = np.iinfo(dtype)
    if start < bounds.min or start + n - 1 > bounds.max or n > bounds.max:
        raise InvalidModelFile(f"{name}: values {start}..{start + n - 1} do not fit its dtype {dtype}")


# ==================================================================== observations
def observation_to_json(observation: Any) -> list[list[int]]:
    """A VecEnv observation (one per env) as one list of ints per component.

    :param observation: the batch of observations, an array or a tuple of arrays
    """
    if isinstance(observation, tuple):
        return [np.asarray(part).tolist() for part in observation]
    array = np.asarray(observation)
    if array.ndim > 2:  # MultiBinary of a shape: one component per bit
        array = array.reshape(len(array), -1)
    return [array.tolist()] if array.ndim == 1 else array.T.tolist()


def observation_from_json(name: str, value: Any, space: spaces.Space, n_envs: int) -> Any:
    """Rebuild :func:`observation_to_json`'s output, checking each value lies in ``space``.

    :param name: the field's name
    :param value: the stored value
    :param space: the observation space
    :param n_envs: the number of observations each component must hold
    :return: the batch, as the VecEnv gives it
    """
    if not isinstance(value, list) or not value:
        raise InvalidModelFile(f"{name} must be a non-empty list of components")
    components = [
        np.asarray(file_int_list(f"{name}[{i}]", part), dtype=np.int64) for i, part in enumerate(value)
    ]
    if {len(part) for part in components} != {n_envs}:
        raise InvalidModelFile(f"{name} must hold one observation per env ({n_envs}) in every component")
    if isinstance(space, spaces.Tuple):
        observation: Any = tuple(components)
    elif isinstance(space, spaces.Discrete):
        observation = components[0]
    elif isinstance(space, spaces.MultiBinary):
        observation = np.stack(components, axis=1).reshape(n_envs, *space.shape).astype(space.dtype)
    else:
        observation = np.stack(components, axis=1)
    low, high = _component_bounds(space)
    if len(components) != len(low):
        raise InvalidModelFile(
            f"{name} has {len(components)} components, the observation space has {len(low)}"
        )
    for i, part in enumerate(components):
        if np.any(part < low[i]) or np.any(part >= high[i]):
            raise InvalidModelFile(f"{name} holds values outside {space}")
    return observation


def _component_bounds(space: spaces.Space) -> tuple[list[int], list[int]]:
    if isinstance(space, spaces.Discrete):
        return [int(space.start)], [int(space.start + space.n)]
    if isinstance(space, spaces.MultiDiscrete):
        return space.start.tolist(), (space.start + space.nvec).tolist()
    if isinstance(space, TileSpace):
        return [0] * space.n_tilings, [space.tiles_per_tiling] * space.n_tilings
    if isinstance(space, spaces.MultiBinary):
        return [0] * math.prod(space.shape), [2] * math.prod(space.shape)
    parts = space.spaces  # type: ignore[attr-defined]
    return [int(p.start) for p in parts], [int(p.start + p.n) for p in parts]
