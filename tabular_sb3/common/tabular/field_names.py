"""The names of a model file's fields, on both ends.

What ``save(exclude=..., include=...)`` leaves out; on loading, the fields missing, unknown or
excluded, ``custom_objects``, and the preset's values of excluded hyperparameters. The fields
themselves are :mod:`~tabular_sb3.common.tabular.model_file`'s.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from tabular_sb3.common.archive import HEADER_FIELDS, InvalidModelFile
from tabular_sb3.common.checks import shown
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.tabular.model_file import (
    EXCLUDABLE,
    FIELDS,
    FORMAT_1_OPTIONAL,
    STATE_ARRAYS,
    TABLE_FIELDS,
    Field,
)

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = ["check_names", "custom_fields", "excluded_fields", "preset_arguments"]

# Attribute names that save(exclude=...) takes for the fields stored under another name.
_ALIASES = {
    "_rng": "rng_state",
    "_pending_draws": "pending_draws",
    "_traces": "traces",
    "_pending_updates": "pending_updates",
}


def excluded_fields(model_class: type[TabularAlgorithm], exclude: Any, include: Any) -> frozenset[str]:
    """The fields ``save(exclude=exclude, include=include)`` leaves out, as SB3 reads the two lists.

    Names the file does not hold are ignored, as in SB3; ``include`` takes names back out of
    ``exclude``; a table field cannot be left out.
    """
    excluded, included = _names("exclude", exclude), _names("include", include)
    tables = TABLE_FIELDS | {"q_table", "visits", *model_class.extra_tables}
    for name in included - EXCLUDABLE - tables:
        raise ValueError(f"cannot include {name!r}: it cannot be stored without pickling")
    excluded -= included
    if excluded & tables:
        raise ValueError(
            f"cannot exclude {sorted(excluded & tables)}: the model's table is rebuilt from "
            f"{sorted(tables)}, which every file holds"
        )
    return frozenset(excluded & EXCLUDABLE)


def _names(argument: str, names: Any) -> set[str]:
    if names is None:
        return set()
    if isinstance(names, (str, bytes)) or not isinstance(names, Iterable):
        raise TypeError(
            f"{argument} must be a list of field names, got {type(names).__name__} {shown(names)}"
        )
    found = list(names)
    for name in found:
        if not isinstance(name, str):
            raise TypeError(
                f"{argument} must hold field names (str), got {type(name).__name__} {shown(name)}"
            )
    return {_ALIASES.get(name, name) for name in found}


def custom_fields(custom_objects: Any, fields: dict[str, Field]) -> dict[str, Any]:
    """``load``'s ``custom_objects`` as a file would store them; as in SB3, a name the file does not
    hold has no effect (rl-zoo3 passes ``lr_schedule`` and ``clip_range`` to every algorithm)."""
    if custom_objects is None:
        return {}
    if not isinstance(custom_objects, dict) or not all(isinstance(name, str) for name in custom_objects):
        raise TypeError(f"custom_objects must be a dict of field names or None, got {shown(custom_objects)}")
    converted = {}
    for name, value in custom_objects.items():
        if name not in fields:
            continue
        try:  # the value as a file would store it, then checked as the file's would be
            converted[name] = fields[name].to_json(value)
        except (TypeError, ValueError, AttributeError) as error:
            raise TypeError(f"custom_objects[{name!r}] cannot be a {type(value).__name__}: {error}") from None
    return converted


def check_names(
    data: dict[str, Any], arrays: dict[str, np.ndarray], custom: dict[str, Any], fields: dict[str, Field]
) -> set[str]:
    """Refuse missing and unknown fields and arrays; return the fields the file excluded."""
    version = data["format_version"]
    known, excluded = set(fields), set()
    if version == 1:
        known -= {"pending_updates"}
        required = known - FORMAT_1_OPTIONAL
    else:
        known |= {"algorithm", "excluded"}
        excluded = _excluded_record(data, arrays)
        required = known - excluded
    missing = required - set(data) - set(custom)
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {sorted(missing)}")
    unknown = set(data) - known - HEADER_FIELDS
    if unknown:
        raise InvalidModelFile(
            f"'data' has fields unknown to format_version {version}: {shown(sorted(unknown))}"
        )
    for member in STATE_ARRAYS:
        if member not in arrays and member not in excluded:
            raise InvalidModelFile(f"the member '{member}.npy' is missing")
    return excluded


def _excluded_record(data: dict[str, Any], arrays: dict[str, np.ndarray]) -> set[str]:
    if "excluded" not in data:
        raise InvalidModelFile("'data' lacks the fields ['excluded']")
    record = data["excluded"]
    if not isinstance(record, list) or not all(isinstance(name, str) for name in record):
        raise InvalidModelFile(f"'excluded' must be a list of field names, got {shown(record, 80)}")
    excluded = set(record)
    if len(excluded) != len(record):
        raise InvalidModelFile(f"'excluded' names a field twice: {shown(record)}")
    if excluded - EXCLUDABLE:
        raise InvalidModelFile(
            f"'excluded' names {shown(sorted(excluded - EXCLUDABLE))}, which every file holds"
        )
    if excluded & (set(data) | set(arrays)):
        raise InvalidModelFile(
            f"'excluded' names {shown(sorted(excluded & (set(data) | set(arrays))))}, "
            "which the file holds too"
        )
    return excluded


def preset_arguments(excluded: set[str], env_spec: Any) -> dict[str, Any]:
    """The preset's values of the excluded hyperparameters, if the file names a preset."""
    wanted = {FIELDS[name].argument for name in excluded if name in FIELDS and FIELDS[name].argument}
    if not wanted or env_spec is None or env_spec.preset is None:
        return {}
    try:
        preset = get_preset(env_spec.env_id, env_spec.preset)
    except (TypeError, ValueError) as error:
        raise InvalidModelFile(f"env_spec names a preset this version does not have ({error})") from None
    if preset is None:
        raise InvalidModelFile(
            f"env_spec names the preset {env_spec.preset!r}, but {env_spec.env_id} has none"
        )
    return {name: value for name, value in preset.hyperparameters.items() if name in wanted}
