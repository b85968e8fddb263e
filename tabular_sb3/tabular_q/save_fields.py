"""Checks of a model file's fields that belong to TabularQ: schedules, the generator, configs.

Each takes the field's name and its stored value, and returns the value the model keeps or raises
:class:`~tabular_sb3.common.archive.InvalidModelFile`. The generic ones (ints, spaces) live in
:mod:`tabular_sb3.common.file_fields` and :mod:`tabular_sb3.common.spaces`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.checks import shown
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.env_ids import LoadedEnvSpec
from tabular_sb3.common.file_fields import (
    exact_keys,
    file_finite,
    file_int,
    file_object,
    file_unit,
    from_file,
)
from tabular_sb3.common.presets import EnvSpec
from tabular_sb3.common.schedules import check_step_size, schedule_bounds, schedule_from_json
from tabular_sb3.common.tile_coding import TileCoder

__all__ = [
    "POLICY_CLASS",
    "check_pending_draws",
    "check_traces",
    "discretizer_field",
    "env_spec_field",
    "episode_list",
    "episode_to_json",
    "exploration_schedule_field",
    "learning_rate_field",
    "policy_class_field",
    "q_init_field",
    "rng_state_field",
    "tile_coder_field",
    "waiting_field",
]

#: The only ``policy_class`` a file may name; it is a label, never imported.
POLICY_CLASS = {"__module__": "tabular_sb3.tabular_q.policies", "__name__": "TabularPolicy"}


def _schedule(name: str, value: Any, low: float, high: float) -> Any:
    """A stored number or schedule whose values all lie between ``low`` and ``high``."""
    schedule = from_file(lambda n, v: schedule_from_json(v, n), name, value)
    smallest, largest = schedule_bounds(schedule)
    if smallest < low or largest > high:
        raise InvalidModelFile(f"{name} must stay in [{low}, {high}], got values {smallest} to {largest}")
    return schedule


def learning_rate_field(name: str, value: Any) -> Any:
    """A step size or its schedule, in [0, 1]; one above 1 (saved by an older version) warns."""
    schedule = from_file(lambda n, v: schedule_from_json(v, n), name, value)
    from_file(lambda n, v: check_step_size(n, v, warn_above_one=True), name, schedule)
    return schedule


def exploration_schedule_field(name: str, value: Any) -> Any:
    """Epsilon's schedule: always saved as a schedule object, since a bare number is not callable."""
    if not isinstance(value, dict):
        raise InvalidModelFile(f"{name} must be a schedule object, got {type(value).__name__}")
    return _schedule(name, value, 0.0, 1.0)


def q_init_field(name: str, value: Any) -> float | tuple[float, float]:
    """A number, or a ``[low, high]`` pair with low <= high."""
    if isinstance(value, list):
        if len(value) != 2:
            raise InvalidModelFile(f"{name} must be a number or a [low, high] pair")
        low, high = (file_finite(f"{name}[{i}]", item) for i, item in enumerate(value))
        if low > high:
            raise InvalidModelFile(f"{name} must have low <= high")
        return low, high
    return file_finite(name, value)


def policy_class_field(name: str, value: Any) -> None:
    """Only :data:`POLICY_CLASS` is accepted: the class is never imported from the file."""
    if value != POLICY_CLASS:
        raise InvalidModelFile(f"{name} must be {POLICY_CLASS}, got {shown(value)}")


def rng_state_field(name: str, value: Any) -> dict[str, Any]:
    """A PCG64 state as numpy gives it (``bit_generator.state``)."""
    fields = file_object(value, name)
    exact_keys(name, fields, {"bit_generator", "state", "has_uint32", "uinteger"})
    if fields["bit_generator"] != "PCG64":
        raise InvalidModelFile(
            f"{name}.bit_generator must be 'PCG64', got {shown(fields['bit_generator'], 80)}"
        )
    inner = file_object(fields["state"], f"{name}.state")
    exact_keys(f"{name}.state", inner, {"state", "inc"})
    for key in ("state", "inc"):
        file_int(f"{name}.state.{key}", inner[key], low=0, high=2**128 - 1)
    # PCG64 steps its state by an odd increment (numpy's seeding always makes it odd); an even
    # one, 0 say, gives a generator that repeats a few values forever.
    if inner["inc"] % 2 == 0:
        raise InvalidModelFile(
            f"{name}.state.inc must be odd, as PCG64's increment is, got {shown(inner['inc'])}"
        )
    file_int(f"{name}.has_uint32", fields["has_uint32"], low=0, high=1)
    file_int(f"{name}.uinteger", fields["uinteger"], low=0, high=2**32 - 1)
    return fields


