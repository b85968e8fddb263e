"""The pickle-free model file: a zip of one JSON ``data`` member and ``.npy`` arrays.

SB3's zip stores every non-JSON value with cloudpickle, and unpickles it on load, so a planted
payload runs during ``DQN.load()``. A tabular model is plain numbers, so this format stores only
JSON and ``.npy`` arrays (read with ``allow_pickle=False``), checks every field before using it, and
never imports or calls anything named in the file. Every problem raises
:class:`InvalidModelFile`, a ``ValueError`` whose message starts with
"not a valid TabularQ model file".

Members of a model file:

- ``data``: JSON. Keys use SB3's names where they mean the same thing (``observation_space``,
  ``num_timesteps``, ``learning_rate``, ``exploration_rate``, ...), plus ``format_version``,
  ``file_kind`` and ``checksums`` (SHA-256 of each ``.npy`` member).
- ``q_table.npy``, ``visits.npy``: the table and its visit counts.
- ``pending_draws.npy``: random draws already taken from the model's generator but not yet used.
- ``_stable_baselines3_version`` and ``system_info.txt``, as SB3 writes them, for tools that read them.

Every member's size is capped (from the table the stored spaces describe) before it is
decompressed. ``docs/guide/save_format.md`` describes the format in full.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import pathlib
import platform
import tokenize
import zipfile
from collections import deque
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, BinaryIO

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
from gymnasium import spaces

from tabular_sb3.common.checks import (
    DEFAULT_MAX_TABLE_BYTES,
    check_finite,
    check_int,
    check_range,
    check_str,
    check_table_size,
    check_unit_interval,
    shown,
)
from tabular_sb3.common.files import open_regular_file, path_or_file, write_atomically
from tabular_sb3.presets import EnvSpec
from tabular_sb3.schedules import check_step_size, schedule_bounds, schedule_from_json, schedule_to_json
from tabular_sb3.tile_coding import TileSpace
from tabular_sb3.version import __version__

if TYPE_CHECKING:
    from tabular_sb3.tabular_q.tabular_q import TabularQ

__all__ = [
    "FORMAT_VERSION",
    "OPTIONAL_FIELDS",
    "InvalidModelFile",
    "ModelState",
    "check_env_id",
    "check_table_arrays",
    "model_state_from_data",
    "model_to_data",
    "policy_arguments_from_data",
    "read_archive",
    "space_from_json",
    "space_to_json",
    "system_info",
    "write_archive",
]

#: The version of the file layout this library writes. Files with a newer version are refused.
FORMAT_VERSION = 1
#: Fields that ``save(exclude=...)`` may leave out; the others are needed to rebuild the model.
OPTIONAL_FIELDS = frozenset(
    {"_last_obs", "ep_info_buffer", "ep_success_buffer", "system_info", "tensorboard_log"}
)
#: The ``data`` member is small (hyperparameters, counters, a few episode stats); cap it anyway.
MAX_DATA_BYTES = 64 * 2**20
# Room for a .npy header beyond the array's own bytes.
_NPY_HEADER_SLACK = 4096
# TabularQ keeps fewer than two blocks of 4096 draws pending (64 KiB); 1 MiB leaves room.
_MAX_PENDING_DRAWS_BYTES = 2**20
# JSON integers are unbounded; every int the model keeps must fit numpy's int64.
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_ARRAY_DTYPES = {
    "q_table": ("float64", "float32"),
    "visits": ("int64",),
    "pending_draws": ("float64",),
    "traces": ("float64",),
}
_SB3_MEMBERS = ("policy.pth", "pytorch_variables.pth", "policy.optimizer.pth")


class InvalidModelFile(ValueError):
    """A file that is not a valid TabularQ model (or policy) file, with the reason."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"not a valid TabularQ model file: {reason}")


# ===================================================================== archive I/O
def write_archive(
    path: str | pathlib.Path | io.BufferedIOBase,
    data: dict[str, Any],
    arrays: dict[str, np.ndarray],
    kind: str,
) -> None:
    """Write ``data`` (JSON) and ``arrays`` (``.npy``) to a zip, atomically for paths.

    :param path: a path (``.zip`` is appended when it has no suffix, as in SB3) or a binary file
    :param data: JSON-ready fields
    :param arrays: named arrays; none may hold objects
    :param kind: ``"model"`` or ``"policy"``, checked again on load
    :raises TypeError: if ``path`` is neither a str, an ``os.PathLike`` nor a binary file object
    :raises OSError: naming ``path`` if it cannot be written there (before anything is written)
    """
    target = path_or_file("path", path, "w")
    members = {f"{name}.npy": _npy_bytes(array) for name, array in arrays.items()}
    data = {
        **data,
        "format_version": FORMAT_VERSION,
        "file_kind": kind,
        "tabular_sb3_version": __version__,
        "checksums": {name: hashlib.sha256(content).hexdigest() for name, content in members.items()},
    }
    try:
        encoded = json.dumps(data, indent=2, allow_nan=False).encode()
    except (TypeError, ValueError) as error:
        raise ValueError(f"cannot save the model as JSON: {error}") from None
    members = {"data": encoded, **members, "_stable_baselines3_version": sb3.__version__.encode()}
    members["system_info.txt"] = system_info().encode()
    if isinstance(target, pathlib.Path):
        write_atomically(_with_zip_suffix(target), lambda file: _write_zip(file, members))
    else:
        _write_zip(target, members)


