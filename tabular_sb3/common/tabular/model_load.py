"""Reading the model file and the policy file: every field and array checked before anything is
built (:func:`read_model_file`), then the model built from them (:func:`build_model`).

The schema and the writers are in :mod:`~tabular_sb3.common.tabular.model_file`; ``custom_objects``
go through the same checks as the file's fields.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from tabular_sb3.common.archive import (
    HEADER_FIELDS,
    NPY_HEADER_SLACK,
    InvalidModelFile,
    MemberLimit,
    read_archive,
    system_info,
)
from tabular_sb3.common.checks import DEFAULT_MAX_TABLE_BYTES, check_int, check_table, check_table_size, shown
from tabular_sb3.common.file_fields import exact_keys, file_int, file_str, from_file
from tabular_sb3.common.spaces import space_from_json
from tabular_sb3.common.table_spaces import table_shape
from tabular_sb3.common.tabular.field_names import check_names, custom_fields, preset_arguments
from tabular_sb3.common.tabular.file_checks import Stored, pending_draws_array, traces_array
from tabular_sb3.common.tabular.model_file import (
    POLICY_FIELDS,
    TABLE_FIELDS,
    Field,
    PathOrFile,
    check_extra_table_names,
    fields_of,
    table_dtype,
    table_settings,
)

if TYPE_CHECKING:
    from gymnasium.vector import VectorEnv
    from stable_baselines3.common.type_aliases import GymEnv

    from tabular_sb3.common.tabular.base import TabularAlgorithm

__all__ = [
    "LoadedModel",
    "build_model",
    "check_algorithm",
    "load_model",
    "read_model_file",
    "read_policy_file",
]

# Fewer than two blocks of 4096 draws wait at a time (64 KiB); 1 MiB leaves room.
_MAX_PENDING_DRAWS_BYTES = 2**20


@dataclasses.dataclass
class LoadedModel:
    """A checked model file: constructor arguments, attributes, arrays (see :func:`build_model`)."""

    stored: Stored
    arguments: dict[str, Any]
    attributes: dict[str, Any]
    arrays: dict[str, np.ndarray]
    system_info: str | None = None


def read_model_file(
    path: PathOrFile,
    model_class: type[TabularAlgorithm],
    custom_objects: dict[str, Any] | None = None,
    max_table_bytes: int | None = None,
) -> LoadedModel:
    """Read and check a model file for ``model_class``; nothing is built yet.

    Another algorithm's file is refused before any array is read; ``custom_objects`` replace
    stored fields, checked as the file's would be (a ``ValueError`` naming the key).

    :raises InvalidModelFile: for anything wrong in the file
    """
    if max_table_bytes is not None:
        check_int("max_table_bytes", max_table_bytes, low=1)
    check_extra_table_names(model_class)
    fields = fields_of(model_class)
    custom = custom_fields(custom_objects, fields)
    extra = model_class.extra_tables
    data, arrays = read_archive(
        path, "model", lambda data: _member_limits(data, model_class, max_table_bytes)
    )
    excluded = check_names(data, arrays, custom, fields)
    values = {name: value for name, value in data.items() if name in fields}
    values.update(custom)

    def field(name: str, stored: Stored | None = None) -> Any:
        """The checked value of a field; a ``custom_objects`` entry's error is a ``ValueError``."""
        where = name if name not in custom else f"custom_objects[{name!r}]"
        try:
            return fields[name].check(where, values[name], stored)  # type: ignore[arg-type]
        except InvalidModelFile as error:
            if name not in custom:
                raise
            raise ValueError(error.reason) from None

    settings = field("policy_kwargs")
    if "policy_class" in values:
        field("policy_class")
    observation_space, action_space = field("observation_space"), field("action_space")
    shape = _shape(observation_space, action_space)
    limit = settings.get("max_table_bytes")
    stored = Stored(
        observation_space, action_space, field("n_envs"), limit, int(np.prod(shape[:-1])), shape[-1]
    )
    for name in ("q_table", *extra, "visits"):
        dtype = "int64" if name == "visits" else table_dtype(settings)
        check_table(name, _member(arrays, name), shape, dtype, InvalidModelFile)
    checked = {name: field(name, stored) for name in values if name not in TABLE_FIELDS}
    try:
        model_class._check_extra_tables({name: arrays[name] for name in ("q_table", *extra)})
    except ValueError as error:
        raise InvalidModelFile(str(error)) from None
    return _loaded(stored, settings, checked, excluded, arrays, extra, fields)


