"""The model file's schema and the writers of the model file and the policy file.

A file is a pickle-free archive (:mod:`tabular_sb3.common.archive`). :data:`FIELDS` is the model
file's schema: each ``data`` field, the model attribute (or constructor argument) it holds, how it
is written and how it is checked on the way back (by
:func:`~tabular_sb3.common.tabular.model_load.read_model_file`). :func:`model_to_file` writes it.
Format 2 records the algorithm and what ``save(exclude=...)`` left out; format 1 files still load.
``docs/guide/save_format.md`` describes the format.
"""

from __future__ import annotations

import dataclasses
import io
import pathlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from tabular_sb3.common.archive import (
    HEADER_FIELDS,
    InvalidModelFile,
    system_info,
    write_archive,
)
from tabular_sb3.common.checks import check_table, shown
from tabular_sb3.common.file_fields import (
    file_bool_list,
    file_int,
    file_object,
    file_optional_str,
    file_progress,
    file_seed,
    file_str,
    file_unit,
)
from tabular_sb3.common.schedules import schedule_to_json
from tabular_sb3.common.spaces import observation_to_json, space_from_json, space_to_json
from tabular_sb3.common.tabular import file_checks as checks
from tabular_sb3.common.tabular.file_checks import Check

if TYPE_CHECKING:
    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = [
    "EXCLUDABLE",
    "FIELDS",
    "TABLE_FIELDS",
    "Field",
    "check_extra_table_names",
    "fields_of",
    "model_to_file",
    "write_policy_file",
]

PathOrFile = str | pathlib.Path | io.BufferedIOBase
#: The ``policy_class`` labels a file may hold (never imported); the first is written.
POLICY_CLASSES = tuple(
    {"__module__": module, "__name__": "TabularPolicy"}
    for module in ("tabular_sb3.common.tabular.policies", "tabular_sb3.tabular_q.policies")
)
TABLE_DTYPES = ("float64", "float32")


def _plain(check: Callable[[str, Any], Any]) -> Check:
    return lambda name, value, stored: check(name, value)


def _nonnegative(name: str, value: Any) -> int:
    return file_int(name, value, low=0)


def table_settings(name: str, value: Any) -> dict[str, Any]:
    """Stored table settings (``policy_kwargs``): ``dtype`` and ``max_table_bytes``, each optional."""
    fields = file_object(value, name)
    unknown = set(fields) - {"dtype", "max_table_bytes"}
    if unknown:
        raise InvalidModelFile(f"{name} has unknown keys {shown(sorted(unknown))}")
    if fields.get("dtype", "float64") not in TABLE_DTYPES:
        raise InvalidModelFile(
            f"{name}.dtype must be 'float64' or 'float32', got {shown(fields['dtype'], 80)}"
        )
    if "max_table_bytes" in fields:
        file_int(f"{name}.max_table_bytes", fields["max_table_bytes"], low=1)
    return dict(fields)


def _policy_class(name: str, value: Any) -> None:
    if value not in POLICY_CLASSES:
        raise InvalidModelFile(f"{name} must be {POLICY_CLASSES[0]}, got {shown(value)}")


@dataclasses.dataclass(frozen=True)
class Field:
    """One ``data`` field of a model file.

    :param attribute: the model attribute it holds (set on the loaded model), or None
    :param check: how the stored value is checked, and what the model keeps of it
    :param to_json: the attribute's value as stored
    :param argument: the constructor argument it is given to, instead of an attribute
    """

    attribute: str | None
    check: Check
    to_json: Callable[[Any], Any] = lambda value: value
    argument: str | None = None


def _config(encoder: Any) -> Any:
    return None if encoder is None else encoder.config()