def _write_zip(file: Any, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(file, mode="w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, content in members.items():
            archive.writestr(name, content)


def _with_zip_suffix(path: pathlib.Path) -> pathlib.Path:
    return path if path.suffix else path.with_name(f"{path.name}.zip")


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


@contextlib.contextmanager
def _open_for_reading(path: pathlib.Path | BinaryIO) -> Iterator[BinaryIO]:
    if not isinstance(path, pathlib.Path):
        yield path
        return
    candidate = path
    # Not only when the path is missing: rl-zoo3's run folder holds an ENV_ID/ folder beside the
    # ENV_ID.zip that save("…/ENV_ID") wrote.
    if not candidate.is_file() and pathlib.Path(f"{candidate}.zip").is_file():
        candidate = pathlib.Path(f"{candidate}.zip")
    if not candidate.exists():
        raise FileNotFoundError(f"no model file at {path} (nor {path}.zip)")
    with open_regular_file(candidate) as file:
        yield file


def read_archive(
    path: str | pathlib.Path | io.BufferedIOBase,
    kind: str,
    max_table_bytes: int | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and check a file written by :func:`write_archive`.

    Nothing is unpickled, imported or called. Checked, in this order: the zip itself and its member
    names, the JSON, ``format_version``, ``file_kind``, the size of the table the stored spaces
    declare (against the table-size limit), each member's declared size (against that table's size,
    before decompressing), the checksums, and each array's header (dtype and shape, before numpy
    allocates anything).

    :param path: a path (``path.zip`` is tried too) or a readable binary file
    :param kind: the expected ``file_kind``
    :param max_table_bytes: the largest table accepted (default: the library's table-size limit)
    :return: the ``data`` fields and the arrays by name
    :raises TypeError: for a ``path`` or ``max_table_bytes`` of the wrong type
    :raises ValueError: for a ``max_table_bytes`` below 1, or a path that is not a regular file
    :raises InvalidModelFile: for anything wrong in the file
    """
    if max_table_bytes is not None:
        check_int("max_table_bytes", max_table_bytes, low=1)
    with _open_for_reading(path_or_file("path", path, "r")) as file:
        try:
            archive = zipfile.ZipFile(file)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as error:
            raise InvalidModelFile(f"it is not a zip archive ({error})") from None
        with archive:
            listed = archive.namelist()
            names = set(listed)
            if any(name in names for name in _SB3_MEMBERS):
                raise InvalidModelFile(
                    "it is a Stable-Baselines3 model file (DQN, PPO, ...), not a TabularQ one; load it with "
                    "that algorithm's load(). tabular_sb3 read its member names only and unpickled nothing"
                )
            if len(names) != len(listed):
                # zipfile reads the last of two same-named members, other tools the first.
                raise InvalidModelFile("it holds two members of the same name")
            if "data" not in names:
                raise InvalidModelFile("the member 'data' is missing")
            data = _parse_data(_read_member(archive, "data", MAX_DATA_BYTES))
            _check_header(data, kind)
            checksums = data["checksums"]
            unexpected = names - set(checksums) - {"data", "_stable_baselines3_version", "system_info.txt"}
            if unexpected:
                raise InvalidModelFile(f"unexpected members {shown(sorted(unexpected))}")
            caps = _member_caps(data, kind, max_table_bytes)
            arrays = {}
            for member, digest in checksums.items():
                if member not in names:
                    raise InvalidModelFile(f"the member {member!r} is missing")
                content = _read_member(archive, member, caps[member])
                if hashlib.sha256(content).hexdigest() != digest:
                    raise InvalidModelFile(f"the checksum of {member!r} does not match its contents")
                arrays[member.removesuffix(".npy")] = _load_array(member, content)
    return data, arrays


def _member_caps(data: dict[str, Any], kind: str, max_table_bytes: int | None) -> dict[str, int]:
    """The largest size each array member may have: that of the table the stored spaces declare.

    The table's own size is checked first, against the smaller of the caller's limit and the one
    stored with the table, so a file cannot make the loader read or allocate more than that.
    """
    needed = ("dtype", "max_table_bytes") if kind == "policy" else ("policy_kwargs",)
    missing = [key for key in ("observation_space", "action_space", *needed) if key not in data]
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {missing}")
    settings = (
        _policy_kwargs("data", {key: data[key] for key in needed})
        if kind == "policy"
        else _policy_kwargs("policy_kwargs", data["policy_kwargs"])
    )
    shape = _table_shape(
        space_from_json(data["observation_space"], "observation_space"),
        space_from_json(data["action_space"], "action_space"),
    )
    dtype = np.dtype(settings.get("dtype", "float64"))
    default = DEFAULT_MAX_TABLE_BYTES if max_table_bytes is None else max_table_bytes
    limit = min(default, settings.get("max_table_bytes", math.inf))
    try:
        check_table_size(shape, dtype.type, limit)
    except ValueError as error:
        raise InvalidModelFile(str(error)) from None
    cells = math.prod(shape)
    caps = {
        "q_table.npy": cells * dtype.itemsize + _NPY_HEADER_SLACK,
        "visits.npy": cells * np.dtype(np.int64).itemsize + _NPY_HEADER_SLACK,
        "pending_draws.npy": _MAX_PENDING_DRAWS_BYTES,
    }
    if kind == "model":
        # One trace per env and table entry; the table-size limit bounds them too.
        n_envs = _int("n_envs", data.get("n_envs"), low=1)
        caps["traces.npy"] = min(n_envs * cells * 8, limit) + _NPY_HEADER_SLACK
    return caps


def _read_member(archive: zipfile.ZipFile, name: str, cap: int) -> bytes:
    try:
        info = archive.getinfo(name)
    except KeyError:
        raise InvalidModelFile(f"the member {name!r} is missing") from None
    if info.file_size > cap:
        raise InvalidModelFile(f"the member {name!r} declares {info.file_size} bytes, over the cap of {cap}")
    try:
        with archive.open(info) as member:
            # Bounded: an unbounded read() decompresses the whole stream before cutting it to the
            # declared size, so a member that declares less than it holds would fill memory.
            # zipfile stops at the declared size and checks the CRC, so a lie fails here.
            return member.read(cap)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError, RuntimeError) as error:
        # RuntimeError: an encrypted member (zipfile asks for a password).
        raise InvalidModelFile(f"the member {name!r} cannot be read ({error})") from None


def _parse_data(content: bytes) -> dict[str, Any]:
    def refuse_constant(name: str) -> Any:
        raise InvalidModelFile(f"'data' holds the non-JSON constant {name}")

    def refuse_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        # json.loads keeps the last of two equal keys, other readers the first: refuse both.
        fields: dict[str, Any] = {}
        for key, value in pairs:
            if key in fields:
                raise InvalidModelFile(f"'data' holds the key {shown(key)} twice in one object")
            fields[key] = value
        return fields

    try:
        data = json.loads(
            content.decode("utf-8"), parse_constant=refuse_constant, object_pairs_hook=refuse_duplicates
        )
    except InvalidModelFile:
        raise
    except (ValueError, RecursionError) as error:
        # ValueError also covers integers longer than Python's int_max_str_digits.
        raise InvalidModelFile(f"'data' is not JSON ({error})") from None
    if not isinstance(data, dict):
        raise InvalidModelFile("'data' is not a JSON object")
    return data


def _check_header(data: dict[str, Any], kind: str) -> None:
    version = data.get("format_version")
    if version is None:
        if any(isinstance(value, dict) and ":serialized:" in value for value in data.values()):
            raise InvalidModelFile(
                "it is a Stable-Baselines3 model file (its 'data' holds cloudpickled values), not a TabularQ "
                "one; tabular_sb3 unpickled nothing"
            )
        raise InvalidModelFile("'format_version' is missing")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InvalidModelFile(f"'format_version' must be a positive int, got {shown(version, 80)}")
    if version > FORMAT_VERSION:
        raise InvalidModelFile(
            f"format_version {version} is newer than this tabular_sb3 ({__version__}) reads "
            f"(up to {FORMAT_VERSION}); upgrade tabular-sb3"
        )
    if data.get("file_kind") != kind:
        raise InvalidModelFile(f"it holds a {shown(data.get('file_kind'), 80)}, expected a {kind!r}")
    _str("tabular_sb3_version", data.get("tabular_sb3_version"))
    checksums = data.get("checksums")
    if not isinstance(checksums, dict) or not all(
        isinstance(name, str)
        and name.endswith(".npy")
        and name.removesuffix(".npy") in _ARRAY_DTYPES
        and isinstance(digest, str)
        for name, digest in checksums.items()
    ):
        raise InvalidModelFile("'checksums' must map the .npy members to SHA-256 digests")


def _load_array(member: str, content: bytes) -> np.ndarray:
    """Parse a ``.npy`` member, checking its header before numpy allocates the array it declares."""
    stream = io.BytesIO(content)
    shape, dtype = _npy_header(member, stream)
    allowed = _ARRAY_DTYPES[member.removesuffix(".npy")]
    if dtype.name not in allowed:
        raise InvalidModelFile(f"{member!r} has dtype {dtype}, expected one of {list(allowed)}")
    if math.prod(shape) * dtype.itemsize != len(content) - stream.tell():
        raise InvalidModelFile(
            f"{member!r} declares shape {shape} but holds {len(content) - stream.tell()} bytes of data"
        )
    stream.seek(0)
    try:
        array = np.lib.format.read_array(stream, allow_pickle=False)
    except ValueError as error:
        raise InvalidModelFile(f"{member!r} is not a plain numeric array ({error})") from None
    # Big-endian files (written on such machines) load as native arrays.
    return array.astype(dtype.newbyteorder("="), copy=False)


def _npy_header(member: str, stream: io.BytesIO) -> tuple[tuple[int, ...], np.dtype]:
    readers = {
        (1, 0): np.lib.format.read_array_header_1_0,
        (2, 0): np.lib.format.read_array_header_2_0,
    }
    try:
        version = np.lib.format.read_magic(stream)
        if version not in readers:
            raise ValueError(f"unsupported .npy version {version}")
        shape, _, dtype = readers[version](stream)
    except (ValueError, EOFError, OSError, SyntaxError, RecursionError, tokenize.TokenError) as error:
        # numpy parses the header as a Python literal: a damaged one can fail in any of these ways.
        raise InvalidModelFile(f"{member!r} is not a .npy array ({error})") from None
    if any(size < 0 for size in shape):
        raise InvalidModelFile(f"{member!r} declares the negative shape {shape}")
    return shape, dtype


def system_info() -> str:
    """The versions that matter for a model file, in SB3's ``system_info.txt`` layout."""
    versions = {
        "OS": platform.platform(),
        "Python": platform.python_version(),
        "tabular_sb3": __version__,
        "Stable-Baselines3": sb3.__version__,
        "Numpy": np.__version__,
        "Gymnasium": gym.__version__,
    }
    return "".join(f"- {key}: {value}\n" for key, value in versions.items())


# =========================================================================== spaces
def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """Describe a ``Discrete``, 1-D ``MultiDiscrete`` or ``Tuple`` of them as JSON-ready data."""
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start), "dtype": space.dtype.name}
    if isinstance(space, spaces.MultiDiscrete):
        return {
            "type": "MultiDiscrete",
            "nvec": space.nvec.tolist(),
            "start": space.start.tolist(),
            "dtype": space.dtype.name,
        }
    if isinstance(space, spaces.Tuple):
        return {"type": "Tuple", "spaces": [space_to_json(sub) for sub in space.spaces]}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": list(space.shape)}
    if isinstance(space, TileSpace):
        return {"type": "TileSpace", "n_tilings": space.n_tilings, "tiles_per_tiling": space.tiles_per_tiling}
    raise TypeError(f"cannot store {space} in a model file")


