"""The checks of a model file's own fields: schedules, the generator, configs, waiting transitions.

Each takes the field's name, its stored value and the :class:`Stored` facts the file declared
(spaces, number of envs, table settings), and returns the value the model keeps or raises
:class:`~tabular_sb3.common.archive.InvalidModelFile`. The generic ones (ints, strings, spaces)
are in :mod:`tabular_sb3.common.file_fields` and :mod:`tabular_sb3.common.spaces`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.checks import shown
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.env_ids import LoadedEnvSpec
from tabular_sb3.common.env_spec import EnvSpec
from tabular_sb3.common.file_fields import (
    exact_keys,
    file_finite,
    file_int,
    file_object,
    file_unit,
    from_file,
)
from tabular_sb3.common.schedules import check_step_size, schedule_bounds, schedule_from_json
from tabular_sb3.common.spaces import observation_from_json
from tabular_sb3.common.tile_coding import TileCoder, TileSpace

__all__ = [
    "Check",
    "Stored",
    "check_grid_fits",
    "discretizer_field",
    "env_spec_field",
    "episode_list",
    "exploration_schedule_field",
    "last_obs_field",
    "learning_rate_field",
    "q_init_field",
    "rng_state_field",
    "tile_coder_field",
    "waiting_field",
    "waiting_transition",
]


class Stored(NamedTuple):
    """What a file declares about its table, read before the fields that depend on it."""

    observation_space: spaces.Space
    action_space: spaces.Space
    n_envs: int
    max_table_bytes: int | None
    #: The table's ``(rows, n_actions)``.
    rows: int
    n_actions: int


#: A field's check: ``check(name, value, stored) -> the value the model keeps``.
Check = Callable[[str, Any, Stored], Any]


def _schedule(name: str, value: Any, low: float, high: float) -> Any:
    schedule = from_file(lambda n, v: schedule_from_json(v, n), name, value)
    smallest, largest = schedule_bounds(schedule)
    if smallest < low or largest > high:
        raise InvalidModelFile(f"{name} must stay in [{low}, {high}], got values {smallest} to {largest}")
    return schedule


def learning_rate_field(name: str, value: Any, stored: Stored) -> Any:
    """A step size or its schedule, in [0, 1]; one above 1 (saved by an older version) warns."""
    schedule = from_file(lambda n, v: schedule_from_json(v, n), name, value)
    from_file(lambda n, v: check_step_size(n, v, warn_above_one=True), name, schedule)
    return schedule


def exploration_schedule_field(name: str, value: Any, stored: Stored) -> Any:
    """Epsilon's schedule: always saved as a schedule object, since a bare number is not callable."""
    if not isinstance(value, dict):
        raise InvalidModelFile(f"{name} must be a schedule object, got {type(value).__name__}")
    return _schedule(name, value, 0.0, 1.0)


def q_init_field(name: str, value: Any, stored: Stored) -> float | tuple[float, float]:
    """A number, or a ``[low, high]`` pair with low <= high."""
    if isinstance(value, list):
        if len(value) != 2:
            raise InvalidModelFile(f"{name} must be a number or a [low, high] pair")
        low, high = (file_finite(f"{name}[{i}]", item) for i, item in enumerate(value))
        if low > high:
            raise InvalidModelFile(f"{name} must have low <= high")
        return low, high
    return file_finite(name, value)


def rng_state_field(name: str, value: Any, stored: Stored) -> dict[str, Any]:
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


def env_spec_field(name: str, value: Any, stored: Stored) -> LoadedEnvSpec | None:
    """The preset's env spec, as a :class:`LoadedEnvSpec` that checks its id before making the env."""
    spec = _from_config(name, value, EnvSpec.from_json)
    if spec is None:
        return None
    return LoadedEnvSpec(**{field.name: getattr(spec, field.name) for field in dataclasses.fields(spec)})


def discretizer_field(name: str, value: Any, stored: Stored) -> Discretizer | None:
    """A grid's config, or None; its grid must index the table's rows."""
    grid = _from_config(name, value, Discretizer.from_config)
    if grid is not None:
        check_grid_fits(name, grid, stored.observation_space)
    return grid


def check_grid_fits(name: str, grid: Discretizer, space: spaces.Space) -> None:
    """Refuse a grid whose cells are not the observation space's values (``predict`` would read
    other rows than learning wrote)."""
    if isinstance(space, spaces.MultiDiscrete):
        fits = list(grid.bins) == space.nvec.tolist() and not np.any(space.start)
    else:
        fits = isinstance(space, spaces.Discrete) and grid.n_states == space.n and space.start == 0
    if not fits:
        raise InvalidModelFile(f"{name}'s grid of {list(grid.bins)} bins does not index {space}")