def _listed(convert: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda buffer: None if buffer is None else [convert(item) for item in buffer]


def _episode(info: dict[str, Any]) -> dict[str, float]:
    """Monitor's ``r``, ``l``, ``t``, plus any numeric info_keywords; other values cannot be stored."""
    number = (int, float, np.integer, np.floating)
    return {
        k: float(v) for k, v in info.items() if isinstance(v, number) and not isinstance(v, (bool, np.bool_))
    }


def _waiting(transition: Any) -> dict[str, Any] | None:
    keys = ("rows", "action", "reward", "next_rows", "lr")
    return None if transition is None else dict(zip(keys, transition, strict=True))


def _argument(
    check: Callable[[str, Any], Any], argument: str, to_json: Callable[[Any], Any] = float
) -> Field:
    return Field(argument, _plain(check), to_json, argument)


_COUNTERS = ("num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "_episode_num", "_n_updates")
#: The model file's ``data`` fields (besides ``algorithm`` and ``excluded``, format 2's records).
FIELDS: dict[str, Field] = {
    "policy_class": Field(None, _plain(_policy_class)),
    "observation_space": Field(
        "observation_space", _plain(lambda n, v: space_from_json(v, n)), space_to_json
    ),
    "action_space": Field("action_space", _plain(lambda n, v: space_from_json(v, n)), space_to_json),
    "policy_kwargs": Field(None, _plain(table_settings), dict, "policy_kwargs"),
    "n_envs": Field("n_envs", _plain(lambda n, v: file_int(n, v, low=1)), int),
    **{name: Field(name, _plain(_nonnegative), int) for name in _COUNTERS},
    "_current_progress_remaining": Field("_current_progress_remaining", _plain(file_progress), float),
    "learning_rate": Field("learning_rate", checks.learning_rate_field, schedule_to_json, "learning_rate"),
    "gamma": _argument(file_unit, "gamma"),
    "exploration_fraction": _argument(file_unit, "exploration_fraction"),
    "exploration_initial_eps": _argument(file_unit, "exploration_initial_eps"),
    "exploration_final_eps": _argument(file_unit, "exploration_final_eps"),
    "trace_lambda": _argument(file_unit, "trace_lambda"),
    "q_init": Field(
        "q_init", checks.q_init_field, lambda v: list(v) if isinstance(v, tuple) else v, "q_init"
    ),
    "_stats_window_size": Field(None, _plain(lambda n, v: file_int(n, v, low=1)), int, "stats_window_size"),
    "verbose": _argument(_nonnegative, "verbose", int),
    "seed": _argument(file_seed, "seed", lambda v: v),
    "tensorboard_log": _argument(file_optional_str, "tensorboard_log", lambda v: v),
    "exploration_rate": Field("exploration_rate", _plain(file_unit), float),
    "exploration_schedule": Field(
        "exploration_schedule", checks.exploration_schedule_field, schedule_to_json
    ),
    "rng_state": Field("_rng", checks.rng_state_field, lambda rng: rng.bit_generator.state),
    "env_spec": Field(
        "env_spec", checks.env_spec_field, lambda spec: None if spec is None else spec.to_json()
    ),
    "discretizer": Field("discretizer", checks.discretizer_field, _config),
    "tile_coder": Field("tile_coder", checks.tile_coder_field, _config),
    "system_info": Field(None, _plain(file_str)),
    "_last_obs": Field(
        "_last_obs", checks.last_obs_field, lambda o: None if o is None else observation_to_json(o)
    ),
    "ep_info_buffer": Field("ep_info_buffer", checks.episode_list, _listed(_episode)),
    "ep_success_buffer": Field(
        "ep_success_buffer", _plain(lambda n, v: None if v is None else file_bool_list(n, v)), _listed(bool)
    ),
    "pending_updates": Field("_pending_updates", checks.waiting_field, _listed(_waiting)),
}
TABLE_FIELDS = frozenset({"policy_class", "observation_space", "action_space", "policy_kwargs", "n_envs"})
STATE_ARRAYS = ("pending_draws", "traces")
#: What ``save(exclude=...)`` may leave out: every field but the table's, and the state arrays.
EXCLUDABLE = frozenset(FIELDS) - TABLE_FIELDS | set(STATE_ARRAYS)
# Format 1 had no pending_updates, and could leave these out.
FORMAT_1_OPTIONAL = frozenset(
    {"_last_obs", "ep_info_buffer", "ep_success_buffer", "system_info", "tensorboard_log"}
)
_RESERVED = frozenset(FIELDS) | HEADER_FIELDS | {"algorithm", "excluded"}


def fields_of(model_class: type[TabularAlgorithm]) -> dict[str, Field]:
    """The ``data`` fields of ``model_class``'s files: :data:`FIELDS` and the algorithm's own
    (``extra_fields``, always saved: the state its rule keeps across ``learn`` calls)."""
    extra = model_class.extra_fields
    clash = sorted(name for name in extra if not isinstance(name, str) or name in _RESERVED)
    if clash or not all(isinstance(field, Field) and field.attribute for field in extra.values()):
        raise TypeError(
            f"{model_class.__name__}.extra_fields must map new field names to Fields with an "
            f"attribute; {clash or 'a value'} is not one"
        )
    return {**FIELDS, **extra} if extra else FIELDS


# ========================================================================== writing
def check_extra_table_names(model_class: type[TabularAlgorithm]) -> None:
    """Refuse an algorithm whose ``extra_tables`` would clash with the file's own arrays."""
    taken = {"q_table", "visits", *STATE_ARRAYS}
    for name in model_class.extra_tables:
        if not isinstance(name, str) or not name.isidentifier() or name in taken:
            raise TypeError(
                f"{model_class.__name__}.extra_tables holds {name!r}, not a free array name "
                f"(an identifier other than {sorted(taken)})"
            )


def model_to_file(
    model: TabularAlgorithm, exclude: frozenset[str]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Everything needed to rebuild ``model`` exactly, as ``data`` fields and arrays, less ``exclude``.

    :raises ValueError: for a table (or extra table) holding NaN or inf
    """
    check_extra_table_names(type(model))
    table = model.policy.q_table
    arrays = {"q_table": table, "visits": model.policy.visits}
    for name in ("q_table", *model.extra_tables):
        array = arrays.setdefault(name, getattr(model, name))
        try:
            check_table(name, array, table.shape, table.dtype.name)
        except (TypeError, ValueError) as error:
            raise type(error)(f"cannot save {name}: {error}") from None
    arrays["pending_draws"] = np.asarray(model._pending_draws, dtype=np.float64)
    arrays["traces"] = model._traces if model._traces is not None else np.zeros((0, 0))
    data = {
        name: field.to_json(getattr(model, field.attribute))
        for name, field in fields_of(type(model)).items()
        if field.attribute
    }
    data.update(
        algorithm=model.algorithm_name,
        policy_class=POLICY_CLASSES[0],
        policy_kwargs=dict(model.policy_kwargs),
        _stats_window_size=int(model._stats_window_size),
        system_info=system_info(),
    )
    for name in exclude:
        data.pop(name, None)
        arrays.pop(name, None)
    data["excluded"] = sorted(exclude)
    return data, arrays


# ========================================================================== the policy file
POLICY_FIELDS = frozenset({"observation_space", "action_space", "dtype", "max_table_bytes"})


def write_policy_file(path: PathOrFile, policy: Any) -> None:
    """Save a policy's table and spaces (``TabularPolicy.save``).

    :param path: a path or a writable binary file object
    :param policy: the :class:`~tabular_sb3.common.tabular.policies.TabularPolicy`
    """
    data = {
        "observation_space": space_to_json(policy.observation_space),
        "action_space": space_to_json(policy.action_space),
        "dtype": policy.dtype,
        "max_table_bytes": policy.max_table_bytes,
    }
    write_archive(path, data, {"q_table": policy.q_table, "visits": policy.visits}, kind="policy")


def table_dtype(settings: dict[str, Any]) -> str:
    return settings.get("dtype", "float64")