def space_from_json(data: Any, name: str) -> spaces.Space:
    """Rebuild a space from :func:`space_to_json`'s output; anything else is refused.

    :param data: the JSON data
    :param name: the field being read, for error messages
    :return: the space
    """
    fields = _fields(data, name)
    kind = fields.get("type")
    if kind == "Discrete":
        return _discrete_from_json(fields, name)
    if kind == "MultiDiscrete":
        _exact_keys(name, fields, {"type", "nvec", "start", "dtype"})
        nvec = _int_list(f"{name}.nvec", fields["nvec"], low=1)
        start = _int_list(f"{name}.start", fields["start"])
        if len(nvec) != len(start) or not nvec:
            raise InvalidModelFile(f"{name}.nvec and {name}.start must be non-empty lists of one length")
        dtype = _integer_dtype(f"{name}.dtype", fields["dtype"])
        for n, low in zip(nvec, start, strict=True):
            _check_fits(name, low, n, dtype)
        return spaces.MultiDiscrete(nvec, start=start, dtype=dtype)
    if kind == "MultiBinary":
        _exact_keys(name, fields, {"type", "n"})
        shape = _int_list(f"{name}.n", fields["n"], low=1)
        # The table guard comes later; 64 bits already make more rows than any table can hold.
        if not shape or math.prod(shape) > 64:
            raise InvalidModelFile(f"{name}.n must be a non-empty list of at most 64 bits in all")
        return spaces.MultiBinary(shape)
    if kind == "Tuple":
        _exact_keys(name, fields, {"type", "spaces"})
        parts = fields["spaces"]
        if not isinstance(parts, list) or not parts:
            raise InvalidModelFile(f"{name}.spaces must be a non-empty list")
        # Only Discrete parts are read, so nesting cannot recurse.
        return spaces.Tuple([_discrete_from_json(sub, f"{name}.spaces[{i}]") for i, sub in enumerate(parts)])
    if kind == "TileSpace":
        _exact_keys(name, fields, {"type", "n_tilings", "tiles_per_tiling"})
        return TileSpace(
            _int(f"{name}.n_tilings", fields["n_tilings"], low=1),
            _int(f"{name}.tiles_per_tiling", fields["tiles_per_tiling"], low=1),
        )
    raise InvalidModelFile(f"{name} has an unsupported space type {shown(kind, 80)}")


