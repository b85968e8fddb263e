"""The model's save schema: which fields and arrays a TabularQ file holds, and how each is checked.

:meth:`TabularQ.save` writes :func:`model_to_data`'s fields and arrays with
:func:`~tabular_sb3.common.archive.write_archive`; :meth:`TabularQ.load` reads them back with
:func:`read_model_file` and :func:`model_state_from_data`, which check every field before the
model is built. Format 2 records the algorithm (``algorithm``) and what ``save(exclude=...)`` left
out (``excluded``): any other missing field is damage. Format 1 files (no such fields) still load.

The model is typed ``Any`` here: this module sits below the model class and imports only its
policy (for the table's shape).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

import tabular_sb3.tabular_q.save_fields as checks
from tabular_sb3.common.archive import (
    system_info,
)
from tabular_sb3.common.checks import shown
from tabular_sb3.common.file_fields import (
    file_int,
    file_optional_str,
    file_progress,
    file_seed,
    file_unit,
)
from tabular_sb3.common.schedules import schedule_to_json
from tabular_sb3.common.spaces import (
    observation_to_json,
    space_to_json,
)

__all__ = [
    "EXCLUDABLE",
    "OPTIONAL_FIELDS",
    "TABLE_FIELDS",
    "excluded_fields",
    "extra_tables_of",
    "model_to_data",
]

#: Format 1: the fields ``save(exclude=...)`` could leave out (and that may be missing).
OPTIONAL_FIELDS = frozenset(
    {"_last_obs", "ep_info_buffer", "ep_success_buffer", "system_info", "tensorboard_log"}
)
#: What the table is rebuilt from: never excluded (``save`` refuses to).
TABLE_FIELDS = frozenset(
    {"policy_class", "observation_space", "action_space", "policy_kwargs", "n_envs", "q_table", "visits"}
)
# The data fields that become constructor arguments, with the argument's name and the field's check.
ARGUMENTS: dict[str, tuple[str, Any]] = {
    "learning_rate": ("learning_rate", checks.learning_rate_field),
    "gamma": ("gamma", file_unit),
    "exploration_fraction": ("exploration_fraction", file_unit),
    "exploration_initial_eps": ("exploration_initial_eps", file_unit),
    "exploration_final_eps": ("exploration_final_eps", file_unit),
    "trace_lambda": ("trace_lambda", file_unit),
    "q_init": ("q_init", checks.q_init_field),
    "_stats_window_size": ("stats_window_size", lambda n, v: file_int(n, v, low=1)),
    "verbose": ("verbose", lambda n, v: file_int(n, v, low=0)),
    "seed": ("seed", file_seed),
    "tensorboard_log": ("tensorboard_log", file_optional_str),
}
_COUNTERS = ("num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "_episode_num", "_n_updates")
# The data fields set on the built model (those that need the spaces are read in _state_attributes).
ATTRIBUTES: dict[str, Any] = {
    **{name: lambda n, v: file_int(n, v, low=0) for name in _COUNTERS},
    "_current_progress_remaining": file_progress,
    "exploration_rate": file_unit,
    "exploration_schedule": checks.exploration_schedule_field,
    "env_spec": checks.env_spec_field,
    "discretizer": checks.discretizer_field,
}
_NULLABLE = ("_last_obs", "ep_info_buffer", "ep_success_buffer")
_STATE_FIELDS = frozenset({*_NULLABLE, "tile_coder", "rng_state", "system_info"})
_DATA_FIELDS = frozenset(ARGUMENTS) | frozenset(ATTRIBUTES) | _STATE_FIELDS
#: Everything ``save(exclude=...)`` may leave out: every hyperparameter and the optional state.
EXCLUDABLE = _DATA_FIELDS | {"pending_draws", "traces", "pending_updates"}
# The attribute names of fields stored under another name.
_ALIASES = {
    "_rng": "rng_state",
    "_pending_draws": "pending_draws",
    "_traces": "traces",
    "_pending_updates": "pending_updates",
}
_TABLE_DATA = TABLE_FIELDS - {"q_table", "visits"}
#: Format 1: the fields every file holds, and all those it may hold.
FORMAT_1_REQUIRED = _DATA_FIELDS - OPTIONAL_FIELDS | _TABLE_DATA
FORMAT_1_KNOWN = _DATA_FIELDS | _TABLE_DATA
#: Format 2: the fields every file holds unless its ``excluded`` record names them.
FORMAT_2_FIELDS = _DATA_FIELDS | _TABLE_DATA | {"algorithm", "excluded", "pending_updates"}
_RESERVED_ARRAYS = frozenset({"q_table", "visits", "pending_draws", "traces"})


# ========================================================================== saving
def excluded_fields(
    model_class: Any, exclude: Iterable[str] | None, include: Iterable[str] | None
) -> frozenset[str]:
    """The fields ``save(exclude=exclude, include=include)`` leaves out, as SB3 reads the two lists.

    Names that the file does not hold are ignored, as in SB3 (which drops them from ``__dict__``);
    ``include`` takes names back out of ``exclude``. Attribute names stored under another field name
    (``_rng``, ``_pending_draws``, ``_traces``) are accepted.

    :param model_class: the model's class (for its ``extra_tables``)
    :param exclude: the names to leave out
    :param include: the names to keep even if excluded
    :raises TypeError: for a str or a non-str name in either list
    :raises ValueError: for a name the table is rebuilt from, or an ``include`` name the file cannot hold
    """
    excluded, included = _names("exclude", exclude), _names("include", include)
    for name in included:
        if name not in EXCLUDABLE | TABLE_FIELDS | set(extra_tables_of(model_class)):
            raise ValueError(f"cannot include {name!r}: it cannot be stored without pickling")
    excluded -= included
    required = excluded & (TABLE_FIELDS | set(extra_tables_of(model_class)))
    if required:
        raise ValueError(
            f"cannot exclude {sorted(required)}: the model's table is rebuilt from "
            f"{sorted(TABLE_FIELDS | set(extra_tables_of(model_class)))}, which every file holds"
        )
    return frozenset(excluded & EXCLUDABLE)


def _names(argument: str, names: Iterable[str] | None) -> set[str]:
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


def extra_tables_of(model_class: Any) -> tuple[str, ...]:
    """The class's ``extra_tables``: arrays of the table's shape and dtype saved beside it."""
    names = tuple(getattr(model_class, "extra_tables", ()))
    for name in names:
        if not isinstance(name, str) or not name.isidentifier() or name in _RESERVED_ARRAYS:
            raise TypeError(f"{model_class.__name__}.extra_tables holds {shown(name)}, not a free array name")
    return names


def model_to_data(
    model: Any, exclude: frozenset[str] = frozenset()
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Everything needed to rebuild ``model`` exactly, as JSON fields and arrays, less ``exclude``.

    :param model: the model to describe (a TabularQ)
    :param exclude: the fields to leave out (see :func:`excluded_fields`); the file records them
    :return: the ``data`` fields and the arrays
    :raises ValueError: for a table (or extra table) holding NaN or inf, or of the wrong shape
    """
    arrays = {"q_table": model.policy.q_table, "visits": model.policy.visits, **_extra_arrays(model)}
    if not all(np.all(np.isfinite(arrays[name])) for name in arrays if name != "visits"):
        raise ValueError("cannot save a q_table that holds NaN or inf")
    arrays["pending_draws"] = np.asarray(model._pending_draws, dtype=np.float64)
    arrays["traces"] = model._traces if model._traces is not None else np.zeros((0, 0))
    policy_class = type(model.policy)
    data: dict[str, Any] = {
        "algorithm": type(model).algorithm_name,
        "policy_class": {"__module__": policy_class.__module__, "__name__": policy_class.__name__},
        "observation_space": space_to_json(model.observation_space),
        "action_space": space_to_json(model.action_space),
        "n_envs": int(model.n_envs),
        **{name: int(getattr(model, name)) for name in _COUNTERS},
        "_current_progress_remaining": float(model._current_progress_remaining),
        **{name: getattr(model, name) for name in ("seed", "gamma", "exploration_fraction", "trace_lambda")},
        **{name: getattr(model, name) for name in ("exploration_initial_eps", "exploration_final_eps")},
        "learning_rate": schedule_to_json(model.learning_rate),
        "exploration_rate": float(model.exploration_rate),
        "exploration_schedule": schedule_to_json(model.exploration_schedule),
        "q_init": list(model.q_init) if isinstance(model.q_init, tuple) else model.q_init,
        "_stats_window_size": int(model._stats_window_size),
        "policy_kwargs": dict(model.policy_kwargs),
        "verbose": int(model.verbose),
        "tensorboard_log": model.tensorboard_log,
        "rng_state": model._rng.bit_generator.state,
        **{name: _config(getattr(model, name)) for name in ("discretizer", "tile_coder")},
        "env_spec": None if model.env_spec is None else model.env_spec.to_json(),
        "system_info": system_info(),
        "_last_obs": None if model._last_obs is None else observation_to_json(model._last_obs),
        "ep_info_buffer": _listed(model.ep_info_buffer, checks.episode_to_json),
        "ep_success_buffer": _listed(model.ep_success_buffer, bool),
        "pending_updates": _listed(model._pending_updates, _waiting_to_json),
    }
    for name in exclude:
        data.pop(name, None)
        arrays.pop(name, None)
    data["excluded"] = sorted(exclude)
    return data, arrays


def _waiting_to_json(transition: Any) -> dict[str, Any] | None:
    """A transition waiting for its next action (SARSA's), as JSON."""
    if transition is None:
        return None
    rows, action, reward, next_rows, lr = transition
    return {"rows": rows, "action": action, "reward": reward, "next_rows": next_rows, "lr": lr}


def _config(encoder: Any) -> Any:
    return None if encoder is None else encoder.config()


def _listed(buffer: Any, convert: Any) -> list[Any] | None:
    return None if buffer is None else [convert(item) for item in buffer]


def _extra_arrays(model: Any) -> dict[str, np.ndarray]:
    table = model.policy.q_table
    arrays = {}
    for name in extra_tables_of(type(model)):
        array = getattr(model, name, None)
        if not isinstance(array, np.ndarray) or array.shape != table.shape or array.dtype != table.dtype:
            raise ValueError(
                f"cannot save {name}: it must be an array of the q_table's shape {table.shape} and dtype "
                f"{table.dtype}, got {type(array).__name__} {shown(getattr(array, 'shape', array))}"
            )
        arrays[name] = array
    return arrays
