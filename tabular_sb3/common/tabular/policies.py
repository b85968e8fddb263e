"""The Q-table policy: the table itself, how observations index it, and the greedy action."""

from __future__ import annotations

import io
import math
import pathlib
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from tabular_sb3.common.archive import read_archive, write_archive
from tabular_sb3.common.checks import DEFAULT_MAX_TABLE_BYTES, check_positive_int, check_table_size
from tabular_sb3.common.spaces import space_to_json
from tabular_sb3.common.table_file import policy_arguments_from_data, policy_limits
from tabular_sb3.common.tile_coding import TileSpace
from tabular_sb3.tabular_q.feature_rows import FeatureRows
from tabular_sb3.tabular_q.table_spaces import check_spaces, observation_sizes, space_parts, table_shape

__all__ = ["DEFAULT_MAX_TABLE_BYTES", "TabularPolicy", "check_spaces", "check_table_size", "table_shape"]


_DTYPES = {"float64": np.float64, "float32": np.float32}


class TabularPolicy(BasePolicy):
    """A table of action values, with one row per discrete observation and one column per action.

    ``q_table`` has the shape ``(*observation_sizes, n_actions)``: ``(n, A)`` for ``Discrete(n)``,
    ``(n1, ..., nk, A)`` for ``MultiDiscrete([n1, ..., nk])`` or a ``Tuple`` of ``Discrete``. The
    greedy action is the argmax of a row; ties go to the lowest action index, as ``numpy.argmax``.

    Under tile coding (a :class:`~tabular_sb3.tile_coding.TileSpace`), ``q_table`` has the shape
    ``(n_tilings, tiles_per_tiling, n_actions)`` and holds weights: an observation activates one
    row per tiling, and its action values are the sum of those rows (see :meth:`values`).

    :param observation_space: a ``Discrete``, 1-D ``MultiDiscrete`` or ``Tuple`` of ``Discrete`` space
    :param action_space: a ``Discrete`` space
    :param lr_schedule: accepted for SB3's policy signature; a table has no optimizer to use it
    :param dtype: the table's dtype, ``"float64"`` (default) or ``"float32"``
    :param max_table_bytes: refuse tables (with their visit counts) larger than this many bytes

    >>> from gymnasium import spaces
    >>> policy = TabularPolicy(spaces.Discrete(3), spaces.Discrete(2))
    >>> policy.q_table[1] = [0.0, 1.0]
    >>> policy.predict(np.array([0, 1]))[0]
    array([0, 1])
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Any = None,
        dtype: str = "float64",
        max_table_bytes: int = DEFAULT_MAX_TABLE_BYTES,
    ) -> None:
        sizes = observation_sizes(observation_space, action_space)
        if dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {sorted(_DTYPES)}, got {dtype!r}")
        check_positive_int("max_table_bytes", max_table_bytes)
        super().__init__(observation_space, action_space)
        self.dtype = dtype
        self.max_table_bytes = max_table_bytes
        self.tiled = isinstance(observation_space, TileSpace)
        parts = [] if self.tiled else space_parts(observation_space) or []
        self._parts = parts
        self.observation_sizes = sizes
        self._starts = np.array([int(part.start) for part in parts] or [0], dtype=np.int64)
        # Row-major strides turn an observation's components into one row number.
        self._strides = np.array(
            [math.prod(self.observation_sizes[i + 1 :]) for i in range(len(parts))], dtype=np.int64
        )
        # Rows of q_rows: one per grid cell, or one per (tiling, tile).
        self.n_states = math.prod(self.observation_sizes)
        # Under tile coding, tiling t's tile k is row t * tiles_per_tiling + k.
        self._tile_offsets = (
            np.arange(sizes[0], dtype=np.int64) * sizes[1] if self.tiled else np.zeros(1, dtype=np.int64)
        )
        self._tile_offset_list: list[int] = self._tile_offsets.tolist()
        self.n_actions = int(action_space.n)  # type: ignore[attr-defined]
        self.action_start = int(action_space.start)  # type: ignore[attr-defined]
        shape = (*self.observation_sizes, self.n_actions)
        check_table_size(shape, _DTYPES[dtype], max_table_bytes)
        self.q_table = np.zeros(shape, dtype=_DTYPES[dtype])
        self.visits = np.zeros(shape, dtype=np.int64)
        # The learn loop's fast path: a single Discrete component needs no numpy arithmetic.
        self._single_discrete = isinstance(observation_space, spaces.Discrete)
        self._first_start = int(self._starts[0])
        #: Whether an observation is its own table row (a Discrete space starting at 0).
        self.rows_are_observations = self._single_discrete and self._first_start == 0
        #: The learn loop's form of the observation-to-rows route.
        self.row_lists = FeatureRows(self)
        #: ``encoder(batch) -> encoded batch`` for raw observations of the env before its
        #: discretizer or tile coder, so that ``predict(gym.make(env_id).reset()[0])`` works; set
        #: by the model (None: observations must be encoded already).
        self.encoder: Any = None
        #: The width of a raw observation the :attr:`encoder` takes.
        self.raw_width: int | None = None

    # ----------------------------------------------------------------- table views
    @property
    def q_rows(self) -> np.ndarray:
        """The table as a ``(n_states, n_actions)`` view that shares memory with ``q_table``."""
        return self.q_table.reshape(self.n_states, self.n_actions)

    def set_q_table(self, table: np.ndarray) -> None:
        """Copy ``table`` into the policy's table, in place, after checking its shape and values.

        :param table: an array of the same shape as ``q_table``
        """
        table = np.asarray(table)
        if table.shape != self.q_table.shape:
            raise ValueError(f"q_table must have shape {self.q_table.shape}, got {table.shape}")
        if not np.issubdtype(table.dtype, np.floating) and not np.issubdtype(table.dtype, np.integer):
            raise TypeError(f"q_table must hold real numbers, got dtype {table.dtype}")
        if not np.all(np.isfinite(table)):
            raise ValueError("q_table holds NaN or inf")
        self.q_table[...] = table

    # ------------------------------------------------------------ observation → row
    def is_vectorized_observation(self, observation: Any) -> bool:
        """Whether ``observation`` is a batch (True) or a single observation (False)."""
        return self.obs_to_index(observation)[1]

    def obs_to_index(self, observation: Any) -> tuple[np.ndarray, bool]:
        """Map observations to row numbers of ``q_rows``, checking every value.

        :param observation: one observation or a batch, as a Gymnasium env or a VecEnv gives them
        :return: the row numbers (1-D int64) and whether the input was a batch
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
                raise ValueError(
                    f"observation {values[bad][0]}{where} is out of range for {self.observation_space}"
                )
            index += offset * self._strides[position]
        return index, vectorized

    def _tile_rows(self, observation: Any) -> tuple[np.ndarray, bool]:
        """The active rows of tile-coded observations: shape ``(batch, n_tilings)``."""
        array = _integer_array(observation)
        n_tilings, tiles = self.observation_sizes
        if array.shape == (n_tilings,):
            array, vectorized = array.reshape(1, n_tilings), False
        elif array.ndim == 2 and array.shape[1] == n_tilings:
            vectorized = True
        else:
            raise ValueError(
                f"observation must have shape ({n_tilings},) or (batch, {n_tilings}) for "
                f"{self.observation_space}, got {array.shape}"
            )
        bad = (array < 0) | (array >= tiles)
        if bad.any():
            raise ValueError(f"observation {array[bad][0]} is out of range for {self.observation_space}")
        return array + self._tile_offsets, vectorized

    def feature_rows(self, observation: Any) -> list[list[int]]:
        """:meth:`obs_to_index` as Python lists: each observation's active rows (one on a grid),
        the learn loop's form (:class:`~tabular_sb3.tabular_q.feature_rows.FeatureRows`).

        :param observation: a batch of observations, or one observation
        :return: one list of rows per observation (one element for a single observation)
        """
        return self.row_lists.rows(observation)

    def _encode(self, observation: Any) -> Any:
        """Raw floating-point observations through the :attr:`encoder`; anything else as given.

        Integer observations are already encoded; anything :meth:`obs_to_index` should reject
        with its own message passes as given too.
        """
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
        space = self.observation_space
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

    # ------------------------------------------------------------------ prediction
    def values(self, rows: np.ndarray) -> np.ndarray:
        """The action values of each observation's rows (from :meth:`obs_to_index`): its row, or
        the sum of its active rows under tile coding. Shape ``(batch, n_actions)``."""
        values = self.q_rows[rows]
        return values.sum(axis=1) if self.tiled else values

    def state_values(self, rows: list[int]) -> list[float]:
        """The action values of one state given as its active rows (one on a grid), as a list."""
        return self.q_rows[rows].sum(axis=0).tolist()

    def greedy_actions(self, rows: np.ndarray) -> np.ndarray:
        """The argmax action of each observation (ties to the lowest index), as action-space values."""
        return self.values(rows).argmax(axis=1) + self.action_start

    def _predict(self, observation: Any, deterministic: bool = True) -> th.Tensor:
        rows, _ = self.obs_to_index(np.asarray(observation))
        return th.as_tensor(self.greedy_actions(rows))

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action for each observation; a table policy is deterministic.

        :param observation: one observation or a batch
        :param state: unused (no recurrent state), returned as given
        :param episode_start: unused
        :param deterministic: unused: the policy is greedy; exploration lives in ``TabularQ.predict``
        :return: the actions (an array of shape ``()`` for one observation, as DQN's) and ``state``
        """
        rows, vectorized = self.obs_to_index(observation)
        actions = self.greedy_actions(rows)
        return (actions if vectorized else actions.reshape(())), state

    # -------------------------------------------------------------- save and load
    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "dtype": self.dtype,
            "max_table_bytes": self.max_table_bytes,
        }

    def save(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Save the table and its spaces to a zip file (JSON and ``.npy``, nothing pickled).

        :param path: a path or a writable binary file object
        """
        data = {
            "observation_space": space_to_json(self.observation_space),
            "action_space": space_to_json(self.action_space),
            "dtype": self.dtype,
            "max_table_bytes": self.max_table_bytes,
        }
        write_archive(path, data, {"q_table": self.q_table, "visits": self.visits}, kind="policy")

    @classmethod
    def load(
        cls, path: str | pathlib.Path | io.BufferedIOBase, device: th.device | str = "auto"
    ) -> TabularPolicy:
        """Load a policy written by :meth:`save`.

        :param path: a path or a readable binary file object
        :param device: accepted for SB3's signature; tables live in numpy on the CPU
        :return: the policy
        """
        data, arrays = read_archive(path, "policy", lambda data: policy_limits(data, table_shape))
        policy = cls(**policy_arguments_from_data(data, arrays, table_shape))
        policy.set_arrays(arrays)
        return policy

    def set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Install a loaded table and visit counts, checking shape, dtype and values."""
        for name, expected in (("q_table", self.q_table), ("visits", self.visits)):
            array = arrays[name]
            if array.shape != expected.shape:
                raise ValueError(
                    f"{name} has shape {array.shape} but the stored spaces need {expected.shape}"
                )
            if array.dtype != expected.dtype:
                raise ValueError(f"{name} has dtype {array.dtype}, expected {expected.dtype}")
        if not np.all(np.isfinite(arrays["q_table"])):
            raise ValueError("q_table holds NaN or inf")
        if np.any(arrays["visits"] < 0):
            raise ValueError("visits holds negative counts")
        self.q_table[...] = arrays["q_table"]
        self.visits[...] = arrays["visits"]


def _integer_array(value: Any) -> np.ndarray:
    """``value`` as an int64 array, refusing floats, bools and non-numbers with a ``TypeError``."""
    array = np.asarray(value)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"observation must hold integers, got {array.dtype} values {value!r}")
    return array.astype(np.int64, copy=False)