def _discrete_from_json(data: Any, name: str) -> spaces.Discrete:
    fields = _fields(data, name)
    if fields.get("type") != "Discrete":
        raise InvalidModelFile(f"{name} must be a Discrete space, got type {shown(fields.get('type'), 80)}")
    _exact_keys(name, fields, {"type", "n", "start", "dtype"})
    n = _int(f"{name}.n", fields["n"], low=1)
    start = _int(f"{name}.start", fields["start"])
    dtype = _integer_dtype(f"{name}.dtype", fields["dtype"])
    _check_fits(name, start, n, dtype)
    return spaces.Discrete(n, start=start, dtype=dtype)


def _check_fits(name: str, start: int, n: int, dtype: np.dtype) -> None:
    # Gymnasium stores n, start and the largest value in the space's dtype.
    bounds = np.iinfo(dtype)
    if start < bounds.min or start + n - 1 > bounds.max or n > bounds.max:
        raise InvalidModelFile(f"{name}: values {start}..{start + n - 1} do not fit its dtype {dtype}")


# ======================================================================= env ids
def check_env_id(env_id: Any, allow_import: bool = False) -> str:
    """Check that making ``env_id`` imports nothing that the id itself names.

    Gymnasium imports ``module`` for an id of the form ``"module:Env-v0"``, so an id read from a
    file could make ``gym.make`` run any installed module. Without ``allow_import``, only an id in
    Gymnasium's registry is accepted (made as the registry says; ``import tabular_sb3`` registers
    the package's own ids).

    :param env_id: the env id, for instance from a loaded model file
    :param allow_import: accept a ``module:`` prefix and ids not yet registered (for a trusted file)
    :return: ``env_id``
    :raises TypeError: if ``env_id`` is not a string
    :raises ValueError: if it names a module, or is not registered, and ``allow_import`` is False
    """
    check_str("env_id", env_id)
    if allow_import:
        return env_id
    if ":" in env_id:
        raise ValueError(
            f"env_id {shown(env_id)} names a module that Gymnasium would import to make it; an env id from "
            "a model file is made only from Gymnasium's registry. If you trust the file, pass "
            "allow_import=True (model.make_env(allow_import=True))"
        )
    if not _registered(env_id):
        raise ValueError(
            f"env_id {shown(env_id)} is not registered with Gymnasium: import the package that registers it "
            "first, or pass allow_import=True if you trust the file"
        )
    return env_id


