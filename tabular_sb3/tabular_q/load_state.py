"""Reading a model file back: the checks of :mod:`~tabular_sb3.tabular_q.save_schema`'s fields.

:func:`read_model_file` reads the archive, refusing another algorithm's file before any array is
read; :func:`model_state_from_data` checks every field and returns a :class:`ModelState`, which
``TabularQ.load`` applies to the model it builds. A field that ``save(exclude=...)`` left out (the
file's ``excluded`` record) takes the preset's value if the file names a preset, the constructor's
default otherwise; any other missing field is refused as damage.
"""

from __future__ import annotations

import dataclasses
import io
import pathlib
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

import tabular_sb3.tabular_q.save_fields as checks
import tabular_sb3.tabular_q.save_schema as schema
from tabular_sb3.common.archive import (
    HEADER_FIELDS,
    NPY_HEADER_SLACK,
    InvalidModelFile,
    MemberLimit,
    read_archive,
)
from tabular_sb3.common.checks import check_int, shown
from tabular_sb3.common.file_fields import file_bool_list, file_int, file_str
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.spaces import observation_from_json, space_from_json
from tabular_sb3.common.table_file import check_table_arrays as check_arrays_of_shape
from tabular_sb3.common.table_file import stored_table_shape, table_limits, table_settings
from tabular_sb3.tabular_q.policies import TabularPolicy, table_shape

__all__ = [
    "ModelState",
    "build_model",
    "check_algorithm",
    "check_table_arrays",
    "file_algorithm",
    "model_state_from_data",
    "read_model_file",
]

# TabularQ keeps fewer than two blocks of 4096 draws pending (64 KiB); 1 MiB leaves room.
_MAX_PENDING_DRAWS_BYTES = 2**20
_BUFFERS = ("ep_info_buffer", "ep_success_buffer")
Field = Callable[[str, Callable[[str, Any], Any]], Any]


