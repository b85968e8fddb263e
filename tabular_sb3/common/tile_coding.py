"""Tile coding: several offset grids over a continuous space, as a representation of its own.

A tiling is a grid of ``tiles`` intervals per dimension over ``[low, high]``, plus one tile per
dimension so that a shifted grid still covers the space. ``n_tilings`` tilings are offset from each
other by fractions of a tile width, along Sutton and Barto's asymmetric displacement vector
``(1, 3, 5, ...)`` (Reinforcement Learning: An Introduction, 2nd ed., section 9.5.4): tiling ``t``
is shifted by ``(t * (2 d + 1) mod n_tilings) / n_tilings`` tile widths in dimension ``d``.

An observation becomes the index of its tile in each tiling: an int64 array of shape
``(n_tilings,)`` in a :class:`TileSpace`. That space is not a ``MultiDiscrete``, so a tile-coded
observation can never be taken for a grid cell. ``TabularQ`` then holds one weight per (tiling,
tile, action), ``q_table[t, tile, a]``, and ``Q(s, a) = sum_t q_table[t, tile_t(s), a]``; each
update moves every active weight by ``learning_rate / n_tilings`` times the TD error, so that
``Q(s, a)`` itself moves by ``learning_rate`` times the TD error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tabular_sb3.common.checks import DEFAULT_MAX_TABLE_BYTES, check_int, check_positive_int, is_int, shown
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.wrappers import find_wrapper_attribute

__all__ = ["TileCoder", "TileCoding", "TileSpace"]

_CONFIG_FORMAT = "tabular_sb3.TileCoder"


class TileSpace(spaces.Space[np.ndarray]):
    """The tile-coded observation space: one tile index per tiling.

    :param n_tilings: the number of tilings
    :param tiles_per_tiling: the number of tiles in each tiling
    :param seed: the seed of the space's sampler

    >>> space = TileSpace(n_tilings=8, tiles_per_tiling=81)
    >>> space.contains(np.zeros(8, dtype=np.int64)), space.shape
    (True, (8,))
    """

    def __init__(self, n_tilings: int, tiles_per_tiling: int, seed: int | None = None) -> None:
        self.n_tilings = check_positive_int("n_tilings", n_tilings)
        self.tiles_per_tiling = check_positive_int("tiles_per_tiling", tiles_per_tiling)
        super().__init__(shape=(self.n_tilings,), dtype=np.int64, seed=seed)

    @property
    def is_np_flattenable(self) -> bool:
        """True: a tile-coded observation flattens to its ``n_tilings`` indices."""
        return True

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        """A uniformly random tile index per tiling, from the space's own generator.

        :param mask: ignored (accepted for Gymnasium's signature)
        :param probability: ignored (accepted for Gymnasium's signature)
        :return: an int64 array of shape ``(n_tilings,)``
        """
        return self.np_random.integers(self.tiles_per_tiling, size=self.n_tilings, dtype=np.int64)

    def contains(self, x: Any) -> bool:
        """Whether ``x`` is an integer array of shape ``(n_tilings,)`` with every index in range.

        :param x: the candidate observation
        """
        array = np.asarray(x)
        return bool(
            array.shape == self.shape
            and np.issubdtype(array.dtype, np.integer)
            and np.all((array >= 0) & (array < self.tiles_per_tiling))
        )

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, TileSpace)
            and other.n_tilings == self.n_tilings
            and other.tiles_per_tiling == self.tiles_per_tiling
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"TileSpace(n_tilings={self.n_tilings}, tiles_per_tiling={self.tiles_per_tiling})"


class TileCoder:
    """Maps a continuous observation to one tile index per tiling (env-free, picklable).

    :param low: the lower bound of each dimension (finite)
    :param high: the upper bound of each dimension (finite)
    :param tiles: intervals per dimension in each tiling, an int or one per dimension
    :param n_tilings: the number of offset tilings
    :param max_table_bytes: refuse a coder whose smallest table (one action) would exceed this many
        bytes, as ``TabularQ``'s ``policy_kwargs["max_table_bytes"]`` does (default: the same 1 GiB)

    Two tilings of 2 intervals over [0, 1]: tiling 1 is shifted by half a tile width.

    >>> coder = TileCoder(low=[0.0], high=[1.0], tiles=2, n_tilings=2)
    >>> coder.tiles_per_tiling, coder.encode([0.2]), coder.encode([0.3])
    (3, [0, 0], [0, 1])
    """

    def __init__(
        self,
        low: Sequence[float],
        high: Sequence[float],
        tiles: int | Sequence[int],
        n_tilings: int,
        max_table_bytes: int | None = None,
    ) -> None:
        bounds = Discretizer(1, low, high)  # checks the bounds: finite, one per dimension, low < high
        self.low = list(bounds.low)
        self.high = list(bounds.high)
        n_dims = len(self.low)
        self.n_tilings = check_positive_int("n_tilings", n_tilings)
        self.tiles = _tile_counts(tiles, n_dims)
        # Each tiling has one more tile per dimension, so that its shifted grid covers [low, high].
        self.tiles_per_tiling = math.prod(n + 1 for n in self.tiles)
        # Before the offsets below, which take time and memory in proportion to n_tilings.
        _check_table_size(self.tiles, self.n_tilings, self.tiles_per_tiling, max_table_bytes)
        self._scale = [n / (hi - lo) for n, lo, hi in zip(self.tiles, self.low, self.high, strict=True)]
        self._offsets = [
            [(t * (2 * d + 1) % self.n_tilings) / self.n_tilings for d in range(n_dims)]
            for t in range(self.n_tilings)
        ]
        self._strides = [math.prod(n + 1 for n in self.tiles[d + 1 :]) for d in range(n_dims)]
        self.clip_counts = np.zeros(n_dims, dtype=np.int64)

    @property
    def n_dims(self) -> int:
        """The number of dimensions of the observations."""
        return len(self.low)

    @property
    def space(self) -> TileSpace:
        """The observation space of the tile indices."""
        return TileSpace(self.n_tilings, self.tiles_per_tiling)

    def encode(self, observation: Any) -> list[int]:
        """The tile index of ``observation`` in each tiling.

        Values outside ``[low, high]`` (``±inf`` included) clip to the edge and are counted in
        ``clip_counts``; NaN raises a ``ValueError`` naming the dimension.

        :param observation: one observation, a sequence of ``n_dims`` numbers
        :return: ``n_tilings`` tile indices
        """
        values = observation.tolist() if isinstance(observation, np.ndarray) else list(observation)
        if len(values) != self.n_dims:
            raise ValueError(f"observation must have {self.n_dims} values, got {len(values)}")
        scaled = []
        for d, value in enumerate(values):
            if value != value:
                raise ValueError(f"observation[{d}] is NaN")
            lo, hi = self.low[d], self.high[d]
            if value < lo or value > hi:
                self.clip_counts[d] += 1
                value = lo if value < lo else hi
            scaled.append((value - lo) * self._scale[d])
        indices = []
        for offsets in self._offsets:
            index = 0
            for u, offset, stride in zip(scaled, offsets, self._strides, strict=True):
                index += int(u + offset) * stride
            indices.append(index)
        return indices

    def encode_batch(self, observations: Any) -> np.ndarray:
        """:meth:`encode` for a batch, vectorized: shape ``(batch, n_tilings)``, int64."""
        batch = np.asarray(observations, dtype=np.float64)
        if batch.ndim != 2 or batch.shape[1] != self.n_dims:
            raise ValueError(f"observations must have shape (batch, {self.n_dims}), got {batch.shape}")
        nan = np.isnan(batch)
        if nan.any():
            raise ValueError(f"observation[{int(np.argwhere(nan)[0][1])}] is NaN")
        low, high = np.array(self.low), np.array(self.high)
        outside = (batch < low) | (batch > high)
        self.clip_counts += outside.sum(axis=0)
        scaled = (np.clip(batch, low, high) - low) * np.array(self._scale)
        cells = np.floor(scaled[:, None, :] + np.array(self._offsets)[None, :, :]).astype(np.int64)
        return cells @ np.array(self._strides, dtype=np.int64)

    def config(self) -> dict[str, Any]:
        """A plain-JSON description that :meth:`from_config` rebuilds."""
        return {
            "format": _CONFIG_FORMAT,
            "low": list(self.low),
            "high": list(self.high),
            "tiles": list(self.tiles),
            "n_tilings": self.n_tilings,
        }

    @classmethod
    def from_config(cls, config: Mapping[str, Any], max_table_bytes: int | None = None) -> TileCoder:
        """Rebuild a coder from :meth:`config`, checking every field (``ValueError``).

        :param config: the mapping :meth:`config` returned (for instance after a JSON round trip)
        :param max_table_bytes: the table-size limit, as for the constructor
        :return: the coder
        """
        expected = {"format", "low", "high", "tiles", "n_tilings"}
        if not isinstance(config, Mapping) or set(config) != expected or config["format"] != _CONFIG_FORMAT:
            raise ValueError(
                f"a TileCoder config must have the keys {sorted(expected)} and format {_CONFIG_FORMAT!r}"
            )
        try:
            return cls(config["low"], config["high"], config["tiles"], config["n_tilings"], max_table_bytes)
        except (TypeError, ValueError) as error:
            raise ValueError(f"invalid TileCoder config: {error}") from None

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TileCoder) and other.config() == self.config()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"TileCoder(tiles={self.tiles}, n_tilings={self.n_tilings}, low={self.low}, high={self.high})"


class TileCoding(gym.ObservationWrapper[np.ndarray, Any, Any], gym.utils.RecordConstructorArgs):
    """Tile-code a ``Box`` observation: ``n_tilings`` offset grids of ``tiles`` intervals each.

    :param env: an env with a ``Box`` observation space
    :param tiles: intervals per dimension in each tiling, an int or one per dimension
    :param n_tilings: the number of offset tilings
    :param low: finite lower bounds replacing the box's (required where it is infinite)
    :param high: finite upper bounds replacing the box's (required where it is infinite)
    :param max_table_bytes: the table-size limit the coder is checked against (see :class:`TileCoder`)

    >>> env = TileCoding(gym.make("MountainCar-v0"), tiles=8, n_tilings=8)
    >>> env.observation_space
    TileSpace(n_tilings=8, tiles_per_tiling=81)
    >>> obs, _ = env.reset(seed=0)
    >>> obs.shape
    (8,)
    """

    def __init__(
        self,
        env: gym.Env,
        tiles: int | Sequence[int],
        n_tilings: int,
        *,
        low: Any = None,
        high: Any = None,
        max_table_bytes: int | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, tiles=tiles, n_tilings=n_tilings, low=low, high=high)
        gym.ObservationWrapper.__init__(self, env)
        if not isinstance(env.observation_space, spaces.Box):
            raise TypeError(f"TileCoding needs a Box observation space, got {env.observation_space}")
        bounds = Discretizer.from_box(env.observation_space, 1, low=low, high=high)
        self.tile_coder = TileCoder(list(bounds.low), list(bounds.high), tiles, n_tilings, max_table_bytes)
        self.observation_space = self.tile_coder.space

    @property
    def clip_counts(self) -> np.ndarray:
        """Per-dimension number of values clipped so far."""
        return self.tile_coder.clip_counts

    def observation(self, observation: Any) -> np.ndarray:
        """The tile index of ``observation`` in each tiling, an int64 array of shape ``(n_tilings,)``.

        :param observation: a Box observation; out-of-range values are clipped and counted.
        :raises ValueError: if a value is NaN.
        """
        return np.array(self.tile_coder.encode(observation), dtype=np.int64)

    def config(self) -> dict[str, Any]:
        """The coder's plain-JSON config, as stored in model files."""
        return self.tile_coder.config()

    @classmethod
    def from_config(
        cls, env: gym.Env, config: Mapping[str, Any], max_table_bytes: int | None = None
    ) -> TileCoding:
        """Wrap ``env`` with the coder :meth:`config` describes.

        :param env: the env to wrap
        :param config: the mapping :meth:`config` returned
        :param max_table_bytes: the table-size limit, as for the constructor
        :return: the wrapped env
        """
        coder = TileCoder.from_config(config, max_table_bytes)
        return cls(
            env, coder.tiles, coder.n_tilings, low=coder.low, high=coder.high, max_table_bytes=max_table_bytes
        )


def find_tile_coder(env: Any) -> TileCoder | None:
    """The :class:`TileCoder` of the first :class:`TileCoding` inside a Gymnasium env or SB3 VecEnv."""
    found = find_wrapper_attribute(env, TileCoding, "tile_coder")
    return found if isinstance(found, TileCoder) else None


def _tile_counts(tiles: Any, n_dims: int) -> list[int]:
    """``tiles`` as one count per dimension: an int for all, or a sequence of one int each."""
    if is_int(tiles):
        return [check_positive_int("tiles", tiles)] * n_dims
    if not isinstance(tiles, (Sequence, np.ndarray)) or isinstance(tiles, (str, bytes)):
        raise TypeError(
            f"tiles must be a positive int or one positive int per dimension, got {type(tiles).__name__} "
            f"{shown(tiles)}"
        )
    counts = list(tiles)
    if len(counts) != n_dims:
        raise ValueError(
            f"tiles must be a positive int or one positive int per dimension ({n_dims}), got "
            f"{len(counts)} values: {shown(tiles)}"
        )
    return [check_positive_int(f"tiles[{d}]", n) for d, n in enumerate(counts)]


def _check_table_size(tiles: list[int], n_tilings: int, tiles_per_tiling: int, limit: int | None) -> None:
    """Refuse a coder whose table, even for one action, would exceed the table-size limit."""
    limit = DEFAULT_MAX_TABLE_BYTES if limit is None else check_int("max_table_bytes", limit, 1)
    # The smallest table TabularQ can build: one action, float32 weights, int64 visit counts.
    size = n_tilings * tiles_per_tiling * (4 + 8)
    if size > limit:
        raise ValueError(
            f"tiles={shown(tiles, 80)} and n_tilings={shown(n_tilings, 40)} give {shown(n_tilings, 40)} x "
            f"{shown(tiles_per_tiling, 40)} weights per action: a table of at least {shown(size, 40)} bytes, "
            f"over the limit of {limit} bytes (max_table_bytes); use fewer tiles or tilings, or raise "
            "max_table_bytes"
        )
