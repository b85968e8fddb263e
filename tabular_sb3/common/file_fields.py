"""Checks of the values read from a model file's JSON: each refusal is an :class:`InvalidModelFile`.

The same checks as :mod:`tabular_sb3.common.checks`, whose ``TypeError``/``ValueError`` become
:class:`InvalidModelFile` naming the field, plus the JSON shapes (objects with exact keys, lists of
ints) that a file's fields take. JSON integers are unbounded, so every int is kept within int64.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.checks import (
    check_finite,
    check_int,
    check_range,
    check_str,
    check_unit_interval,
    shown,
)

__all__ = [
    "INT64_MAX",
    "INT64_MIN",
    "exact_keys",
    "file_bool_list",
    "file_finite",
    "file_int",
    "file_int_list",
    "file_integer_dtype",
    "file_object",
    "file_optional_str",
    "file_progress",
    "file_seed",
    "file_str",
    "file_unit",
    "from_file",
]

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def from_file(check: Callable[..., Any], name: str, value: Any, *args: Any) -> Any:
    """``check(name, value, *args)``, its ``TypeError`` or ``ValueError`` as :class:`InvalidModelFile`.

    :param check: a check of :mod:`tabular_sb3.common.checks`, or any callable of that shape
    :param name: the field's name
    :param value: the stored value
    :param args: more arguments for ``check``
    """
    try:
        return check(name, value, *args)
    except (TypeError, ValueError) as error:
        raise InvalidModelFile(str(error)) from None


def file_object(value: Any, name: str) -> dict[str, Any]:
    """``value`` if it is a JSON object.

    :param value: the stored value
    :param name: the field's name
    """
    if not isinstance(value, dict):
        raise InvalidModelFile(f"{name} must be a JSON object, got {type(value).__name__}")
    return value


def exact_keys(name: str, fields: dict[str, Any], expected: set[str] | frozenset[str]) -> None:
    """Refuse an object whose keys are not exactly ``expected``.

    :param name: the field's name
    :param fields: the object
    :param expected: its keys
    """
    if set(fields) != set(expected):
        raise InvalidModelFile(f"{name} must have the keys {sorted(expected)}, got {shown(sorted(fields))}")


def file_int(name: str, value: Any, low: int = INT64_MIN, high: int = INT64_MAX) -> int:
    """An int between ``low`` and ``high`` (int64's bounds by default).

    :param name: the field's name
    :param value: the stored value
    :param low: the smallest value allowed
    :param high: the largest value allowed
    """
    # One bound at a time, so that the message says which one is crossed (">= low" or "<= high").
    number = from_file(check_int, name, value, low)
    return from_file(check_int, name, number, None, high)


def file_seed(name: str, value: Any) -> int | None:
    """A seed: None, or an int below 2**32 (SB3 seeds numpy's legacy generator, which needs that).

    :param name: the field's name
    :param value: the stored value
    """
    return None if value is None else file_int(name, value, low=0, high=2**32 - 1)


def file_str(name: str, value: Any) -> str:
    """A string.

    :param name: the field's name
    :param value: the stored value
    """
    return from_file(check_str, name, value)


def file_optional_str(name: str, value: Any) -> str | None:
    """A string or None.

    :param name: the field's name
    :param value: the stored value
    """
    return None if value is None else file_str(name, value)


def file_finite(name: str, value: Any) -> float:
    """A finite number.

    :param name: the field's name
    :param value: the stored value
    """
    return from_file(check_finite, name, value)


def file_unit(name: str, value: Any) -> float:
    """A number in [0, 1].

    :param name: the field's name
    :param value: the stored value
    """
    return from_file(check_unit_interval, name, value)


def file_progress(name: str, value: Any) -> float:
    """SB3's progress remaining: at most 1, below 0 when the last step of several envs overshoots.

    :param name: the field's name
    :param value: the stored value
    """
    return from_file(check_range, name, value, -math.inf, 1.0)


def file_int_list(name: str, value: Any, low: int = INT64_MIN) -> list[int]:
    """A list of ints of at least ``low``.

    :param name: the field's name
    :param value: the stored value
    :param low: the smallest value allowed
    """
    if not isinstance(value, list):
        raise InvalidModelFile(f"{name} must be a list of ints")
    return [file_int(f"{name}[{i}]", item, low) for i, item in enumerate(value)]


def file_bool_list(name: str, value: Any) -> list[bool]:
    """A list of booleans.

    :param name: the field's name
    :param value: the stored value
    """
    if not isinstance(value, list) or not all(isinstance(item, bool) for item in value):
        raise InvalidModelFile(f"{name} must be a list of booleans")
    return value


def file_integer_dtype(name: str, value: Any) -> np.dtype:
    """The name of a numpy integer dtype, as that dtype.

    :param name: the field's name
    :param value: the stored value
    """
    if value not in ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"):
        raise InvalidModelFile(f"{name} must name an integer dtype, got {shown(value, 80)}")
    return np.dtype(value)