def read_model_file(
    path: str | pathlib.Path | io.BufferedIOBase, model_class: Any, max_table_bytes: int | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a model file for ``model_class``, refusing another algorithm's before any array is read.

    :param path: a path (``path.zip`` is tried too) or a readable binary file
    :param model_class: the class loading it (its ``algorithm_name`` and ``extra_tables``)
    :param max_table_bytes: the largest table accepted (default: the library's table-size limit)
    :return: the ``data`` fields and the arrays by name
    :raises ValueError: for a file of another algorithm, naming both
    :raises InvalidModelFile: for anything wrong in the file
    """
    if max_table_bytes is not None:
        check_int("max_table_bytes", max_table_bytes, low=1)
    extra = schema.extra_tables_of(model_class)

    def limits(data: dict[str, Any]) -> dict[str, MemberLimit]:
        check_algorithm(data, model_class)
        missing = [name for name in ("policy_kwargs", "n_envs") if name not in data]
        if missing:
            raise InvalidModelFile(f"'data' lacks the fields {missing}")
        settings = table_settings("policy_kwargs", data["policy_kwargs"])
        shape, limit = stored_table_shape(data, settings, table_shape, max_table_bytes)
        found = table_limits(shape, settings.get("dtype", "float64"), ("q_table", *extra))
        # One trace per env and table entry; the table-size limit bounds them too.
        n_envs = file_int("n_envs", data.get("n_envs"), low=1)
        cells = int(np.prod(shape))
        found["traces"] = MemberLimit(min(n_envs * cells * 8, limit) + NPY_HEADER_SLACK, ("float64",))
        found["pending_draws"] = MemberLimit(_MAX_PENDING_DRAWS_BYTES, ("float64",))
        return found

    return read_archive(path, "model", limits)


def file_algorithm(data: dict[str, Any]) -> str:
    """The algorithm a file's ``data`` names: its ``algorithm`` field, ``"tabular_q"`` in format 1.

    :param data: the ``data`` fields
    """
    if data.get("format_version") == 1:
        return "tabular_q"
    if "algorithm" not in data:
        raise InvalidModelFile("'data' lacks the fields ['algorithm']")
    return file_str("algorithm", data["algorithm"])


def check_algorithm(data: dict[str, Any], model_class: Any) -> None:
    """Refuse a file of another algorithm than ``model_class``'s, naming both.

    :param data: the ``data`` fields
    :param model_class: the class loading the file
    :raises ValueError: for another algorithm's file
    """
    found, expected = file_algorithm(data), model_class.algorithm_name
    if found != expected:
        raise ValueError(
            f"this file holds a {shown(found, 80)} model; {model_class.__name__}.load cannot load it "
            f"(it loads {expected!r} models); use the class registered as {shown(found, 80)}: "
            f"tabular_sb3.algorithms.get_algorithm({shown(found, 80)}).load(path)"
        )


def check_table_arrays(
    observation_space: Any,
    action_space: Any,
    dtype: str,
    arrays: dict[str, np.ndarray],
    tables: tuple[str, ...] = ("q_table",),
) -> None:
    """Check that the stored tables and visit counts have the shape the stored spaces imply.

    Done before any table is allocated, so a file cannot make the loader allocate more memory than
    the (size-capped) arrays it holds.

    :param observation_space: the stored observation space
    :param action_space: the stored action space
    :param dtype: the table's dtype
    :param arrays: the file's arrays
    :param tables: the arrays of the table's shape and dtype (``q_table`` and any ``extra_tables``)
    """
    try:
        shape = table_shape(observation_space, action_space)
    except TypeError as error:
        raise InvalidModelFile(str(error)) from None
    check_arrays_of_shape(shape, dtype, arrays, tables)


@dataclasses.dataclass
class ModelState:
    """A checked ``data`` member, split into constructor arguments and the rest of the state.

    ``rng_state`` and ``pending_draws`` are None when the file excluded them: the model keeps the
    generator its constructor seeded.
    """

    constructor_arguments: dict[str, Any]
    observation_space: spaces.Space
    action_space: spaces.Space
    n_envs: int
    attributes: dict[str, Any]
    rng_state: dict[str, Any] | None
    pending_draws: list[float] | None

    def apply(self, model: Any) -> None:
        """Set the counters, exploration state, buffers, extra tables and generator state on ``model``.

        :param model: the model ``load`` built from :attr:`constructor_arguments`
        """
        for name, value in self.attributes.items():
            if name in _BUFFERS and value is not None:
                value = deque(value, maxlen=model._stats_window_size)
            setattr(model, name, value)
        if self.rng_state is not None:
            model._rng.bit_generator.state = self.rng_state
        if self.pending_draws is not None:
            model._pending_draws = list(self.pending_draws)


def model_state_from_data(
    data: dict[str, Any],
    arrays: dict[str, np.ndarray],
    custom_objects: dict[str, Any],
    extra_tables: tuple[str, ...] = (),
) -> ModelState:
    """Check every field of a model file's ``data`` and turn it into a :class:`ModelState`.

    :param data: the parsed ``data`` member
    :param arrays: the file's arrays (``pending_draws``, ``traces`` and the tables)
    :param custom_objects: fields to take from the caller instead of the file (SB3's meaning)
    :param extra_tables: the arrays of the table's shape the model class keeps beside ``q_table``
    :return: the checked state
    """
    excluded = _check_fields(data, arrays, custom_objects)
    trusted = dict(custom_objects)

    def field(name: str, check: Callable[[str, Any], Any]) -> Any:
        return trusted[name] if name in trusted else check(name, data[name])

    def present(name: str) -> bool:
        return name in data or name in trusted

    field("policy_class", checks.policy_class_field)
    observation_space = field("observation_space", lambda n, v: space_from_json(v, n))
    action_space = field("action_space", lambda n, v: space_from_json(v, n))
    policy_kwargs = field("policy_kwargs", table_settings)
    tables = ("q_table", *extra_tables)
    check_table_arrays(observation_space, action_space, policy_kwargs.get("dtype", "float64"), arrays, tables)
    n_envs = field("n_envs", lambda n, v: file_int(n, v, low=1))
    arguments = {
        argument: field(name, check) for name, (argument, check) in schema.ARGUMENTS.items() if present(name)
    }
    arguments["policy_kwargs"] = policy_kwargs
    if present("system_info"):
        field("system_info", file_str)
    attributes = {name: field(name, check) for name, check in schema.ATTRIBUTES.items() if present(name)}
    arguments.update(_preset_arguments(excluded, attributes.get("env_spec")))
    attributes.update(_state_attributes(field, present, observation_space, n_envs, policy_kwargs))
    if "traces" in arrays:
        attributes["_traces"] = checks.check_traces(arrays["traces"], n_envs, arrays["q_table"].size)
    attributes.update({name: arrays[name] for name in extra_tables})
    if present("pending_updates"):
        rows, n_actions = arrays["q_table"].size // arrays["q_table"].shape[-1], arrays["q_table"].shape[-1]
        waiting = _nullable(lambda n, v: checks.waiting_field(n, v, n_envs, rows, n_actions))
        attributes["_pending_updates"] = field("pending_updates", waiting)
    return ModelState(
        constructor_arguments=arguments,
        observation_space=observation_space,
        action_space=action_space,
        n_envs=n_envs,
        attributes=attributes,
        rng_state=field("rng_state", checks.rng_state_field) if present("rng_state") else None,
        pending_draws=checks.check_pending_draws(arrays["pending_draws"])
        if "pending_draws" in arrays
        else None,
    )


def build_model(
    model_class: Any,
    state: ModelState,
    arrays: dict[str, np.ndarray],
    overrides: dict[str, Any],
    device: Any,
    rebuild_exploration: bool,
) -> Any:
    """Build a model of ``model_class`` from a checked file, as ``load`` returns it (without an env).

    :param model_class: the class loading the file
    :param state: the checked state (:func:`model_state_from_data`)
    :param arrays: the file's checked arrays
    :param overrides: the hyperparameters given to ``load``, which replace the stored ones
    :param device: ``load``'s device argument
    :param rebuild_exploration: keep the exploration schedule the overrides rebuilt, not the stored one
    :return: the model
    """
    stored_kwargs = state.constructor_arguments["policy_kwargs"]
    if "policy_kwargs" in overrides and overrides.pop("policy_kwargs") != stored_kwargs:
        raise ValueError(f"policy_kwargs must equal the stored ones, {stored_kwargs}")
    arguments = {**state.constructor_arguments, **overrides}
    learning_rate = arguments.pop("learning_rate", None)
    # A file's step size was checked as stored (one above 1 from an older version loads with a
    # warning); one given here, or the default of an excluded one, is checked by the constructor.
    from_file = learning_rate is not None and "learning_rate" not in overrides
    model = model_class(
        policy=TabularPolicy,
        env=None,
        device=device,
        _init_setup_model=False,
        learning_rate=0.0 if from_file else learning_rate,
        **arguments,
    )
    if from_file:
        model.learning_rate = learning_rate
    model.observation_space = state.observation_space
    model.action_space = state.action_space
    model.n_envs = state.n_envs
    # No seed while the model is built: loading leaves the global generators alone, and the
    # model's own generator comes back from the file.
    seed, model.seed = model.seed, None
    model._setup_model()
    model.seed = seed
    model.policy.set_arrays(arrays)
    rebuilt_schedule = model.exploration_schedule
    state.apply(model)
    model._sync_encoder()
    if rebuild_exploration:
        model.exploration_schedule = rebuilt_schedule
    return model


def _state_attributes(
    field: Field,
    present: Callable[[str], bool],
    observation_space: Any,
    n_envs: int,
    settings: dict[str, Any],
) -> dict[str, Any]:
    """The fields checked against the spaces or the table limit: tile coder, last observation, buffers."""
    found: dict[str, Any] = {}
    table_limit = settings.get("max_table_bytes")
    if present("tile_coder"):
        found["tile_coder"] = field("tile_coder", lambda n, v: checks.tile_coder_field(n, v, table_limit))
    last_obs = _nullable(lambda n, v: observation_from_json(n, v, observation_space, n_envs))
    found["_last_obs"] = field("_last_obs", last_obs) if present("_last_obs") else None
    for name, check in zip(_BUFFERS, (checks.episode_list, file_bool_list), strict=True):
        if present(name):
            found[name] = field(name, _nullable(check))
    return found


def _nullable(check: Callable[[str, Any], Any]) -> Callable[[str, Any], Any]:
    """``check`` for a field that format 2 writes as null when the model has no value."""
    return lambda name, value: None if value is None else check(name, value)


def _check_fields(
    data: dict[str, Any], arrays: dict[str, np.ndarray], custom_objects: dict[str, Any]
) -> set[str]:
    """Refuse missing and unknown fields and array members; return the fields the file excluded."""
    version = data["format_version"]
    if version == 1:
        required, known, excluded = schema.FORMAT_1_REQUIRED, schema.FORMAT_1_KNOWN, set()
    else:
        excluded = _excluded_record(data, arrays)
        required, known = schema.FORMAT_2_FIELDS - excluded, schema.FORMAT_2_FIELDS
    missing = required - set(data) - set(custom_objects)
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {sorted(missing)}")
    unknown = set(data) - known - HEADER_FIELDS
    if unknown:
        raise InvalidModelFile(
            f"'data' has fields unknown to format_version {version}: {shown(sorted(unknown))}"
        )
    for member in ("pending_draws", "traces"):
        if member not in arrays and member not in excluded:
            raise InvalidModelFile(f"the member '{member}.npy' is missing")
    return excluded


def _excluded_record(data: dict[str, Any], arrays: dict[str, np.ndarray]) -> set[str]:
    """The file's ``excluded`` record: names ``save(exclude=...)`` may leave out, none of them present."""
    if "excluded" not in data:
        raise InvalidModelFile("'data' lacks the fields ['excluded']")
    record = data["excluded"]
    if not isinstance(record, list) or not all(isinstance(name, str) for name in record):
        raise InvalidModelFile(f"'excluded' must be a list of field names, got {shown(record, 80)}")
    excluded = set(record)
    if len(excluded) != len(record):
        raise InvalidModelFile(f"'excluded' names a field twice: {shown(record)}")
    not_excludable = excluded - schema.EXCLUDABLE
    if not_excludable:
        raise InvalidModelFile(f"'excluded' names {shown(sorted(not_excludable))}, which every file holds")
    held = excluded & (set(data) | set(arrays))
    if held:
        raise InvalidModelFile(f"'excluded' names {shown(sorted(held))}, which the file holds too")
    return excluded


def _preset_arguments(excluded: set[str], env_spec: Any) -> dict[str, Any]:
    """The preset's values of the excluded hyperparameters, if the file names a preset."""
    wanted = {schema.ARGUMENTS[name][0] for name in excluded if name in schema.ARGUMENTS}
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