def tile_coder_field(name: str, value: Any, stored: Stored) -> TileCoder | None:
    """A tile coder's config, or None; held to the model's table-size limit, and it must make the
    stored tile space."""
    coder = _from_config(name, value, lambda config: TileCoder.from_config(config, stored.max_table_bytes))
    space = stored.observation_space
    if coder is not None and coder.space != space:
        raise InvalidModelFile(f"{name} makes {coder.space}, but the table is for {space}")
    return coder


def last_obs_field(name: str, value: Any, stored: Stored) -> Any:
    """The VecEnv's last observation, one per env, within the observation space (or None)."""
    if value is None:
        return None
    return observation_from_json(name, value, stored.observation_space, stored.n_envs)


def episode_list(name: str, value: Any, stored: Stored) -> list[dict[str, Any]] | None:
    """A list of episode stats, each with its return ``r`` and length ``l`` (``dump_logs`` reads them)."""
    if value is None:
        return None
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


def waiting_field(name: str, value: Any, stored: Stored) -> list[Any] | None:
    """Transitions waiting for their next action (SARSA's): one entry, null or a transition, per env
    of the run that left them; their number may differ from ``n_envs`` (a model loaded on another
    number of envs and saved before it learned: its next ``learn`` learns them at once)."""
    if value is None:
        return None
    if not isinstance(value, list) or not value:
        raise InvalidModelFile(f"{name} must be a non-empty list of entries, one per env, got {shown(value)}")
    return [
        None if entry is None else _waiting(f"{name}[{env}]", entry, stored)
        for env, entry in enumerate(value)
    ]


def waiting_transition(name: str, entry: Any, stored: Stored) -> tuple[Any, ...]:
    """One waiting transition, ``{rows, action, reward, next_rows, lr}``, as the model keeps it: an
    entry of :func:`waiting_field`, or of an algorithm's own field (n-step SARSA's windows)."""
    return _waiting(name, entry, stored)


def _waiting(name: str, entry: Any, stored: Stored) -> tuple[Any, ...]:
    keys = {"rows", "action", "reward", "next_rows", "lr"}
    if not isinstance(entry, dict) or set(entry) != keys:
        raise InvalidModelFile(f"{name} must be an object with the keys {sorted(keys)}, got {shown(entry)}")
    state, following = (_state_rows(f"{name}.{key}", entry[key], stored) for key in ("rows", "next_rows"))
    action = file_int(f"{name}.action", entry["action"], low=0, high=stored.n_actions - 1)
    lr = file_unit(f"{name}.lr", entry["lr"])
    return state, action, file_finite(f"{name}.reward", entry["reward"]), following, lr


def _state_rows(name: str, value: Any, stored: Stored) -> list[int]:
    """A state's active rows: one row on a grid; one per tiling, each in its tiling, under tile coding."""
    space = stored.observation_space
    n_active = space.n_tilings if isinstance(space, TileSpace) else 1
    if not isinstance(value, list) or len(value) != n_active:
        raise InvalidModelFile(f"{name} must be a list of {n_active} table rows, got {shown(value)}")
    rows = [file_int(f"{name}[{i}]", row, low=0, high=stored.rows - 1) for i, row in enumerate(value)]
    if isinstance(space, TileSpace) and any(
        row // space.tiles_per_tiling != tiling for tiling, row in enumerate(rows)
    ):
        raise InvalidModelFile(f"{name} must hold one row of each tiling, in order, got {shown(rows)}")
    return rows


def traces_array(traces: np.ndarray, stored: Stored) -> np.ndarray | None:
    """Saved eligibility traces: an empty array for none, else one replacing trace per env and entry."""
    if traces.size == 0:
        return None
    expected = (stored.n_envs, stored.rows * stored.n_actions)
    if traces.shape != expected:
        raise InvalidModelFile(f"traces has shape {traces.shape}, expected {expected}")
    if not np.all((traces >= 0.0) & (traces <= 1.0)):
        raise InvalidModelFile("traces must lie in [0, 1]")
    return traces


def pending_draws_array(pending: np.ndarray) -> list[float]:
    """Draws taken from the model's generator but not used yet: uniforms in [0, 1)."""
    if pending.ndim != 1 or not np.all((pending >= 0.0) & (pending < 1.0)):
        raise InvalidModelFile("pending_draws must be a 1-D array of uniforms in [0, 1)")
    return pending.tolist()
