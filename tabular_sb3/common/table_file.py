"""The table's part of a model or policy file: what sizes its arrays, checked before they are read.

A file's spaces and table settings (``dtype``, ``max_table_bytes``) declare the table's shape; that
shape is checked against the table-size limit, then caps every array member, so a file cannot make
the loader read or allocate more than the table it declares. How spaces map to a table's shape is
the policy's business: the caller passes that function (``shape_of``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from tabular_sb3.common.archive import HEADER_FIELDS, NPY_HEADER_SLACK, InvalidModelFile, MemberLimit
from tabular_sb3.common.checks import DEFAULT_MAX_TABLE_BYTES, check_table_size, shown
from tabular_sb3.common.file_fields import exact_keys, file_int, file_object
from tabular_sb3.common.spaces import space_from_json

__all__ = [
    "TABLE_DTYPES",
    "ShapeOf",
    "check_table_arrays",
    "policy_arguments_from_data",
    "policy_limits",
    "stored_table_shape",
    "table_limits",
    "table_settings",
]

#: The dtypes a table may have.
TABLE_DTYPES = ("float64", "float32")
#: The table's shape for an observation and an action space.
ShapeOf = Callable[[spaces.Space, spaces.Space], tuple[int, ...]]
_POLICY_FIELDS = frozenset({"observation_space", "action_space", "dtype", "max_table_bytes"})


def table_settings(name: str, value: Any) -> dict[str, Any]:
    """Check stored table settings (``policy_kwargs``): ``dtype`` and ``max_table_bytes``, each optional.

    :param name: the field's name
    :param value: the stored value
    :return: the settings
    """
    fields = file_object(value, name)
    unknown = set(fields) - {"dtype", "max_table_bytes"}
    if unknown:
        raise InvalidModelFile(f"{name} has unknown keys {shown(sorted(unknown))}")
    if "dtype" in fields and fields["dtype"] not in TABLE_DTYPES:
        raise InvalidModelFile(
            f"{name}.dtype must be 'float64' or 'float32', got {shown(fields['dtype'], 80)}"
        )
    if "max_table_bytes" in fields:
        file_int(f"{name}.max_table_bytes", fields["max_table_bytes"], low=1)
    return dict(fields)


def stored_table_shape(
    data: dict[str, Any], settings: dict[str, Any], shape_of: ShapeOf, max_table_bytes: int | None
) -> tuple[tuple[int, ...], int]:
    """The shape of the table the stored spaces declare, refused if over the table-size limit.

    The limit is the smaller of the caller's (``max_table_bytes``, the library's by default) and
    the one stored with the table.

    :param data: the ``data`` fields, with ``observation_space`` and ``action_space``
    :param settings: the checked table settings (:func:`table_settings`)
    :param shape_of: the table's shape for two spaces
    :param max_table_bytes: the caller's limit, or None for the library's
    :return: the shape, and the limit it was checked against
    """
    missing = [key for key in ("observation_space", "action_space") if key not in data]
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {missing}")
    observation_space = space_from_json(data["observation_space"], "observation_space")
    action_space = space_from_json(data["action_space"], "action_space")
    try:
        shape = shape_of(observation_space, action_space)
    except TypeError as error:
        raise InvalidModelFile(str(error)) from None
    limit = DEFAULT_MAX_TABLE_BYTES if max_table_bytes is None else max_table_bytes
    limit = min(limit, settings.get("max_table_bytes", limit))
    try:
        check_table_size(shape, np.dtype(settings.get("dtype", "float64")).type, limit)
    except ValueError as error:
        raise InvalidModelFile(str(error)) from None
    return shape, limit


def table_limits(
    shape: tuple[int, ...], dtype: str, tables: tuple[str, ...] = ("q_table",)
) -> dict[str, MemberLimit]:
    """The limits of the table arrays: each of ``tables`` (``dtype``) and ``visits`` (int64).

    :param shape: the table's shape
    :param dtype: the table's dtype
    :param tables: the names of the arrays of the table's shape and dtype
    """
    cells = math.prod(shape)
    limit = MemberLimit(cells * np.dtype(dtype).itemsize + NPY_HEADER_SLACK, (dtype,))
    return {
        **dict.fromkeys(tables, limit),
        "visits": MemberLimit(cells * np.dtype(np.int64).itemsize + NPY_HEADER_SLACK, ("int64",)),
    }


def check_table_arrays(
    shape: tuple[int, ...], dtype: str, arrays: dict[str, np.ndarray], tables: tuple[str, ...] = ("q_table",)
) -> None:
    """Check that the stored tables and visit counts have the declared shape, dtype and values.

    :param shape: the table's shape
    :param dtype: the table's dtype
    :param arrays: the file's arrays
    :param tables: the names of the arrays of the table's shape and dtype
    """
    for name in (*tables, "visits"):
        expected_dtype = "int64" if name == "visits" else dtype
        if name not in arrays:
            raise InvalidModelFile(f"the member '{name}.npy' is missing")
        if arrays[name].shape != shape:
            raise InvalidModelFile(
                f"{name} has shape {arrays[name].shape} but the stored spaces need {shape}"
            )
        if arrays[name].dtype.name != expected_dtype:
            raise InvalidModelFile(f"{name} has dtype {arrays[name].dtype}, expected {expected_dtype}")
    for name in tables:
        if not np.all(np.isfinite(arrays[name])):
            raise InvalidModelFile(f"{name} holds NaN or inf")
    if np.any(arrays["visits"] < 0):
        raise InvalidModelFile("visits holds negative counts")


def policy_limits(data: dict[str, Any], shape_of: ShapeOf) -> dict[str, MemberLimit]:
    """A policy file's array limits, from its ``data`` (see :func:`read_archive`'s ``limits``).

    :param data: the ``data`` fields
    :param shape_of: the table's shape for two spaces
    """
    missing = sorted(_POLICY_FIELDS - set(data))
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {missing}")
    settings = table_settings("data", {key: data[key] for key in ("dtype", "max_table_bytes")})
    shape, _ = stored_table_shape(data, settings, shape_of, None)
    return table_limits(shape, settings.get("dtype", "float64"))


def policy_arguments_from_data(
    data: dict[str, Any], arrays: dict[str, np.ndarray], shape_of: ShapeOf
) -> dict[str, Any]:
    """Check a policy file's ``data`` and arrays, and return the policy's constructor arguments.

    :param data: the parsed ``data`` member
    :param arrays: the file's arrays
    :param shape_of: the table's shape for two spaces
    :return: the keyword arguments
    """
    exact_keys("data", data, _POLICY_FIELDS | HEADER_FIELDS)
    settings = table_settings("data", {"dtype": data["dtype"], "max_table_bytes": data["max_table_bytes"]})
    arguments = {
        "observation_space": space_from_json(data["observation_space"], "observation_space"),
        "action_space": space_from_json(data["action_space"], "action_space"),
        **settings,
    }
    shape, _ = stored_table_shape(data, settings, shape_of, None)
    check_table_arrays(shape, settings["dtype"], arrays)
    return arguments