def _member_limits(
    data: dict[str, Any], model_class: type[TabularAlgorithm], max_table_bytes: int | None
) -> dict[str, MemberLimit]:
    """The largest each array of the file may be, from its ``data`` (refused before any is read)."""
    check_algorithm(data, model_class)
    missing = [name for name in ("policy_kwargs", "n_envs") if name not in data]
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {missing}")
    settings = table_settings("policy_kwargs", data["policy_kwargs"])
    shape, limit = _declared_shape(data, settings, max_table_bytes)
    found = _table_limits(shape, table_dtype(settings), ("q_table", *model_class.extra_tables))
    cells, n_envs = int(np.prod(shape)), file_int("n_envs", data["n_envs"], low=1)
    found["traces"] = MemberLimit(min(n_envs * cells * 8, limit) + NPY_HEADER_SLACK, ("float64",))
    found["pending_draws"] = MemberLimit(_MAX_PENDING_DRAWS_BYTES, ("float64",))
    return found


def _loaded(
    stored: Stored,
    settings: dict[str, Any],
    checked: dict[str, Any],
    excluded: set[str],
    arrays: dict[str, np.ndarray],
    extra: tuple[str, ...],
    fields: dict[str, Field],
) -> LoadedModel:
    """The checked fields sorted into constructor arguments and attributes."""
    saved_system = checked.pop("system_info", None)
    arguments: dict[str, Any] = {
        str(f.argument): checked.pop(name) for name, f in fields.items() if f.argument and name in checked
    }
    arguments.update(policy_kwargs=settings, **preset_arguments(excluded, checked.get("env_spec")))
    attributes: dict[str, Any] = {
        str(fields[name].attribute): value for name, value in checked.items() if fields[name].attribute
    }
    attributes.update(
        observation_space=stored.observation_space, action_space=stored.action_space, n_envs=stored.n_envs
    )
    if "traces" in arrays:
        attributes["_traces"] = traces_array(arrays["traces"], stored)
    if "pending_draws" in arrays:
        attributes["_pending_draws"] = pending_draws_array(arrays["pending_draws"])
    tables = {name: arrays[name] for name in ("q_table", "visits", *extra)}
    return LoadedModel(stored, arguments, attributes, tables, saved_system)


def build_model(
    model_class: type[TabularAlgorithm],
    loaded: LoadedModel,
    overrides: dict[str, Any],
    device: Any,
    rebuild_exploration: bool,
) -> TabularAlgorithm:
    """The model ``load`` returns (without an env), built from a checked file.

    :param model_class: the class loading the file
    :param loaded: the checked file (:func:`read_model_file`)
    :param overrides: the hyperparameters given to ``load``, which replace the stored ones
    :param device: ``load``'s device argument
    :param rebuild_exploration: keep the exploration schedule the overrides rebuilt, not the stored one
    """
    stored_kwargs = loaded.arguments["policy_kwargs"]
    if "policy_kwargs" in overrides and overrides.pop("policy_kwargs") != stored_kwargs:
        raise ValueError(f"policy_kwargs must equal the stored ones, {stored_kwargs}")
    arguments = {**loaded.arguments, **overrides}
    learning_rate = arguments.pop("learning_rate", None)
    # A file's step size was checked as stored (one above 1 from an older version loads with a
    # warning); one given here, or the default of an excluded one, is checked by the constructor.
    from_file = learning_rate is not None and "learning_rate" not in overrides
    model = model_class(
        env=None,
        device=device,
        _init_setup_model=False,
        learning_rate=0.0 if from_file else learning_rate,
        **arguments,
    )
    if from_file:
        model.learning_rate = learning_rate
    attributes = dict(loaded.attributes)
    model.observation_space = attributes.pop("observation_space")
    model.action_space = attributes.pop("action_space")
    model.n_envs = attributes.pop("n_envs")
    # No seed while the model is built: loading leaves the global generators alone, and the
    # model's own generator comes back from the file.
    seed, model.seed = model.seed, None
    model._setup_model()
    model.seed = seed
    model.policy.set_arrays({name: loaded.arrays[name] for name in ("q_table", "visits")})
    rebuilt_schedule = model.exploration_schedule
    rng_state = attributes.pop("_rng", None)
    if rng_state is not None:
        model._rng.bit_generator.state = rng_state
    for name in ("ep_info_buffer", "ep_success_buffer"):
        if attributes.get(name) is not None:
            attributes[name] = deque(attributes[name], maxlen=model._stats_window_size)
    for name, value in {**attributes, **{name: loaded.arrays[name] for name in model.extra_tables}}.items():
        setattr(model, name, value)
    model._sync_encoder()
    if rebuild_exploration:
        model.exploration_schedule = rebuilt_schedule
    return model