def _registered(env_id: str) -> bool:
    if env_id in gym.registry:
        return True
    # gym.make takes an id without its version as the latest registered version.
    try:
        namespace, name, version = gym.envs.registration.parse_env_id(env_id)
    except gym.error.Error:
        return False
    return version is None and gym.envs.registration.find_highest_version(namespace, name) is not None


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedEnvSpec(EnvSpec):
    """An :class:`~tabular_sb3.presets.EnvSpec` read from a model file: it checks its env id
    with :func:`check_env_id` before making the env, so that a file cannot make it import a module.
    """

    def make_env(self, allow_import: bool = False, **make_kwargs: Any) -> gym.Env:
        """Build the env as :meth:`EnvSpec.make_env` does, once the id is checked.

        :param allow_import: make an id that names a module, or is not registered (a trusted file)
        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the wrapped env
        """
        check_env_id(self.env_id, allow_import)
        return super().make_env(**make_kwargs)

    def __eq__(self, other: object) -> bool:
        # Equal to the EnvSpec it was saved from: the check is about where it came from.
        return isinstance(other, EnvSpec) and other.to_json() == self.to_json()

    # The saved spec's hash, as equal objects must have.
    __hash__ = EnvSpec.__hash__


# ====================================================================== model data
def model_to_data(model: TabularQ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Everything needed to rebuild ``model`` exactly, as JSON fields and arrays.

    :param model: the model to describe
    :return: the ``data`` fields and the arrays
    """
    if not np.all(np.isfinite(model.policy.q_table)):
        raise ValueError("cannot save a q_table that holds NaN or inf")
    policy_class = type(model.policy)
    data: dict[str, Any] = {
        "policy_class": {"__module__": policy_class.__module__, "__name__": policy_class.__name__},
        "observation_space": space_to_json(model.observation_space),
        "action_space": space_to_json(model.action_space),
        "n_envs": int(model.n_envs),
        "num_timesteps": int(model.num_timesteps),
        "_total_timesteps": int(model._total_timesteps),
        "_num_timesteps_at_start": int(model._num_timesteps_at_start),
        "_episode_num": int(model._episode_num),
        "_n_updates": int(model._n_updates),
        "_current_progress_remaining": float(model._current_progress_remaining),
        "seed": model.seed,
        "learning_rate": schedule_to_json(model.learning_rate),
        "gamma": model.gamma,
        "exploration_fraction": model.exploration_fraction,
        "exploration_initial_eps": model.exploration_initial_eps,
        "exploration_final_eps": model.exploration_final_eps,
        "exploration_rate": float(model.exploration_rate),
        "exploration_schedule": schedule_to_json(model.exploration_schedule),
        "q_init": list(model.q_init) if isinstance(model.q_init, tuple) else model.q_init,
        "_stats_window_size": int(model._stats_window_size),
        "policy_kwargs": dict(model.policy_kwargs),
        "verbose": int(model.verbose),
        "tensorboard_log": model.tensorboard_log,
        "rng_state": model._rng.bit_generator.state,
        "trace_lambda": model.trace_lambda,
        "env_spec": None if model.env_spec is None else model.env_spec.to_json(),
        "discretizer": None if model.discretizer is None else model.discretizer.config(),
        "tile_coder": None if model.tile_coder is None else model.tile_coder.config(),
        "system_info": system_info(),
    }
    if model._last_obs is not None:
        data["_last_obs"] = _obs_to_json(model._last_obs)
    if model.ep_info_buffer is not None:
        data["ep_info_buffer"] = [_episode_to_json(info) for info in model.ep_info_buffer]
    if model.ep_success_buffer is not None:
        data["ep_success_buffer"] = [bool(success) for success in model.ep_success_buffer]
    arrays = {
        "q_table": model.policy.q_table,
        "visits": model.policy.visits,
        "pending_draws": np.asarray(model._pending_draws, dtype=np.float64),
        "traces": model._traces if model._traces is not None else np.zeros((0, 0)),
    }
    return data, arrays


@dataclasses.dataclass
class ModelState:
    """A checked ``data`` member, split into constructor arguments and the rest of the state."""

    constructor_arguments: dict[str, Any]
    observation_space: spaces.Space
    action_space: spaces.Space
    n_envs: int
    attributes: dict[str, Any]
    rng_state: dict[str, Any]
    pending_draws: list[float]

    def apply(self, model: TabularQ) -> None:
        """Set the counters, exploration state, buffers and generator state on ``model``."""
        for name, value in self.attributes.items():
            setattr(model, name, value)
        model._rng.bit_generator.state = self.rng_state
        model._pending_draws = list(self.pending_draws)


_REQUIRED_FIELDS = frozenset(
    {
        "policy_class",
        "observation_space",
        "action_space",
        "n_envs",
        "num_timesteps",
        "_total_timesteps",
        "_num_timesteps_at_start",
        "_episode_num",
        "_n_updates",
        "_current_progress_remaining",
        "seed",
        "learning_rate",
        "gamma",
        "exploration_fraction",
        "exploration_initial_eps",
        "exploration_final_eps",
        "exploration_rate",
        "exploration_schedule",
        "q_init",
        "_stats_window_size",
        "policy_kwargs",
        "verbose",
        "rng_state",
        "trace_lambda",
        "env_spec",
        "discretizer",
        "tile_coder",
    }
)
_HEADER_FIELDS = frozenset({"format_version", "file_kind", "tabular_sb3_version", "checksums"})


def model_state_from_data(
    data: dict[str, Any], arrays: dict[str, np.ndarray], custom_objects: dict[str, Any]
) -> ModelState:
    """Check every field of a model file's ``data`` and turn it into a :class:`ModelState`.

    :param data: the parsed ``data`` member
    :param arrays: the file's arrays (``pending_draws`` is taken from here)
    :param custom_objects: fields to take from the caller instead of the file (SB3's meaning)
    :return: the checked state
    """
    missing = _REQUIRED_FIELDS - set(data) - set(custom_objects)
    if missing:
        raise InvalidModelFile(f"'data' lacks the fields {sorted(missing)}")
    unknown = set(data) - _REQUIRED_FIELDS - OPTIONAL_FIELDS - _HEADER_FIELDS
    if unknown:
        raise InvalidModelFile(
            f"'data' has fields unknown to format_version {data['format_version']}: {shown(sorted(unknown))}"
        )
    for member in ("pending_draws", "traces"):
        if member not in arrays:
            raise InvalidModelFile(f"the member '{member}.npy' is missing")

    trusted = dict(custom_objects)

    def field(name: str, check: Callable[[str, Any], Any]) -> Any:
        return trusted[name] if name in trusted else check(name, data[name])

    field("policy_class", _policy_class)
    observation_space = field("observation_space", lambda n, v: space_from_json(v, n))
    action_space = field("action_space", lambda n, v: space_from_json(v, n))
    policy_kwargs = field("policy_kwargs", _policy_kwargs)
    check_table_arrays(observation_space, action_space, policy_kwargs.get("dtype", "float64"), arrays)
    constructor_arguments = {
        "learning_rate": field("learning_rate", _learning_rate),
        "gamma": field("gamma", _unit_float),
        "exploration_fraction": field("exploration_fraction", _unit_float),
        "exploration_initial_eps": field("exploration_initial_eps", _unit_float),
        "exploration_final_eps": field("exploration_final_eps", _unit_float),
        "trace_lambda": field("trace_lambda", _unit_float),
        "q_init": field("q_init", _q_init),
        "stats_window_size": field("_stats_window_size", lambda n, v: _int(n, v, low=1)),
        "policy_kwargs": policy_kwargs,
        "verbose": field("verbose", lambda n, v: _int(n, v, low=0)),
        "seed": field("seed", _seed),
        "tensorboard_log": field("tensorboard_log", _optional_str) if "tensorboard_log" in data else None,
    }
    if "system_info" in data:
        field("system_info", _str)
    n_envs = field("n_envs", lambda n, v: _int(n, v, low=1))
    attributes: dict[str, Any] = {
        name: field(name, lambda n, v: _int(n, v, low=0))
        for name in (
            "num_timesteps",
            "_total_timesteps",
            "_num_timesteps_at_start",
            "_episode_num",
            "_n_updates",
        )
    }
    attributes["_current_progress_remaining"] = field("_current_progress_remaining", _progress)
    attributes["exploration_rate"] = field("exploration_rate", _unit_float)
    attributes["exploration_schedule"] = field("exploration_schedule", _exploration_schedule)
    attributes["env_spec"] = field("env_spec", _env_spec)
    attributes["discretizer"] = field("discretizer", _discretizer)
    table_limit = policy_kwargs.get("max_table_bytes")
    attributes["tile_coder"] = field("tile_coder", lambda n, v: _tile_coder(n, v, table_limit))
    attributes["_last_obs"] = (
        field("_last_obs", lambda n, v: _obs_from_json(n, v, observation_space, n_envs))
        if "_last_obs" in data
        else None
    )
    window = constructor_arguments["stats_window_size"]
    if "ep_info_buffer" in data:
        episodes = field("ep_info_buffer", _episode_list)
        attributes["ep_info_buffer"] = deque(episodes, maxlen=window)
    if "ep_success_buffer" in data:
        successes = field("ep_success_buffer", _bool_list)
        attributes["ep_success_buffer"] = deque(successes, maxlen=window)
    attributes["_traces"] = _traces(arrays["traces"], n_envs, arrays["q_table"].size)
    pending = arrays["pending_draws"]
    if pending.ndim != 1 or not np.all((pending >= 0.0) & (pending < 1.0)):
        raise InvalidModelFile("pending_draws must be a 1-D array of uniforms in [0, 1)")
    return ModelState(
        constructor_arguments=constructor_arguments,
        observation_space=observation_space,
        action_space=action_space,
        n_envs=n_envs,
        attributes=attributes,
        rng_state=field("rng_state", _rng_state),
        pending_draws=pending.tolist(),
    )


def _traces(traces: np.ndarray, n_envs: int, cells: int) -> np.ndarray | None:
    """Saved eligibility traces: an empty array for none, else one replacing trace per env and entry."""
    if traces.size == 0:
        return None
    if traces.shape != (n_envs, cells):
        raise InvalidModelFile(f"traces has shape {traces.shape}, expected {(n_envs, cells)}")
    if not np.all((traces >= 0.0) & (traces <= 1.0)):
        raise InvalidModelFile("traces must lie in [0, 1]")
    return traces


def check_table_arrays(
    observation_space: Any, action_space: Any, dtype: str, arrays: dict[str, np.ndarray]
) -> None:
    """Check that the stored table and visit counts have the shape the stored spaces imply.

    Done before any table is allocated, so a file cannot make the loader allocate more memory than
    the (size-capped) arrays it holds.
    """
    expected = _table_shape(observation_space, action_space)
    for name, expected_dtype in (("q_table", dtype), ("visits", "int64")):
        if name not in arrays:
            raise InvalidModelFile(f"the member '{name}.npy' is missing")
        if arrays[name].shape != expected:
            raise InvalidModelFile(
                f"{name} has shape {arrays[name].shape} but the stored spaces need {expected}"
            )
        if arrays[name].dtype.name != expected_dtype:
            raise InvalidModelFile(f"{name} has dtype {arrays[name].dtype}, expected {expected_dtype}")
    if not np.all(np.isfinite(arrays["q_table"])):
        raise InvalidModelFile("q_table holds NaN or inf")
    if np.any(arrays["visits"] < 0):
        raise InvalidModelFile("visits holds negative counts")


def _table_shape(observation_space: Any, action_space: Any) -> tuple[int, ...]:
    from tabular_sb3.tabular_q.policies import table_shape

    try:
        return table_shape(observation_space, action_space)
    except TypeError as error:
        raise InvalidModelFile(str(error)) from None


def policy_arguments_from_data(data: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Check a policy file's ``data`` and return :class:`TabularPolicy`'s constructor arguments.

    :param data: the parsed ``data`` member
    :param arrays: the file's arrays
    :return: the keyword arguments
    """
    _exact_keys(
        "data", data, {"observation_space", "action_space", "dtype", "max_table_bytes"} | _HEADER_FIELDS
    )
    arguments = {
        "observation_space": space_from_json(data["observation_space"], "observation_space"),
        "action_space": space_from_json(data["action_space"], "action_space"),
        **_policy_kwargs("data", {"dtype": data["dtype"], "max_table_bytes": data["max_table_bytes"]}),
    }
    check_table_arrays(arguments["observation_space"], arguments["action_space"], arguments["dtype"], arrays)
    return arguments


# ====================================================================== validators
def _fields(data: Any, name: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise InvalidModelFile(f"{name} must be a JSON object, got {type(data).__name__}")
    return data


def _exact_keys(name: str, fields: dict[str, Any], expected: set[str]) -> None:
    if set(fields) != expected:
        raise InvalidModelFile(f"{name} must have the keys {sorted(expected)}, got {shown(sorted(fields))}")


def _from_file(check: Callable[..., Any], name: str, value: Any, *args: Any) -> Any:
    """``check(name, value, *args)``, its ``TypeError`` or ``ValueError`` as :class:`InvalidModelFile`."""
    try:
        return check(name, value, *args)
    except (TypeError, ValueError) as error:
        raise InvalidModelFile(str(error)) from None


def _int(name: str, value: Any, low: int = _INT64_MIN, high: int = _INT64_MAX) -> int:
    # One bound at a time, so that the message says which one is crossed (">= low" or "<= high").
    number = _from_file(check_int, name, value, low)
    return _from_file(check_int, name, number, None, high)


def _seed(name: str, value: Any) -> int | None:
    # SB3's set_random_seed seeds numpy's legacy generator, which takes 32-bit seeds.
    return None if value is None else _int(name, value, low=0, high=2**32 - 1)


def _str(name: str, value: Any) -> str:
    return _from_file(check_str, name, value)


def _optional_str(name: str, value: Any) -> str | None:
    return None if value is None else _str(name, value)


def _finite_float(name: str, value: Any) -> float:
    return _from_file(check_finite, name, value)


def _unit_float(name: str, value: Any) -> float:
    return _from_file(check_unit_interval, name, value)


def _progress(name: str, value: Any) -> float:
    # 1 - num_timesteps / total: never above 1; below 0 when the last step of several envs overshoots.
    return _from_file(check_range, name, value, -math.inf, 1.0)


def _int_list(name: str, value: Any, low: int = _INT64_MIN) -> list[int]:
    if not isinstance(value, list):
        raise InvalidModelFile(f"{name} must be a list of ints")
    return [_int(f"{name}[{i}]", item, low) for i, item in enumerate(value)]


def _integer_dtype(name: str, value: Any) -> np.dtype:
    if value not in ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"):
        raise InvalidModelFile(f"{name} must name an integer dtype, got {shown(value, 80)}")
    return np.dtype(value)


def _schedule(name: str, value: Any, low: float, high: float) -> Any:
    """A stored number or schedule whose values all lie between ``low`` and ``high``."""
    schedule = _from_file(lambda n, v: schedule_from_json(v, n), name, value)
    smallest, largest = schedule_bounds(schedule)
    if smallest < low or largest > high:
        raise InvalidModelFile(f"{name} must stay in [{low}, {high}], got values {smallest} to {largest}")
    return schedule


def _learning_rate(name: str, value: Any) -> Any:
    # A step size lies in [0, 1]; older versions saved values above 1, which load with a warning.
    schedule = _from_file(lambda n, v: schedule_from_json(v, n), name, value)
    _from_file(lambda n, v: check_step_size(n, v, warn_above_one=True), name, schedule)
    return schedule


def _exploration_schedule(name: str, value: Any) -> Any:
    # Always saved as a schedule object; a bare number would not be callable.
    if not isinstance(value, dict):
        raise InvalidModelFile(f"{name} must be a schedule object, got {type(value).__name__}")
    return _schedule(name, value, 0.0, 1.0)


def _q_init(name: str, value: Any) -> float | tuple[float, float]:
    if isinstance(value, list):
        if len(value) != 2:
            raise InvalidModelFile(f"{name} must be a number or a [low, high] pair")
        low, high = (_finite_float(f"{name}[{i}]", item) for i, item in enumerate(value))
        if low > high:
            raise InvalidModelFile(f"{name} must have low <= high")
        return low, high
    return _finite_float(name, value)


def _policy_class(name: str, value: Any) -> None:
    # The class is never imported from the file: only TabularPolicy itself is accepted.
    expected = {"__module__": "tabular_sb3.tabular_q.policies", "__name__": "TabularPolicy"}
    if value != expected:
        raise InvalidModelFile(f"{name} must be {expected}, got {shown(value)}")


def _policy_kwargs(name: str, value: Any) -> dict[str, Any]:
    fields = _fields(value, name)
    unknown = set(fields) - {"dtype", "max_table_bytes"}
    if unknown:
        raise InvalidModelFile(f"{name} has unknown keys {shown(sorted(unknown))}")
    if "dtype" in fields and fields["dtype"] not in ("float64", "float32"):
        raise InvalidModelFile(
            f"{name}.dtype must be 'float64' or 'float32', got {shown(fields['dtype'], 80)}"
        )
    if "max_table_bytes" in fields:
        _int(f"{name}.max_table_bytes", fields["max_table_bytes"], low=1)
    return dict(fields)


def _rng_state(name: str, value: Any) -> dict[str, Any]:
    fields = _fields(value, name)
    _exact_keys(name, fields, {"bit_generator", "state", "has_uint32", "uinteger"})
    if fields["bit_generator"] != "PCG64":
        raise InvalidModelFile(
            f"{name}.bit_generator must be 'PCG64', got {shown(fields['bit_generator'], 80)}"
        )
    inner = _fields(fields["state"], f"{name}.state")
    _exact_keys(f"{name}.state", inner, {"state", "inc"})
    for key in ("state", "inc"):
        _int(f"{name}.state.{key}", inner[key], low=0, high=2**128 - 1)
    # PCG64 steps its state by an odd increment (numpy's seeding always makes it odd); an even
    # one, 0 say, gives a generator that repeats a few values forever.
    if inner["inc"] % 2 == 0:
        raise InvalidModelFile(
            f"{name}.state.inc must be odd, as PCG64's increment is, got {shown(inner['inc'])}"
        )
    _int(f"{name}.has_uint32", fields["has_uint32"], low=0, high=1)
    _int(f"{name}.uinteger", fields["uinteger"], low=0, high=2**32 - 1)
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


def _env_spec(name: str, value: Any) -> Any:
    spec = _from_config(name, value, EnvSpec.from_json)
    if spec is None:
        return None
    # The same fields, in the class that checks its env id before making the env.
    return LoadedEnvSpec(**{field.name: getattr(spec, field.name) for field in dataclasses.fields(spec)})


def _discretizer(name: str, value: Any) -> Any:
    from tabular_sb3.wrappers import Discretizer

    return _from_config(name, value, Discretizer.from_config)


def _tile_coder(name: str, value: Any, max_table_bytes: int | None) -> Any:
    from tabular_sb3.tile_coding import TileCoder

    return _from_config(name, value, lambda config: TileCoder.from_config(config, max_table_bytes))


def _obs_to_json(observation: Any) -> list[list[int]]:
    """A VecEnv observation as one list of ints per component."""
    if isinstance(observation, tuple):
        return [np.asarray(part).tolist() for part in observation]
    array = np.asarray(observation)
    if array.ndim > 2:  # MultiBinary of a shape: one component per bit
        array = array.reshape(len(array), -1)
    return [array.tolist()] if array.ndim == 1 else array.T.tolist()


def _obs_from_json(name: str, value: Any, space: spaces.Space, n_envs: int) -> Any:
    if not isinstance(value, list) or not value:
        raise InvalidModelFile(f"{name} must be a non-empty list of components")
    components = [np.asarray(_int_list(f"{name}[{i}]", part), dtype=np.int64) for i, part in enumerate(value)]
    if {len(part) for part in components} != {n_envs}:
        raise InvalidModelFile(f"{name} must hold one observation per env ({n_envs}) in every component")
    if isinstance(space, spaces.Tuple):
        observation: Any = tuple(components)
    elif isinstance(space, spaces.Discrete):
        observation = components[0]
    elif isinstance(space, spaces.MultiBinary):
        observation = np.stack(components, axis=1).reshape(n_envs, *space.shape).astype(space.dtype)
    else:
        observation = np.stack(components, axis=1)
    low, high = _component_bounds(space)
    if len(components) != len(low):
        raise InvalidModelFile(
            f"{name} has {len(components)} components, the observation space has {len(low)}"
        )
    for i, part in enumerate(components):
        if np.any(part < low[i]) or np.any(part >= high[i]):
            raise InvalidModelFile(f"{name} holds values outside {space}")
    return observation


def _component_bounds(space: spaces.Space) -> tuple[list[int], list[int]]:
    if isinstance(space, spaces.Discrete):
        return [int(space.start)], [int(space.start + space.n)]
    if isinstance(space, spaces.MultiDiscrete):
        return space.start.tolist(), (space.start + space.nvec).tolist()
    if isinstance(space, TileSpace):
        return [0] * space.n_tilings, [space.tiles_per_tiling] * space.n_tilings
    if isinstance(space, spaces.MultiBinary):
        return [0] * math.prod(space.shape), [2] * math.prod(space.shape)
    parts = space.spaces  # type: ignore[attr-defined]
    return [int(p.start) for p in parts], [int(p.start + p.n) for p in parts]


def _episode_to_json(info: dict[str, Any]) -> dict[str, float]:
    # Monitor's "r", "l", "t", plus any numeric info_keywords; other values cannot be stored.
    return {
        key: float(value)
        for key, value in info.items()
        if isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
    }


def _episode_list(name: str, value: Any) -> list[dict[str, Any]]:
    if not isinstance(value, list):
        raise InvalidModelFile(f"{name} must be a list")
    episodes = []
    for i, item in enumerate(value):
        fields = _fields(item, f"{name}[{i}]")
        for key, number in fields.items():
            _finite_float(f"{name}[{i}].{key}", number)
        # dump_logs reads the return and the length of every episode (Monitor's "r" and "l").
        if not {"r", "l"} <= set(fields):
            raise InvalidModelFile(f"{name}[{i}] must hold an episode's 'r' and 'l'")
        episodes.append(fields)
    return episodes


def _bool_list(name: str, value: Any) -> list[bool]:
    if not isinstance(value, list) or not all(isinstance(item, bool) for item in value):
        raise InvalidModelFile(f"{name} must be a list of booleans")
    return value