def _from_config(name: str, value: Any, build: Callable[[Any], Any]) -> Any:
    """``build(value)`` for a stored config (None stays None); a refusal as :class:`InvalidModelFile`."""
    if value is None:
        return None
    try:
        return build(value)
    except (TypeError, ValueError, OverflowError) as error:
        # OverflowError: a config checker outside this module may turn 10**400 into a float.
        raise InvalidModelFile(f"{name} is invalid: {error}") from None


def env_spec_field(name: str, value: Any) -> LoadedEnvSpec | None:
    """The preset's env spec, as a :class:`LoadedEnvSpec` that checks its id before making the env."""
    spec = _from_config(name, value, EnvSpec.from_json)
    if spec is None:
        return None
    return LoadedEnvSpec(**{field.name: getattr(spec, field.name) for field in dataclasses.fields(spec)})


def discretizer_field(name: str, value: Any) -> Discretizer | None:
    """A grid's config, or None."""
    return _from_config(name, value, Discretizer.from_config)


def tile_coder_field(name: str, value: Any, max_table_bytes: int | None) -> TileCoder | None:
    """A tile coder's config, or None; its table is held to the model's size limit."""
    return _from_config(name, value, lambda config: TileCoder.from_config(config, max_table_bytes))


def episode_to_json(info: dict[str, Any]) -> dict[str, float]:
    """Monitor's ``r``, ``l``, ``t``, plus any numeric info_keywords; other values cannot be stored."""
    return {
        key: float(value)
        for key, value in info.items()
        if isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
    }


def episode_list(name: str, value: Any) -> list[dict[str, Any]]:
    """A list of episode stats, each with its return ``r`` and length ``l`` (``dump_logs`` reads them)."""
    if not isinstance(value, list):
        raise InvalidModelFile(f"{name} must be a list")
    episodes = []
    for i, item in enumerate(value):
        fields = file_object(item, f"{name}[{i}]")
        for key, number in fields.items():
            file_finite(f"{name}[{i}].{key}", number)
        if not {"r", "l"} <= set(fields):
            raise InvalidModelFile(f"{name}[{i}] must hold an episode's 'r' and 'l'")
        episodes.append(fields)
    return episodes


def check_traces(traces: np.ndarray, n_envs: int, cells: int) -> np.ndarray | None:
    """Saved eligibility traces: an empty array for none, else one replacing trace per env and entry."""
    if traces.size == 0:
        return None
    if traces.shape != (n_envs, cells):
        raise InvalidModelFile(f"traces has shape {traces.shape}, expected {(n_envs, cells)}")
    if not np.all((traces >= 0.0) & (traces <= 1.0)):
        raise InvalidModelFile("traces must lie in [0, 1]")
    return traces


def check_pending_draws(pending: np.ndarray) -> list[float]:
    """Draws taken from the model's generator but not used yet: uniforms in [0, 1)."""
    if pending.ndim != 1 or not np.all((pending >= 0.0) & (pending < 1.0)):
        raise InvalidModelFile("pending_draws must be a 1-D array of uniforms in [0, 1)")
    return pending.tolist()


def waiting_field(name: str, value: Any, n_envs: int, rows: int, n_actions: int) -> list[Any]:
    """SARSA's transitions waiting for their next action: one per env, null or a transition."""
    if not isinstance(value, list) or len(value) != n_envs:
        raise InvalidModelFile(f"{name} must be a list of {n_envs} entries, got {shown(value)}")
    return [
        None if entry is None else _waiting(f"{name}[{env}]", entry, rows, n_actions)
        for env, entry in enumerate(value)
    ]


def _waiting(name: str, entry: Any, rows: int, n_actions: int) -> tuple[Any, ...]:
    keys = {"rows", "action", "reward", "next_rows", "lr"}
    if not isinstance(entry, dict) or set(entry) != keys:
        raise InvalidModelFile(f"{name} must be an object with the keys {sorted(keys)}, got {shown(entry)}")
    state, following = (
        [file_int(f"{name}.{key}", row, low=0, high=rows - 1) for row in _list(f"{name}.{key}", entry[key])]
        for key in ("rows", "next_rows")
    )
    action = file_int(f"{name}.action", entry["action"], low=0, high=n_actions - 1)
    lr = file_unit(f"{name}.lr", entry["lr"])
    return state, action, file_finite(f"{name}.reward", entry["reward"]), following, lr


def _list(name: str, value: Any) -> list[Any]:
    if not isinstance(value, list) or not value:
        raise InvalidModelFile(f"{name} must be a non-empty list, got {shown(value)}")
    return value
