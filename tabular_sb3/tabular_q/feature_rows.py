"""The learn loop's form of the policy's one observation-to-rows route (:class:`FeatureRows`)."""

from __future__ import annotations

from operator import add
from typing import Any

import numpy as np

__all__ = ["FeatureRows"]

# Up to this many rows, a single env's batches of one row are built once.
_PREBUILT_ROWS = 4_096


class FeatureRows:
    """Each observation's active rows of the table, as Python lists (one row on a grid).

    :meth:`TabularPolicy.obs_to_index <tabular_sb3.tabular_q.policies.TabularPolicy.obs_to_index>`
    in the form the learn loop reads. A batch of integers, as a VecEnv gives them, is read and
    checked in Python, far faster than in numpy for a few envs; anything else goes through
    ``obs_to_index``, which names what is wrong with it. The constants live here, on slots,
    because every attribute read on the policy (a torch ``Module``) takes ``Module``'s slow path.

    :param policy: the policy whose rows these are

    >>> import numpy as np
    >>> from gymnasium import spaces
    >>> from tabular_sb3.tabular_q.policies import TabularPolicy
    >>> FeatureRows(TabularPolicy(spaces.Discrete(5), spaces.Discrete(2))).rows(np.array([3]))
    [[3]]
    """

    __slots__ = ("_batch_of", "_low", "_n_states", "_offsets", "_policy", "_single", "_tiles", "_values")

    def __init__(self, policy: Any) -> None:
        self._policy = policy
        self._single = policy._single_discrete
        self._low = policy._first_start
        self._n_states = policy.n_states
        self._values = range(self._low, self._low + self._n_states)  # a Discrete space's values
        # SB3's usual single env on a small grid: each value's batch of one, built once (the loop
        # only reads it) and found by one dict lookup.
        small = self._single and self._n_states <= _PREBUILT_ROWS
        self._batch_of = {self._low + row: [[row]] for row in range(self._n_states)} if small else {}
        self._offsets: list[int] | None = policy._tile_offset_list if policy.tiled else None
        self._tiles = policy.observation_sizes[1] if policy.tiled else 0

    def rows(self, observation: Any) -> list[list[int]]:
        """The active rows of each observation.

        :param observation: a batch of observations, or one observation
        :return: one list of rows per observation (one element for a single observation)
        """
        if self._single and type(observation) is np.ndarray and observation.size == 1:
            value = observation.item()  # SB3's usual single env: a float or bool is no int here
            if type(value) is int and value in self._values:
                return [[value - self._low]]
        if type(observation) is np.ndarray and observation.dtype.kind in "iu":
            values: list[Any] = observation.tolist()
            if self._single and observation.ndim == 1:
                low = self._low
                if values and low <= min(values) and max(values) < low + self._n_states:
                    return [[value - low] for value in values]
            elif self._offsets is not None and observation.ndim == 2 and values:
                offsets = self._offsets
                if (
                    len(values[0]) == len(offsets)
                    and min(map(min, values)) >= 0
                    and max(map(max, values)) < self._tiles
                ):
                    return [list(map(add, v, offsets)) for v in values]  # tile + its tiling's offset
        rows, _ = self._policy.obs_to_index(observation)
        return rows.reshape(len(rows), -1).tolist()

    def rows_one_env(self, observation: Any) -> list[list[int]]:
        """:meth:`rows` of a VecEnv's batch of one observation, as SB3's usual single env gives it.

        On a small Discrete space the batch is a prebuilt one, which the caller must not change.

        :param observation: a batch of one observation
        :return: the observation's list of rows, in a list
        """
        if type(observation) is np.ndarray and self._batch_of:
            try:
                value = observation.item()
            except ValueError:  # not one element: rows() names what is wrong with it
                return self.rows(observation)
            if type(value) is int:  # a float or bool is no int here
                batch = self._batch_of.get(value)
                if batch is not None:
                    return batch
        return self.rows(observation)
