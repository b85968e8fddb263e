"""The pickle-free archive: a zip of one JSON ``data`` member and ``.npy`` arrays.

SB3's zip stores every non-JSON value with cloudpickle, and unpickles it on load, so a planted
payload runs during ``DQN.load()``. This archive stores only JSON and ``.npy`` arrays (read with
``allow_pickle=False``) and never imports or calls anything named in the file. Every problem raises
:class:`InvalidModelFile`, a ``ValueError`` whose message starts with "not a valid TabularQ model
file".

This module knows the container (members, sizes, checksums, versions), not what a model holds:
:func:`read_archive` asks its caller, once the ``data`` member is read, which arrays the file may
hold and how large each may be (:class:`MemberLimit`). ``docs/guide/save_format.md`` describes the
format in full.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import pathlib
import platform
import tokenize
import zipfile
from collections.abc import Callable, Iterator
from typing import Any, BinaryIO, NamedTuple

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3

from tabular_sb3.common.checks import shown
from tabular_sb3.common.files import open_regular_file, path_or_file, write_atomically
from tabular_sb3.version import __version__

__all__ = [
    "FORMAT_VERSION",
    "HEADER_FIELDS",
    "MAX_DATA_BYTES",
    "NPY_HEADER_SLACK",
    "InvalidModelFile",
    "MemberLimit",
    "MemberLimits",
    "read_archive",
    "read_npy_file",
    "system_info",
    "write_archive",
]

#: The version of the file layout this library writes. Files with a newer version are refused.
#: 2: the model file records its algorithm and the fields ``save(exclude=...)`` left out.
FORMAT_VERSION = 2
#: The ``data`` member is small (hyperparameters, counters, a few episode stats); cap it anyway.
MAX_DATA_BYTES = 64 * 2**20
#: Room for a ``.npy`` header beyond the array's own bytes.
NPY_HEADER_SLACK = 4096
#: The fields :func:`write_archive` adds to every file's ``data``.
HEADER_FIELDS = frozenset({"format_version", "file_kind", "tabular_sb3_version", "checksums"})
_SB3_MEMBERS = ("policy.pth", "pytorch_variables.pth", "policy.optimizer.pth")
_VERSION_MEMBERS = ("_stable_baselines3_version", "system_info.txt")


class InvalidModelFile(ValueError):
    """A file that is not a valid TabularQ model (or policy) file, with the reason."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"not a valid TabularQ model file: {reason}")
        #: What is wrong, without the prefix.
        self.reason = reason


class MemberLimit(NamedTuple):
    """What one array member may be: its largest size in bytes and its allowed dtypes."""

    max_bytes: int
    dtypes: tuple[str, ...]


#: Given the checked ``data`` member, the arrays the file may hold (by name, without ``.npy``).
MemberLimits = Callable[[dict[str, Any]], dict[str, MemberLimit]]


# ========================================================================== writing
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


# ========================================================================== reading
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
    limits: MemberLimits,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and check a file written by :func:`write_archive`.

    Nothing is unpickled, imported or called. Checked, in this order: the zip itself and its member
    names, the JSON, ``format_version``, ``file_kind``, then whatever ``limits`` checks in ``data``
    (the table the stored spaces declare, against the table-size limit), each member's declared size
    (against its limit, before decompressing), the checksums, and each array's header (dtype and
    shape, before numpy allocates anything).

    :param path: a path (``path.zip`` is tried too) or a readable binary file
    :param kind: the expected ``file_kind``
    :param limits: given the ``data`` fields, the :class:`MemberLimit` of each array the file may hold
    :return: the ``data`` fields and the arrays by name
    :raises TypeError: for a ``path`` of the wrong type
    :raises ValueError: for a path that is not a regular file
    :raises InvalidModelFile: for anything wrong in the file
    """
    with _open_for_reading(path_or_file("path", path, "r")) as file:
        try:
            archive = zipfile.ZipFile(file)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as error:
            raise InvalidModelFile(f"it is not a zip archive ({error})") from None
        with archive:
            names = _member_names(archive)
            data = _parse_data(_read_member(archive, "data", MAX_DATA_BYTES))
            _check_header(data, kind)
            allowed = {f"{name}.npy": limit for name, limit in limits(data).items()}
            checksums = data["checksums"]
            unknown = sorted(set(checksums) - set(allowed))
            if unknown:
                raise InvalidModelFile(
                    f"'checksums' must map the .npy members to SHA-256 digests; {shown(unknown)} cannot be "
                    "members of this file"
                )
            unexpected = names - set(checksums) - {"data", *_VERSION_MEMBERS}
            if unexpected:
                raise InvalidModelFile(f"unexpected members {shown(sorted(unexpected))}")
            arrays = {}
            for member, digest in checksums.items():
                if member not in names:
                    raise InvalidModelFile(f"the member {member!r} is missing")
                content = _read_member(archive, member, allowed[member].max_bytes)
                if hashlib.sha256(content).hexdigest() != digest:
                    raise InvalidModelFile(f"the checksum of {member!r} does not match its contents")
                arrays[member.removesuffix(".npy")] = _load_array(member, content, allowed[member].dtypes)
    return data, arrays


def _member_names(archive: zipfile.ZipFile) -> set[str]:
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
    return names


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
    if not isinstance(data.get("tabular_sb3_version"), str):
        raise InvalidModelFile(
            f"tabular_sb3_version must be a string, got {shown(data.get('tabular_sb3_version'), 80)}"
        )
    checksums = data.get("checksums")
    if not isinstance(checksums, dict) or not all(
        isinstance(name, str) and name.endswith(".npy") and isinstance(digest, str)
        for name, digest in checksums.items()
    ):
        raise InvalidModelFile("'checksums' must map the .npy members to SHA-256 digests")


def _load_array(member: str, content: bytes, allowed: tuple[str, ...]) -> np.ndarray:
    """Parse a ``.npy`` member, checking its header before numpy allocates the array it declares."""
    stream = io.BytesIO(content)
    shape, dtype = _npy_header(member, stream)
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


def read_npy_file(
    path: str | pathlib.Path, max_bytes: int, dtypes: tuple[str, ...] = ("float64", "float32")
) -> np.ndarray:
    """Read a plain numeric ``.npy`` file, refusing anything else before numpy allocates it.

    The same checks as an archive's array members: a regular file (not a FIFO or a device), at most
    ``max_bytes`` read, a ``.npy`` header whose dtype is one of ``dtypes`` and whose shape matches the
    bytes that follow, nothing unpickled.

    :param path: the file
    :param max_bytes: the largest file accepted, header included
    :param dtypes: the dtype names accepted
    :return: the array
    :raises InvalidModelFile: for a file that is too large or not such an array
    """
    target = path_or_file("path", path, "r")
    if not isinstance(target, pathlib.Path):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    with open_regular_file(target) as file:
        content = file.read(max_bytes + 1)
    if len(content) > max_bytes:
        raise InvalidModelFile(f"{target.name} is larger than the cap of {max_bytes} bytes")
    return _load_array(target.name, content, dtypes)
