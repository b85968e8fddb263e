"""The one route from observations to table rows: :class:`ObservationRows`.

``predict`` and the vector path read rows as numpy arrays (:meth:`ObservationRows.index`); the SB3
path reads them as Python lists (:meth:`ObservationRows.rows`, and :meth:`ObservationRows.one_env`
for SB3's usual single env), which is far faster for a few envs. Both check every value and name
what is wrong. Raw floating-point observations of the env before its discretizer or tile coder
are encoded first, so that ``predict(gym.make(env_id).reset()[0])`` works.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from operator import add
from typing import Any

import numpy as np
from gymnasium import spaces

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.table_spaces import observation_sizes, space_parts
from tabular_sb3.common.tile_coding import TileCoder, TileSpace

__all__ = ["ObservationRows"]

# Up to this many rows, a single env's batches of one row are built once.
_PREBUILT_ROWS = 4_096


class ObservationRows:
    """Each observation's active rows of the table: one on a grid, one per tiling under tile coding.

    A slotted object of its own: the SB3 path reads its constants at every step, and every
    attribute read on the policy (a torch ``Module``) takes ``Module``'s slow path.

    :param observation_space: the table's observation space
    :param action_space: the table's action space

    >>> route = ObservationRows(spaces.MultiDiscrete([3, 4]), spaces.Discrete(2))
    >>> route.rows(np.array([[1, 2], [2, 3]])), route.index(np.array([1, 2]))[0].tolist()
    ([[6], [11]], [6])
    """

    __slots__ = (
        "_batch_of",
        "_low",
        "_n_states",
        "_offset_list",
        "_offsets",
        "_parts",
        "_single",
        "_space",
        "_strides",
        "_tiles",
        "_values",
        "encoder",
        "raw_width",
        "tiled",
    )

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        sizes = observation_sizes(observation_space, action_space)
        self._space = observation_space
        self.tiled = isinstance(observation_space, TileSpace)
        self._parts = [] if self.tiled else space_parts(observation_space) or []
        # Row-major strides turn an observation's components into one row number.
        self._strides = np.array([math.prod(sizes[i + 1 :]) for i in range(len(self._parts))], dtype=np.int64)
        self._n_states = math.prod(sizes)
        # Under tile coding, tiling t's tile k is row t * tiles_per_tiling + k.
        self._offsets = (
            np.arange(sizes[0], dtype=np.int64) * sizes[1] if self.tiled else np.zeros(1, np.int64)
        )
        self._offset_list: list[int] | None = self._offsets.tolist() if self.tiled else None
        self._tiles = sizes[1] if self.tiled else 0
        self._single = isinstance(observation_space, spaces.Discrete)
        self._low = int(self._parts[0].start) if self._single else 0
        self._values = range(self._low, self._low + self._n_states)  # a Discrete space's values
        # SB3's usual single env on a small grid: each value's batch of one, built once.
        small = self._single and self._n_states <= _PREBUILT_ROWS
        self._batch_of = {self._low + row: [[row]] for row in range(self._n_states)} if small else {}
        #: ``encoder(batch) -> encoded batch`` for raw observations (None: they must be encoded).
        self.encoder: Callable[[np.ndarray], np.ndarray] | None = None
        #: The width of a raw observation the :attr:`encoder` takes.
        self.raw_width: int | None = None

    def encode_with(self, source: Discretizer | TileCoder | None) -> None:
        """Encode raw observations with a copy of ``source`` (None: take encoded ones only).

        A copy, so that predicting never touches the training env's clip counts.

        :param source: the model's tile coder or discretizer
        """
        self.raw_width = None if source is None else source.n_dims
        self.encoder = None
        if source is None:
            return
        copy = type(source).from_config(source.config())
        if isinstance(copy, TileCoder):
            self.encoder = copy.encode_batch
        else:
            self.encoder = (
                copy.indices_batch if isinstance(self._space, spaces.MultiDiscrete) else copy.index_batch
            )

    @property
    def is_identity(self) -> bool:
        """Whether an observation is its own row (a ``Discrete`` space starting at 0)."""
        return self._single and self._low == 0

    # ------------------------------------------------------------------ numpy rows
    def index(self, observation: Any) -> tuple[np.ndarray, bool]:
        """The rows of one observation or a batch, checking every value.

        :param observation: one observation or a batch, as a Gymnasium env or a VecEnv gives them
        :return: the rows (shape ``(batch,)``, or ``(batch, n_tilings)`` under tile coding) and
            whether the input was a batch
        """
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            raise ValueError(
                "You have passed a tuple to the predict() function instead of a Numpy array or a Dict. "
                "You are probably mixing Gym API with SB3 VecEnv API: `obs, info = env.reset()` (Gym) "
                "vs `obs = vec_env.reset()` (SB3 VecEnv). The observation is an (obs, info) pair: "
                "pass only obs"
            )
        observation = self._encode(observation)
        if self.tiled:
            return self._tile_rows(observation)
        components, vectorized = self._components(observation)
        index = np.zeros(components[0].shape, dtype=np.int64)
        for position, (values, part) in enumerate(zip(components, self._parts, strict=True)):
            offset = values - int(part.start)
            bad = (offset < 0) | (offset >= part.n)
            if bad.any():
                where = f" (component {position})" if len(self._parts) > 1 else ""
                raise ValueError(f"observation {values[bad][0]}{where} is out of range for {self._space}")
            index += offset * self._strides[position]
        return index, vectorized

    def _tile_rows(self, observation: Any) -> tuple[np.ndarray, bool]:
        array = _integer_array(observation)
        n_tilings = len(self._offsets)
        if array.shape == (n_tilings,):
            array, vectorized = array.reshape(1, n_tilings), False
        elif array.ndim == 2 and array.shape[1] == n_tilings:
            vectorized = True
        else:
            raise ValueError(
                f"observation must have shape ({n_tilings},) or (batch, {n_tilings}) for "
                f"{self._space}, got {array.shape}"
            )
        bad = (array < 0) | (array >= self._tiles)
        if bad.any():
            raise ValueError(f"observation {array[bad][0]} is out of range for {self._space}")
        return array + self._offsets, vectorized

    def _encode(self, observation: Any) -> Any:
        """Raw floating-point observations through the :attr:`encoder`; anything else as given."""
        if self.encoder is None or isinstance(observation, tuple):
            return observation
        try:
            array = np.asarray(observation)
        except ValueError:
            return observation
        if array.dtype.kind != "f":
            return observation
        width = self.raw_width
        if array.shape[-1:] != (width,) or array.ndim not in (1, 2):
            raise ValueError(
                f"a floating-point observation is a raw one of the env before its discretizer or tile "
                f"coder, of shape ({width},) or (batch, {width}); got shape {array.shape}"
            )
        encoded = self.encoder(array.reshape(1, -1) if array.ndim == 1 else array)
        return encoded[0] if array.ndim == 1 else encoded

    def _components(self, observation: Any) -> tuple[list[np.ndarray], bool]:
        """Split an observation into one integer array per component, each of shape (batch,)."""
        space = self._space
        if isinstance(space, spaces.Tuple):
            if not isinstance(observation, (tuple, list)) or len(observation) != len(space.spaces):
                raise ValueError(
                    f"observation must be a tuple of {len(space.spaces)} values for {space}, "
                    f"got {observation!r}"
                )
            arrays = [_integer_array(value) for value in observation]
            ndims = {array.ndim for array in arrays}
            if ndims == {0}:
                return [array.reshape(1) for array in arrays], False
            lengths = {len(array) for array in arrays if array.ndim == 1}
            if ndims != {1} or len(lengths) != 1:
                raise ValueError(
                    f"observation components must all be scalars or 1-D arrays of one length for {space}"
                )
            return arrays, True
        array = _integer_array(observation)
        if isinstance(space, spaces.Discrete):
            if array.ndim > 1:
                raise ValueError(
                    f"observation must be a scalar or a 1-D batch for {space}, got shape {array.shape}"
                )
            return [array.reshape(-1)], array.ndim == 1
        width = len(self._parts)
        if isinstance(space, spaces.MultiBinary) and array.shape[-len(space.shape) :] == space.shape:
            # Each observation, of the space's shape, is one row of 2 ** n: flatten its bits.
            array = array.reshape(-1, width) if array.ndim > len(space.shape) else array.reshape(width)
        if array.shape == (width,):
            return list(array.reshape(1, width).T), False
        if array.ndim == 2 and array.shape[1] == width:
            return list(array.T), True
        raise ValueError(
            f"observation must have shape ({width},) or (batch, {width}) for {space}, got {array.shape}"
        )

    # ------------------------------------------------------------------ list rows
    def rows(self, observation: Any) -> list[list[int]]:
        """The active rows of each observation of a batch, as lists (the SB3 path's form).

        A batch of integers, as a VecEnv gives them, is read and checked in Python; anything
        else goes through :meth:`index`, which names what is wrong with it.

        :param observation: a batch of observations, or one observation
        :return: one list of rows per observation (one element for a single observation)
        """
        if self._single and type(observation) is np.ndarray and observation.size == 1:
            value = observation.item()  # a float or bool is no int here
            if type(value) is int and value in self._values:
                return [[value - self._low]]
        if type(observation) is np.ndarray and observation.dtype.kind in "iu":
            values: list[Any] = observation.tolist()
            if self._single and observation.ndim == 1:
                low = self._low
                if values and low <= min(values) and max(values) < low + self._n_states:
                    return [[value - low] for value in values]
            elif self._offset_list is not None and observation.ndim == 2 and values:
                offsets = self._offset_list
                if (
                    len(values[0]) == len(offsets)
                    and min(map(min, values)) >= 0
                    and max(map(max, values)) < self._tiles
                ):
                    return [list(map(add, v, offsets)) for v in values]  # tile + its tiling's offset
        rows, _ = self.index(observation)
        return rows.reshape(len(rows), -1).tolist()

    def one_env(self, observation: Any) -> list[list[int]]:
        """:meth:`rows` of a VecEnv's batch of one observation, SB3's usual single env.

        On a small Discrete space the batch is a prebuilt one, which the caller must not change.

        :param observation: a batch of one observation
        """
        if self._batch_of:
            try:
                value = observation.item()
            except (AttributeError, ValueError):  # not an array of one: rows() names what is wrong
                return self.rows(observation)
            if type(value) is int:  # a float or bool is no int here
                batch = self._batch_of.get(value)
                if batch is not None:
                    return batch
        return self.rows(observation)


def _integer_array(value: Any) -> np.ndarray:
    """``value`` as an int64 array, refusing floats, bools and non-numbers with a ``TypeError``."""
    array = np.asarray(value)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"observation must hold integers, got {array.dtype} values {value!r}")
    return array.astype(np.int64, copy=False)
