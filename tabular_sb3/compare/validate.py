"""Checking a stored ``result.json`` before it is reused: a damaged file (truncated, edited, from
another version) is named in one line and its run is redone, rather than failing the report."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from tabular_sb3.common.eval_callback import RECORD_SCALARS
from tabular_sb3.common.optimality import OPTIMALITY_KEYS

__all__ = ["result_problem"]

# Fields of a record that may be null: the success rate of an env without a success criterion.
_NULLABLE = {"success_rate"}
_NUMBERS = ("steps_per_second", "train_seconds", "wall_seconds")
_FINAL = ("mean_reward", "std_reward")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _record_problem(record: Any, where: str) -> str | None:
    if not isinstance(record, Mapping):
        return f"{where} is not an object"
    for name in RECORD_SCALARS:
        value = record.get(name)
        if value is None and name in _NULLABLE and name in record:
            continue
        if not _is_number(value):
            return f"{where}'s {name} is {value!r}, not a finite number"
    return None


def result_problem(result: Any, key: str, result_format: int) -> str | None:
    """What is wrong with a stored result, or None if the report can use it.

    :param result: the parsed ``result.json``
    :param key: the run's key, which the result must carry
    :param result_format: the format this version writes
    :return: a short reason, e.g. ``"history[2]'s mean_reward is 'x', not a finite number"``
    """
    if not isinstance(result, Mapping):
        return f"it holds a {type(result).__name__}, not an object"
    if result.get("format") != result_format:
        return f"format {result.get('format')!r}, where this version writes {result_format}"
    if result.get("key") != key:
        return f"its key is {result.get('key')!r}, not the run's {key!r}"
    return _evaluation_problem(result) or _field_problem(result)


def _evaluation_problem(result: Mapping) -> str | None:
    """What is wrong with a result's evaluations: its history and its final one."""
    history = result.get("history")
    if not isinstance(history, list):
        return "its history is not a list"
    for index, record in enumerate(history):
        problem = _record_problem(record, f"history[{index}]")
        if problem is not None:
            return problem
    final = result.get("final")
    if not isinstance(final, Mapping):
        return "its final evaluation is not an object"
    for name in _FINAL:
        if not _is_number(final.get(name)):
            return f"final {name} is {final.get(name)!r}, not a finite number"
    if "success_rate" not in final:
        return "final success_rate is missing (null where the env has no success criterion)"
    if final["success_rate"] is not None and not _is_number(final["success_rate"]):
        return f"final success_rate is {final['success_rate']!r}, not a number or null"
    return None


def _field_problem(result: Mapping) -> str | None:
    """What is wrong with a result's other fields: timings, counts, the worker's description."""
    for name in _NUMBERS:
        if not _is_number(result.get(name)):
            return f"{name} is {result.get(name)!r}, not a finite number"
    if not isinstance(result.get("timesteps"), int) or isinstance(result.get("timesteps"), bool):
        return f"timesteps is {result.get('timesteps')!r}, not an integer"
    for name, kind in (("started", str), ("finished", str), ("worker", Mapping), ("tensorboard", list)):
        if not isinstance(result.get(name), kind):
            return f"{name} is {result.get(name)!r}"
    if not all(isinstance(path, str) for path in result["tensorboard"]):
        return f"tensorboard is {result['tensorboard']!r}, not a list of paths"
    if not isinstance(result.get("effective_hyperparameters"), Mapping):
        return "effective_hyperparameters is not an object"
    load = result["worker"].get("load_average")
    if load is not None and not _is_number(load):
        return f"worker load_average is {load!r}"
    return _optimality_problem(result.get("optimality"))


def _optimality_problem(figures: Any) -> str | None:
    """Null (no table, or no ``P``), or each figure a number: ``inf`` and NaN are figures too."""
    if figures is None:
        return None
    if not isinstance(figures, Mapping):
        return f"optimality is {figures!r}, not an object or null"
    for key in OPTIMALITY_KEYS:
        value = figures.get(key)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return f"optimality {key} is {value!r}, not a number"
    return None
