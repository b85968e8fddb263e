"""Argument checks shared by the whole package.

Each check names the argument in its message, raises ``TypeError`` for a value of the wrong type
and ``ValueError`` for a value out of range, and never lets an ``OverflowError`` out (Python ints
are unbounded: ``10**400`` does not fit a float). A value echoed in a message is cut to a few
hundred characters by :func:`shown`, so a five-million-element list gives a short message.

This module depends on numpy and the standard library only, so that any module can use it.
"""

from __future__ import annotations

import math
import numbers
import reprlib
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_MAX_TABLE_BYTES",
    "MAX_SHOWN",
    "MAX_VISITS",
    "check_finite",
    "check_int",
    "check_positive_int",
    "check_range",
    "check_str",
    "check_table",
    "check_table_size",
    "check_unit_interval",
    "is_int",
    "is_real",
    "shown",
]

#: The most characters of a value that an error message echoes.
MAX_SHOWN = 200

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxfrozenset = _REPR.maxdeque = 12
_REPR.maxdict = 8
_REPR.maxstring = _REPR.maxother = MAX_SHOWN
# reprlib elides the middle of longer ints; their digit count is what matters in a message.
_REPR.maxlong = 60


def shown(value: Any, limit: int = MAX_SHOWN) -> str:
    """The ``repr`` of ``value`` for an error message, at most ``limit`` characters.

    Long containers, strings and ints are elided with ``...``; an object whose ``repr`` fails is
    shown by its type.

    :param value: the value to show
    :param limit: the most characters returned, at least 10
    :return: the short ``repr``
    """
    if is_int(value) and int(value).bit_length() > 200:
        # Beyond sys.get_int_max_str_digits() even repr() refuses; the size says enough.
        digits = math.floor(int(value).bit_length() * math.log10(2)) + 1
        text = f"{'-' if value < 0 else ''}<an int of about {digits} digits>"
    else:
        try:
            text = _REPR.repr(value)
        except Exception:  # an object whose __repr__ itself fails
            text = f"<{type(value).__name__} object>"
    limit = max(limit, 10)
    return text if len(text) <= limit else f"{text[: limit - 3]}..."


def is_int(value: Any) -> bool:
    """Whether ``value`` is a Python or numpy integer, not a bool.

    :param value: the value to test
    """
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def is_real(value: Any) -> bool:
    """Whether ``value`` is a Python or numpy real number (ints included), not a bool.

    :param value: the value to test
    """
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """Check that ``value`` is an int (a Python or numpy integer, not a bool) within bounds.

    :param name: the argument's name, for the message
    :param value: the value to check
    :param low: the smallest value allowed (None: no lower bound)
    :param high: the largest value allowed (None: no upper bound)
    :return: ``value`` as a Python int
    :raises TypeError: if ``value`` is not an int
    :raises ValueError: if it lies outside the bounds
    """
    if not is_int(value):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {shown(value)}")
    number = int(value)
    if (low is not None and number < low) or (high is not None and number > high):
        if low is not None and high is not None:
            bound = f"between {low} and {high}"
        else:
            bound = f">= {low}" if low is not None else f"<= {high}"
        raise ValueError(f"{name} must be {bound}, got {shown(number)}")
    return number


def check_positive_int(name: str, value: Any) -> int:
    """Check that ``value`` is an int of at least 1 (a count, a size, a frequency).

    :param name: the argument's name, for the message
    :param value: the value to check
    :return: ``value`` as a Python int
    :raises TypeError: if ``value`` is not an int
    :raises ValueError: if it is below 1
    """
    if not is_int(value):
        raise TypeError(f"{name} must be a positive int, got {type(value).__name__} {shown(value)}")
    if value < 1:
        raise ValueError(f"{name} must be a positive int, got {shown(value)}")
    return int(value)


def _as_float(name: str, value: Any, what: str) -> float:
    """``value`` as a finite float, with ``what`` (e.g. "a number") in the type error."""
    if not is_real(value):
        raise TypeError(f"{name} must be {what}, got {type(value).__name__} {shown(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ValueError(f"{name} must be finite: {shown(value)} is too large for a float") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {number}")
    return number


