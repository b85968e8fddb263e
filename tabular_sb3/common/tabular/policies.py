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

from tabular_sb3.common.checks import (
    DEFAULT_MAX_TABLE_BYTES,
    check_positive_int,
    check_table,
    check_table_size,
)
from tabular_sb3.common.table_spaces import observation_sizes
from tabular_sb3.common.tabular.model_file import write_policy_file
from tabular_sb3.common.tabular.model_load import read_policy_file
from tabular_sb3.common.tabular.rows import ObservationRows
from tabular_sb3.common.tile_coding import TileSpace

__all__ = ["TabularPolicy"]


_DTYPES = {"float64": np.float64, "float32": np.float32}


class TabularPolicy(BasePolicy):
    """A table of action values, with one row per discrete observation and one column per action.

    ``q_table`` has the shape ``(*observation_sizes, n_actions)``: ``(n, A)`` for ``Discrete(n)``,
    ``(n1, ..., nk, A)`` for ``MultiDiscrete([n1, ..., nk])`` or a ``Tuple`` of ``Discrete``. The
    greedy action is the argmax of a row; ties go to the lowest action index, as ``numpy.argmax``.

    Under tile coding (a :class:`~tabular_sb3.common.tile_coding.TileSpace`), ``q_table`` has the shape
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
        self.observation_sizes = sizes
        #: Rows of ``q_rows``: one per grid cell, or one per (tiling, tile).
        self.n_states = math.prod(sizes)
        self.n_actions = int(action_space.n)  # type: ignore[attr-defined]
        self.action_start = int(action_space.start)  # type: ignore[attr-defined]
        shape = (*sizes, self.n_actions)
        check_table_size(shape, _DTYPES[dtype], max_table_bytes)
        self.q_table = np.zeros(shape, dtype=_DTYPES[dtype])
        self.visits = np.zeros(shape, dtype=np.int64)
        #: The route from observations to rows, for ``predict`` and both learn loops.
        self.rows = ObservationRows(observation_space, action_space)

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
        return self.rows.index(observation)[1]

    def obs_to_index(self, observation: Any) -> tuple[np.ndarray, bool]:
        """Map observations to rows of ``q_rows``, checking every value (:class:`ObservationRows`).

        :param observation: one observation or a batch, as a Gymnasium env or a VecEnv gives them
        :return: the rows (``(batch,)``, or ``(batch, n_tilings)`` under tile coding) and whether
            the input was a batch
        """
        return self.rows.index(observation)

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
        rows, _ = self.rows.index(np.asarray(observation))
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
        rows, vectorized = self.rows.index(observation)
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
        write_policy_file(path, self)

    @classmethod
    def load(
        cls, path: str | pathlib.Path | io.BufferedIOBase, device: th.device | str = "auto"
    ) -> TabularPolicy:
        """Load a policy written by :meth:`save`.

        :param path: a path or a readable binary file object
        :param device: accepted for SB3's signature; tables live in numpy on the CPU
        :return: the policy
        """
        arguments, arrays = read_policy_file(path)
        policy = cls(**arguments)
        policy.set_arrays(arrays)
        return policy

    def set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Install a table and visit counts (either may be left out), checking shape, dtype and values.

        :param arrays: ``q_table`` and/or ``visits``
        :raises ValueError: naming the array that is wrong; nothing is installed then
        """
        expected = {"q_table": (self.q_table, self.q_table.dtype.name), "visits": (self.visits, "int64")}
        for name, array in arrays.items():
            check_table(name, array, expected[name][0].shape, expected[name][1])
        for name, array in arrays.items():
            expected[name][0][...] = array
