"""The model's table and file methods: ``get_parameters``, ``set_parameters`` and ``save``.

The file's layout is :mod:`~tabular_sb3.tabular_q.save_schema` (what is written) and
:mod:`~tabular_sb3.tabular_q.load_state` (what is read back, checked); ``load`` is on the model.
"""

from __future__ import annotations

import io
import pathlib
from collections.abc import Iterable
from typing import Any

import numpy as np
import torch as th

from tabular_sb3.common.archive import write_archive
from tabular_sb3.tabular_q.load_state import model_state_from_data, read_model_file
from tabular_sb3.tabular_q.save_schema import excluded_fields, model_to_data

__all__ = ["Persistence"]


class Persistence:
    """The model's parameter and save methods (TabularQ inherits them)."""

    # --------------------------------------------------------------- save and load
    def get_parameters(self: Any) -> dict[str, dict]:
        """The table, as ``{"policy": {"q_table": array, "visits": array}}`` (copies)."""
        return {"policy": {"q_table": self.policy.q_table.copy(), "visits": self.policy.visits.copy()}}

    def set_parameters(
        self: Any,
        load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, dict],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """Set the table from :meth:`get_parameters`'s dict or from a saved model file.

        :param load_path_or_dict: a dict like ``get_parameters()``'s, or a path or file object
        :param exact_match: require both ``q_table`` and ``visits`` (otherwise either may be given)
        :param device: accepted for SB3's signature; the table lives on the CPU
        """
        if isinstance(load_path_or_dict, dict):
            params = load_path_or_dict
        else:
            data, arrays = read_model_file(load_path_or_dict, type(self), self.policy.max_table_bytes)
            # The whole file is checked, so a file that load() refuses is refused here too.
            model_state_from_data(data, arrays, {}, self.extra_tables)
            params = {"policy": {"q_table": arrays["q_table"], "visits": arrays["visits"]}}
        if set(params) != {"policy"} or not isinstance(params["policy"], dict):
            raise ValueError(
                "parameters must be {'policy': {'q_table': ..., 'visits': ...}}, "
                f"got keys {sorted(params)}"
            )
        given = params["policy"]
        unknown = set(given) - {"q_table", "visits"}
        if unknown or (exact_match and set(given) != {"q_table", "visits"}):
            raise ValueError(f"policy parameters must be 'q_table' and 'visits', got {sorted(given)}")
        arrays = {"q_table": self.policy.q_table, "visits": self.policy.visits, **given}
        self.policy.set_arrays({name: np.asarray(array) for name, array in arrays.items()})

    def save(
        self: Any,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model to a zip of JSON and ``.npy`` members; nothing is pickled.

        As in SB3, ``.zip`` is appended to a path without a suffix. A path is written atomically:
        the previous file stays intact if saving fails.

        :param path: a path or a writable binary file object
        :param exclude: saved attributes to leave out, as in SB3: any hyperparameter or state field
            (``gamma``, ``_rng``, ``_traces``, ...); names the file does not hold are ignored, and the
            table's own fields (``q_table``, the spaces, ...) are refused. ``load`` gives an excluded
            field the preset's value if the file names a preset, the constructor's default otherwise
        :param include: names to keep even if ``exclude`` lists them; nothing is excluded by default
        """
        excluded = excluded_fields(type(self), exclude, include)
        data, arrays = model_to_data(self, excluded)
        write_archive(path, data, arrays, kind="model")