def check_range(
    name: str,
    value: Any,
    low: float = -math.inf,
    high: float | None = None,
    low_open: bool = False,
) -> float:
    """Check that ``value`` is a finite real number in ``[low, high]`` (``(low, high]`` if open).

    :param name: the argument's name, for the message
    :param value: the value to check (a Python or numpy number, not a bool)
    :param low: the lower bound
    :param high: the upper bound (None: no upper bound)
    :param low_open: exclude ``low`` itself
    :return: ``value`` as a float
    :raises TypeError: if ``value`` is not a real number
    :raises ValueError: if it is NaN, infinite, too large for a float, or out of range
    """
    number = _as_float(name, value, "a number")
    too_low = number <= low if low_open else number < low
    if too_low or (high is not None and number > high):
        opening = "(" if low_open else "["
        closing = f"{high}]" if high is not None else "inf)"
        raise ValueError(f"{name} must lie in {opening}{low}, {closing}, got {number}")
    return number


def check_finite(name: str, value: Any) -> float:
    """Check that ``value`` is a finite real number.

    :param name: the argument's name, for the message
    :param value: the value to check
    :return: ``value`` as a float
    :raises TypeError: if ``value`` is not a real number
    :raises ValueError: if it is NaN, infinite or too large for a float
    """
    return _as_float(name, value, "a finite number")


def check_unit_interval(name: str, value: Any) -> float:
    """Check that ``value`` is a real number in ``[0, 1]`` (a probability, a discount, ...).

    :param name: the argument's name, for the message
    :param value: the value to check
    :return: ``value`` as a float
    :raises TypeError: if ``value`` is not a real number
    :raises ValueError: if it lies outside ``[0, 1]``
    """
    return check_range(name, value, 0, 1)


def check_str(name: str, value: Any, allow_empty: bool = True) -> str:
    """Check that ``value`` is a string (non-empty unless ``allow_empty``).

    :param name: the argument's name, for the message
    :param value: the value to check
    :param allow_empty: accept ``""`` (and strings of spaces only)
    :return: ``value``
    :raises TypeError: if ``value`` is not a str
    :raises ValueError: if it is empty and ``allow_empty`` is False
    """
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, got {type(value).__name__} {shown(value)}")
    if not allow_empty and not value.strip():
        raise ValueError(f"{name} must not be empty")
    return value


#: Tables (with their visit counts) larger than this are refused unless ``max_table_bytes`` is raised.
DEFAULT_MAX_TABLE_BYTES = 2**30
#: The largest visit count a table takes: learning adds to it, and an int64 must not overflow.
MAX_VISITS = 2**62


def check_table_size(shape: tuple[int, ...], dtype: type, max_table_bytes: int) -> None:
    """Refuse a table whose arrays would exceed ``max_table_bytes``, before anything is allocated.

    :param shape: the table's shape, the actions last
    :param dtype: the table's dtype
    :param max_table_bytes: the limit in bytes
    """
    cells = math.prod(shape)
    size = cells * (np.dtype(dtype).itemsize + np.dtype(np.int64).itemsize)
    if size > max_table_bytes:
        dims = " x ".join(str(n) for n in shape[:-1])
        raise ValueError(
            f"a Q-table of {dims} states x {shape[-1]} actions needs {size} bytes with its visit counts, "
            f"over the limit of {max_table_bytes} bytes (max_table_bytes); use fewer bins per dimension "
            "in DiscretizeObservation, or raise policy_kwargs['max_table_bytes']"
        )


def check_table(
    name: str, array: Any, shape: tuple[int, ...], dtype: str, error: type[ValueError] = ValueError
) -> np.ndarray:
    """Check a table of action values, or its visit counts (``dtype="int64"``), before it is used.

    Values must be finite; counts must lie in ``[0, MAX_VISITS]``. The one check of a table's
    arrays: for ``set_q_table``, ``set_parameters`` and the model and policy files.

    :param name: the array's name, for the message
    :param array: the array
    :param shape: the shape it must have
    :param dtype: the dtype it must have, ``"float64"``, ``"float32"`` or ``"int64"``
    :param error: the exception class for a wrong shape, dtype or value
    :return: the array
    :raises TypeError: if ``array`` is not a numpy array
    """
    if not isinstance(array, np.ndarray):
        raise TypeError(f"{name} must be a numpy array, got {type(array).__name__} {shown(array)}")
    if array.shape != shape:
        raise error(f"{name} has shape {array.shape} but the table's spaces need {shape}")
    if array.dtype.name != dtype:
        raise error(f"{name} has dtype {array.dtype}, expected {dtype}")
    if dtype == "int64":
        if array.size and (array.min() < 0 or array.max() > MAX_VISITS):
            raise error(f"{name} must hold counts in [0, 2**62], got {array.min()} to {array.max()}")
    elif not np.all(np.isfinite(array)):
        raise error(f"{name} holds NaN or inf")
    return array