def load_model(
    model_class: type[TabularAlgorithm],
    path: PathOrFile,
    env: GymEnv | VectorEnv | None,
    device: Any,
    custom_objects: dict[str, Any] | None,
    print_system_info: bool,
    force_reset: bool,
    max_table_bytes: int | None,
    overrides: dict[str, Any],
    rebuild_exploration: bool,
) -> TabularAlgorithm:
    """``TabularAlgorithm.load``, its arguments checked: read and check the file, build the model,
    attach ``env``."""
    loaded = read_model_file(path, model_class, custom_objects, max_table_bytes)
    wrapped = None if env is None else model_class._wrap_env(env, int(loaded.arguments.get("verbose", 0)))
    if print_system_info:
        print("== SAVED SYSTEM INFO ==")
        print(loaded.system_info or "(not stored)")
        print("== CURRENT SYSTEM INFO ==")
        print(system_info())
    model = build_model(model_class, loaded, overrides, device, rebuild_exploration)
    if wrapped is not None:
        model._check_env(wrapped)
        if force_reset or wrapped.num_envs != model.n_envs:
            model._last_obs = None
        model.env = wrapped
        model.n_envs = wrapped.num_envs
    return model


def read_policy_file(path: PathOrFile) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and check a policy file: the policy's constructor arguments, and its two arrays.

    :param path: a path or a readable binary file object
    :raises InvalidModelFile: for anything wrong in the file
    """

    def settings_of(data: dict[str, Any]) -> dict[str, Any]:
        exact_keys("data", data, POLICY_FIELDS | HEADER_FIELDS)
        return table_settings("data", {key: data[key] for key in ("dtype", "max_table_bytes")})

    def limits(data: dict[str, Any]) -> dict[str, MemberLimit]:
        settings = settings_of(data)
        shape, _ = _declared_shape(data, settings, None)
        return _table_limits(shape, table_dtype(settings), ("q_table",))

    data, arrays = read_archive(path, "policy", limits)
    settings = settings_of(data)
    shape, _ = _declared_shape(data, settings, None)
    for name in ("q_table", "visits"):
        check_table(
            name,
            _member(arrays, name),
            shape,
            "int64" if name == "visits" else table_dtype(settings),
            InvalidModelFile,
        )
    arguments = {
        "observation_space": space_from_json(data["observation_space"], "observation_space"),
        "action_space": space_from_json(data["action_space"], "action_space"),
        **settings,
    }
    return arguments, {name: arrays[name] for name in ("q_table", "visits")}


def _shape(observation_space: Any, action_space: Any) -> tuple[int, ...]:
    try:
        return table_shape(observation_space, action_space)
    except TypeError as error:
        raise InvalidModelFile(str(error)) from None


def _declared_shape(
    data: dict[str, Any], settings: dict[str, Any], limit: int | None
) -> tuple[tuple[int, ...], int]:
    """The table shape the stored spaces declare, refused over the smaller of the caller's size
    limit (the library's by default) and the one stored with it."""
    missing = [key for key in ("observation_space", "action_space") if key not in data]
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {missing}")
    observation_space = space_from_json(data["observation_space"], "observation_space")
    shape = _shape(observation_space, space_from_json(data["action_space"], "action_space"))
    limit = min(DEFAULT_MAX_TABLE_BYTES if limit is None else limit, settings.get("max_table_bytes", 2**63))
    from_file(lambda n, v: check_table_size(v, np.dtype(table_dtype(settings)).type, limit), "table", shape)
    return shape, limit


def _table_limits(shape: tuple[int, ...], dtype: str, tables: tuple[str, ...]) -> dict[str, MemberLimit]:
    cells = int(np.prod(shape))
    limit = MemberLimit(cells * np.dtype(dtype).itemsize + NPY_HEADER_SLACK, (dtype,))
    return {**dict.fromkeys(tables, limit), "visits": MemberLimit(cells * 8 + NPY_HEADER_SLACK, ("int64",))}


def check_algorithm(data: dict[str, Any], model_class: type[TabularAlgorithm]) -> None:
    """Refuse a file of another algorithm than ``model_class``'s, naming both."""
    if data.get("format_version") == 1:
        found = "tabular_q"  # format 1 knew one algorithm
    elif "algorithm" not in data:
        raise InvalidModelFile("'data' lacks the fields ['algorithm']")
    else:
        found = file_str("algorithm", data["algorithm"])
    if found != model_class.algorithm_name:
        raise ValueError(
            f"this file holds a {shown(found, 80)} model; {model_class.__name__}.load cannot load it "
            f"(it loads "
            f"{model_class.algorithm_name!r} models); use the class registered as {shown(found, 80)}: "
            f"tabular_sb3.algorithms.get_algorithm({shown(found, 80)}).load(path)"
        )


def _member(arrays: dict[str, np.ndarray], name: str) -> np.ndarray:
    if name not in arrays:
        raise InvalidModelFile(f"the member '{name}.npy' is missing")
    return arrays[name]
