"""Bad model and policy files: each one is refused with InvalidModelFile, and nothing in it runs.

Every bad file is a real saved file with one member rewritten, so each test checks one defect. The
checksums are recomputed after a rewrite unless the test is about them, so that the defect itself
is what gets refused.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import io
import json
import os
import pickle
import struct
import tracemalloc
import warnings
import zipfile
from collections.abc import Callable, Iterator
from typing import Any

import cloudpickle
import numpy as np
import pytest
import torch
from conftest import frozen_lake
from stable_baselines3 import DQN

from tabular_sb3 import TabularPolicy, TabularQ
from tabular_sb3.common.archive import FORMAT_VERSION, InvalidModelFile

# A float32 table with its own size limit, so the nested policy_kwargs fields get checked too.
POLICY_KWARGS = {"dtype": "float32", "max_table_bytes": 2**20}
PAYLOAD_VARIABLE = "TABULAR_SB3_PAYLOAD_RAN"
INVALID = "not a valid TabularQ model file: "


@functools.cache
def real_file(kind: str) -> bytes:
    """A real saved model (kind "model") or policy (kind "policy") file, as bytes."""
    model = TabularQ(frozen_lake(), q_init=(-0.5, 0.5), policy_kwargs=POLICY_KWARGS, seed=0).learn(300)
    model.tensorboard_log = "runs"  # set after learning, so that the file holds a string here
    buffer = io.BytesIO()
    (model if kind == "model" else model.policy).save(buffer)
    return buffer.getvalue()


def members_of(raw: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(raw)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def write_zip(path: Any, members: dict[str, bytes] | list[tuple[str, bytes]]) -> Any:
    items = members.items() if isinstance(members, dict) else members
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about duplicate names, which one test wants
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
            for name, content in items:
                archive.writestr(name, content)
    return path


def variant(
    tmp_path: Any,
    kind: str,
    edit: Callable[[dict[str, Any]], None] | None = None,
    replace: dict[str, bytes] | None = None,
    drop: tuple[str, ...] = (),
    fix_checksums: bool = True,
) -> Any:
    """The real file of ``kind`` with its data edited, members replaced or dropped."""
    members = members_of(real_file(kind))
    members.update(replace or {})
    for name in drop:
        members.pop(name, None)
    data = json.loads(members["data"])
    if edit is not None:
        edit(data)
    if fix_checksums and isinstance(data.get("checksums"), dict):
        data["checksums"] = {
            name: hashlib.sha256(members[name]).hexdigest() if name in members else digest
            for name, digest in data["checksums"].items()
        }
    members["data"] = json.dumps(data).encode()
    return write_zip(tmp_path / "bad.zip", members)


def npy(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=allow_pickle)
    return buffer.getvalue()


def stored_table(kind: str) -> np.ndarray:
    return np.load(io.BytesIO(members_of(real_file(kind))["q_table.npy"]))


LOADERS: dict[str, tuple[str, Callable[[Any], Any]]] = {
    "TabularQ.load": ("model", TabularQ.load),
    "set_parameters": (
        "model",
        lambda path: TabularQ(frozen_lake(), policy_kwargs=POLICY_KWARGS).set_parameters(path),
    ),
    "TabularPolicy.load": ("policy", TabularPolicy.load),
}


@pytest.fixture(params=list(LOADERS))
def loader(request: pytest.FixtureRequest) -> tuple[str, Callable[[Any], Any]]:
    """(the file kind, the function that loads it): every way a file gets read."""
    return LOADERS[request.param]


# ------------------------------------------------------------------- pickle payloads
class Payload:
    """Unpickling this creates ``marker`` and sets an environment variable."""

    def __init__(self, marker: Any) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        code = (
            f"import os, pathlib; pathlib.Path({self.marker!r}).touch(); "
            f"os.environ[{PAYLOAD_VARIABLE!r}] = '1'"
        )
        return exec, (code,)


@pytest.fixture
def marker(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """A file that a payload would create; and, after the test, proof that none ran."""
    monkeypatch.delenv(PAYLOAD_VARIABLE, raising=False)
    path = tmp_path / "payload-ran"
    yield path
    assert not path.exists(), "a payload ran"
    assert PAYLOAD_VARIABLE not in os.environ, "a payload ran"


@pytest.fixture
def no_unpickling(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: Any, **kwargs: Any) -> None:
        pytest.fail("something was unpickled")

    for module, name in [
        (pickle, "load"),
        (pickle, "loads"),
        (cloudpickle, "load"),
        (cloudpickle, "loads"),
        (torch, "load"),
    ]:
        monkeypatch.setattr(module, name, refuse)


def test_the_payload_runs_when_unpickled(marker, monkeypatch):
    # Proves the payload used below is live, so that the tests' "it did not run" means something.
    pickle.loads(cloudpickle.dumps(Payload(marker)))
    assert marker.exists()
    assert os.environ[PAYLOAD_VARIABLE] == "1"
    marker.unlink()
    monkeypatch.delenv(PAYLOAD_VARIABLE)


def sb3_serialized(value: Any) -> dict[str, str]:
    """A value as SB3's save_to_zip_file stores what JSON cannot hold."""
    return {
        ":type:": "<class 'function'>",
        ":serialized:": base64.b64encode(cloudpickle.dumps(value)).decode(),
    }


def torch_saved(value: Any) -> bytes:
    buffer = io.BytesIO()
    torch.save(value, buffer)
    return buffer.getvalue()


def _replace_field(field: str, value: Any) -> Callable[[dict[str, Any]], None]:
    return lambda data: data.update({field: value})


def _as_sb3_data(data: dict[str, Any], payload: Any) -> None:
    del data["format_version"]
    data["policy_class"] = sb3_serialized(payload)


PAYLOAD_PLACES: dict[str, tuple[Callable[[Any], dict[str, Any]], str]] = {
    "sb3-style value in a known field": (
        lambda payload: {"edit": _replace_field("observation_space", sb3_serialized(payload))},
        "observation_space",
    ),
    "sb3-style value in an extra field": (
        lambda payload: {"edit": _replace_field("policy", sb3_serialized(payload))},
        "policy|keys",
    ),
    "sb3-style data without format_version": (
        lambda payload: {"edit": lambda data: _as_sb3_data(data, payload)},
        "Stable-Baselines3",
    ),
    "extra .pkl member": (
        lambda payload: {"replace": {"policy.pkl": pickle.dumps(payload)}},
        r"unexpected members \['policy.pkl'\]",
    ),
    "object array in q_table.npy": (
        lambda payload: {
            "replace": {"q_table.npy": npy(np.array([payload, 1], dtype=object), allow_pickle=True)}
        },
        "'q_table.npy' has dtype object",
    ),
    "pickle renamed q_table.npy": (
        lambda payload: {"replace": {"q_table.npy": pickle.dumps(payload)}},
        "'q_table.npy' is not a .npy array",
    ),
    "object array in visits.npy": (
        lambda payload: {"replace": {"visits.npy": npy(np.array([payload]), allow_pickle=True)}},
        "'visits.npy' has dtype object",
    ),
    "torch.save payload as an SB3 member": (
        lambda payload: {"replace": {"pytorch_variables.pth": torch_saved(payload)}},
        "Stable-Baselines3",
    ),
}


@pytest.mark.parametrize("place", list(PAYLOAD_PLACES))
def test_a_pickle_payload_anywhere_is_refused_and_never_runs(place, loader, marker, no_unpickling, tmp_path):
    kind, load = loader
    build, message = PAYLOAD_PLACES[place]
    path = variant(tmp_path, kind, **build(Payload(marker)))
    with pytest.raises(InvalidModelFile, match=message):
        load(path)


# --------------------------------------------------------------- not a model file at all
def _cut(fraction: float) -> Callable[[bytes], bytes]:
    return lambda raw: raw[: int(len(raw) * fraction)]


NOT_ZIPS: dict[str, Callable[[bytes], bytes]] = {
    "empty": lambda raw: b"",
    "truncated to 10 bytes": lambda raw: raw[:10],
    "truncated to a third": _cut(1 / 3),
    "truncated to a half": _cut(1 / 2),
    "truncated inside the central directory": lambda raw: raw[:-30],
    "last byte cut": lambda raw: raw[:-1],
    "random bytes": lambda raw: np.random.default_rng(0).bytes(len(raw)),
    "a JSON file": lambda raw: b'{"format_version": 1}',
    "a bare .npy file": lambda raw: npy(np.zeros((16, 4))),
    "a zip signature then garbage": lambda raw: b"PK\x03\x04" + bytes(200),
}


@pytest.mark.parametrize("damage", list(NOT_ZIPS))
def test_a_file_that_is_not_a_zip_is_refused(damage, loader, tmp_path):
    kind, load = loader
    path = tmp_path / "bad.zip"
    path.write_bytes(NOT_ZIPS[damage](real_file(kind)))
    with pytest.raises(InvalidModelFile, match=f"{INVALID}it is not a zip archive"):
        load(path)


def test_a_file_object_that_is_not_a_zip_is_refused():
    with pytest.raises(InvalidModelFile, match="not a zip archive"):
        TabularQ.load(io.BytesIO(b"not a zip"))


def test_the_rewritten_file_itself_loads(loader, tmp_path):
    # The builder makes valid files, so each refusal below is due to its one defect.
    kind, load = loader
    load(variant(tmp_path, kind))


# ----------------------------------------------------------------------- the data member
@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\xff\xfe\x00", "'data' is not JSON"),
        (b"{", "'data' is not JSON"),
        (b'{"gamma": NaN}', "non-JSON constant NaN"),
        (b'{"gamma": Infinity}', "non-JSON constant Infinity"),
        (b"[" * 100_000, "'data' is not JSON"),
        (b'{"n": 1' + b"0" * 5_000 + b"}", "'data' is not JSON"),
        (b"[1, 2]", "'data' is not a JSON object"),
        (b'"text"', "'data' is not a JSON object"),
        (b"null", "'data' is not a JSON object"),
        (b"{}", "'format_version' is missing"),
    ],
    ids=["not utf-8", "cut", "NaN", "Infinity", "deep nesting", "huge int", "list", "string", "null", "{}"],
)
def test_data_that_is_not_a_json_object_is_refused(content, message, loader, tmp_path):
    kind, load = loader
    path = write_zip(tmp_path / "bad.zip", {**members_of(real_file(kind)), "data": content})
    with pytest.raises(InvalidModelFile, match=message):
        load(path)


def _missing_member_cases() -> list[Any]:
    cases = []
    for name, (kind, _) in LOADERS.items():
        arrays = ["q_table.npy", "visits.npy"] + (["pending_draws.npy"] if kind == "model" else [])
        cases.append(pytest.param(name, "data", False, id=f"{name}:data"))
        for member in arrays:
            for unlisted in (False, True):
                label = "also from checksums" if unlisted else "listed in checksums"
                cases.append(pytest.param(name, member, unlisted, id=f"{name}:{member}:{label}"))
    return cases


@pytest.mark.parametrize(("loader_name", "member", "also_from_checksums"), _missing_member_cases())
def test_a_missing_member_is_refused(loader_name, member, also_from_checksums, tmp_path):
    kind, load = LOADERS[loader_name]
    members = members_of(real_file(kind))
    if member != "data" and also_from_checksums:
        data = json.loads(members["data"])
        del data["checksums"][member]
        members["data"] = json.dumps(data).encode()
    del members[member]
    path = write_zip(tmp_path / "bad.zip", members)
    with pytest.raises(InvalidModelFile, match=f"the member '{member}' is missing"):
        load(path)


# ------------------------------------------------------------------------------ arrays
def _table(change: Callable[[np.ndarray], Any]) -> Callable[[str], bytes]:
    def build(kind: str) -> bytes:
        table = stored_table(kind).copy()
        result = change(table)
        return npy(table if result is None else result)

    return build


def _header_only(shape: tuple[int, ...]) -> bytes:
    """A .npy header declaring ``shape`` followed by 8 bytes: numpy would allocate it all."""
    buffer = io.BytesIO()
    header = {"descr": "<f4", "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buffer, header)
    return buffer.getvalue() + bytes(8)


def _raw_header(text: str) -> bytes:
    """A .npy version 1.0 file whose header is ``text``, however malformed."""
    encoded = text.encode("latin1")
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(encoded)) + encoded + bytes(8)


ARRAY_DEFECTS: dict[str, tuple[str, Callable[[str], bytes], str]] = {
    "fewer rows": ("q_table.npy", _table(lambda t: t[:15]), r"q_table has shape \(15, 4\)"),
    "more actions": ("q_table.npy", _table(lambda t: np.zeros((16, 5), t.dtype)), r"shape \(16, 5\)"),
    "an extra axis": ("q_table.npy", _table(lambda t: t[..., None]), r"shape \(16, 4, 1\)"),
    "float64 instead of float32": ("q_table.npy", _table(lambda t: t.astype(np.float64)), "dtype float64"),
    "int64": ("q_table.npy", _table(lambda t: t.astype(np.int64)), "has dtype int64"),
    "float16": ("q_table.npy", _table(lambda t: t.astype(np.float16)), "has dtype float16"),
    "object dtype": ("q_table.npy", lambda kind: npy(np.zeros((16, 4), object), True), "has dtype object"),
    "structured dtype": (
        "q_table.npy",
        lambda kind: npy(np.zeros((16, 4), [("a", "<f4")])),
        "has dtype",
    ),
    "NaN": ("q_table.npy", _table(lambda t: t.__setitem__((3, 1), np.nan)), "q_table holds NaN or inf"),
    "inf": ("q_table.npy", _table(lambda t: t.__setitem__((0, 0), np.inf)), "q_table holds NaN or inf"),
    "-inf": ("q_table.npy", _table(lambda t: t.__setitem__((0, 0), -np.inf)), "q_table holds NaN or inf"),
    "negative visits": (
        "visits.npy",
        lambda kind: npy(np.full((16, 4), -1, dtype=np.int64)),
        r"visits must hold counts in \[0, 2\*\*62\], got -1",
    ),
    "visits at the int64 limit": (
        "visits.npy",
        lambda kind: npy(np.full((16, 4), 2**63 - 1, dtype=np.int64)),
        r"visits must hold counts in \[0, 2\*\*62\]",
    ),
    "float visits": ("visits.npy", lambda kind: npy(np.zeros((16, 4))), "'visits.npy' has dtype float64"),
    "a header declaring 10**12 cells": (
        "q_table.npy",
        lambda kind: _header_only((10**6, 10**6)),
        r"declares shape \(1000000, 1000000\) but holds 8 bytes",
    ),
    "a negative shape": ("q_table.npy", lambda kind: _header_only((-1, -2)), "negative shape"),
    "a truncated array": ("q_table.npy", lambda kind: npy(stored_table(kind))[:-4], "declares shape"),
    "a bad .npy version": ("q_table.npy", lambda kind: b"\x93NUMPY\x09\x00" + bytes(100), "not a .npy"),
    "an unclosed header": (
        "q_table.npy",
        lambda kind: _raw_header("{'descr': '<f4', 'fortran_order': False, 'shape': (16, 4, }\n"),
        "not a .npy array",
    ),
    "a header that is code": (
        "q_table.npy",
        lambda kind: _raw_header("__import__('os').getpid()\n"),
        "not a .npy array",
    ),
}


@pytest.mark.parametrize("defect", list(ARRAY_DEFECTS))
def test_a_bad_array_is_refused(defect, loader, tmp_path):
    kind, load = loader
    member, build, message = ARRAY_DEFECTS[defect]
    path = variant(tmp_path, kind, replace={member: build(kind)})
    with pytest.raises(InvalidModelFile, match=message):
        load(path)


@pytest.mark.parametrize(
    ("draws", "message"),
    [
        (np.array([0.5, 1.0]), "uniforms in"),
        (np.array([-0.1]), "uniforms in"),
        (np.array([np.nan]), "uniforms in"),
        (np.zeros((2, 2)), "1-D"),
        (np.zeros(2, dtype=np.float32), "'pending_draws.npy' has dtype float32"),
        (np.zeros(2**18), "'pending_draws.npy' declares 2097280 bytes, over the cap"),
    ],
)
def test_bad_pending_draws_are_refused(draws, message, tmp_path):
    path = variant(tmp_path, "model", replace={"pending_draws.npy": npy(draws)})
    with pytest.raises(InvalidModelFile, match=message):
        TabularQ.load(path)


def test_a_big_endian_table_loads_as_the_same_numbers(tmp_path):
    # What a big-endian machine writes: still plain numbers, so it loads.
    table = stored_table("model")
    path = variant(tmp_path, "model", replace={"q_table.npy": npy(table.astype(">f4"))})
    loaded = TabularQ.load(path).q_table
    np.testing.assert_array_equal(loaded, table)
    assert loaded.dtype == np.float32


# ---------------------------------------------------------------------- the data fields
def _set(path: tuple[str, ...], value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return edit


_DISCRETE = {"type": "Discrete", "n": 16, "start": 0, "dtype": "int64"}
BAD_VALUES: dict[str, tuple[tuple[str, ...], Any, str]] = {
    "gamma above 1": (("gamma",), 1.5, r"gamma must lie in \[0, 1\], got 1.5"),
    "gamma below 0": (("gamma",), -0.1, r"gamma must lie in \[0, 1\]"),
    "exploration_rate above 1": (("exploration_rate",), 2, "exploration_rate must lie in"),
    "exploration_fraction below 0": (("exploration_fraction",), -1, "exploration_fraction must lie in"),
    "learning_rate negative constant": (("learning_rate",), -0.5, r"learning_rate must lie in \[0, 1\]"),
    "learning_rate negative": (("learning_rate",), {"type": "ConstantSchedule", "val": -1.0}, "stay in"),
    "learning rate schedule crossing 0": (
        ("learning_rate",),
        {"type": "LinearSchedule", "start": 0.5, "end": -0.5, "end_fraction": 1.0},
        "learning_rate must stay in",
    ),
    "LinearSchedule end_fraction 0": (
        ("exploration_schedule",),
        {"type": "LinearSchedule", "start": 1.0, "end": 0.05, "end_fraction": 0.0},
        "end_fraction must be positive",
    ),
    "exploration schedule above 1": (("exploration_schedule", "start"), 2.0, r"stay in \[0.0, 1.0\]"),
    "exploration schedule as a number": (("exploration_schedule",), 0.5, "must be a schedule object"),
    "unknown schedule class": (("learning_rate",), {"type": "os.system"}, "unknown schedule type"),
    "nested FloatSchedule": (
        ("learning_rate",),
        {"type": "FloatSchedule", "value_schedule": {"type": "FloatSchedule", "value_schedule": 0.1}},
        "cannot be another FloatSchedule",
    ),
    "negative seed": (("seed",), -1, "seed must be >= 0"),
    "seed over 32 bits": (("seed",), 2**32, "seed must be <="),
    "int over int64": (("num_timesteps",), 2**63, "num_timesteps must be <="),
    "window over int64": (("_stats_window_size",), 10**30, "_stats_window_size must be <="),
    "zero envs": (("n_envs",), 0, "n_envs must be >= 1"),
    "another policy class": (
        ("policy_class",),
        {"__module__": "os", "__name__": "system"},
        "policy_class must be",
    ),
    "a Box space": (("observation_space",), {"type": "Box", "low": 0, "high": 1}, "unsupported space"),
    "a nested Tuple": (
        ("observation_space",),
        {"type": "Tuple", "spaces": [_DISCRETE, {"type": "Tuple", "spaces": [_DISCRETE]}]},
        r"spaces\[1\] must be a Discrete space",
    ),
    "a space over int64": (("observation_space", "n"), 2**63, "observation_space.n must be <="),
    "a space that does not fit its dtype": (
        ("observation_space",),
        {**_DISCRETE, "dtype": "int8", "n": 300},
        "do not fit its dtype int8",
    ),
    "a table over the size limit": (
        ("observation_space", "n"),
        10**6,
        r"needs 48000000 bytes with its visit counts, over the limit of 1048576",
    ),
    "a stored limit below the table": (
        ("policy_kwargs", "max_table_bytes"),
        100,
        "over the limit of 100 bytes",
    ),
    "an unknown policy_kwargs key": (("policy_kwargs", "net_arch"), [64], "unknown keys"),
    "an unknown table dtype": (("policy_kwargs", "dtype"), "float16", "'float64' or 'float32'"),
    "a last observation out of the space": (("_last_obs",), [[16]], "values outside"),
    "a last observation per env missing": (("_last_obs",), [[0, 1]], "one observation per env"),
    "a last observation below int64": (("_last_obs",), [[-(2**63) - 1]], r"_last_obs\[0\]\[0\] must be >="),
    "an episode without its return": (("ep_info_buffer",), [{"l": 3.0}], "'r' and 'l'"),
    "an episode with a string": (("ep_info_buffer",), [{"r": "1", "l": 3.0}], "finite number"),
    "a generator other than PCG64": (("rng_state", "bit_generator"), "MT19937", "must be 'PCG64'"),
    "a generator word over 32 bits": (("rng_state", "uinteger"), 2**40, "uinteger must be <="),
    "a generator state over 128 bits": (("rng_state", "state", "state"), 2**128, "must be <="),
    "the wrong file kind": (("file_kind",), "policy", "it holds a 'policy', expected a 'model'"),
    "checksums of an unknown member": (("checksums", "extra.npy"), "0" * 64, "'checksums' must map"),
}


@pytest.mark.parametrize("case", list(BAD_VALUES))
def test_a_bad_value_in_a_field_is_refused(case, tmp_path):
    path_in_data, value, message = BAD_VALUES[case]
    path = variant(tmp_path, "model", edit=_set(path_in_data, value))
    with pytest.raises(InvalidModelFile, match=message):
        TabularQ.load(path)
    with pytest.raises(InvalidModelFile, match=message):
        TabularQ(frozen_lake(), policy_kwargs=POLICY_KWARGS).set_parameters(path)


# One value of each JSON type; a field gets every one whose type differs from its real value's.
SAMPLES = {"string": "x", "list": [1], "object": {"a": 1}, "null": None, "bool": True, "number": 1.5}
# Fields that take more than one JSON type: these replacements are valid.
ALSO_VALID = {
    (("seed",), "null"),
    (("tensorboard_log",), "null"),
    (("q_init",), "number"),
    # Format 2 writes these as null when the model has none (before its first learn).
    (("_last_obs",), "null"),
    (("ep_info_buffer",), "null"),
    (("ep_success_buffer",), "null"),
}


def json_type(value: Any) -> str:
    names = {str: "string", list: "list", dict: "object", type(None): "null", bool: "bool"}
    return names.get(type(value), "number")


def field_paths(data: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    """Every key of ``data`` and of the objects nested in it (not inside lists)."""
    for key, value in data.items():
        yield (*prefix, key)
        if isinstance(value, dict):
            yield from field_paths(value, (*prefix, key))


def wrong_values(value: Any, path: tuple[str, ...]) -> list[Any]:
    kinds = [kind for kind in SAMPLES if kind != json_type(value) and (path, kind) not in ALSO_VALID]
    if isinstance(value, int) and not isinstance(value, bool):
        kinds.append("number")  # 1.5 where an int is expected
    return [SAMPLES[kind] for kind in kinds]


def _cases(kind: str) -> list[Any]:
    data = json.loads(members_of(real_file(kind))["data"])

    def lookup(path: tuple[str, ...]) -> Any:
        return functools.reduce(lambda node, key: node[key], path, data)

    return [
        pytest.param(kind, path, wrong_values(lookup(path), path), id=f"{kind}:{'.'.join(path)}")
        for path in field_paths(data)
    ]


@pytest.mark.parametrize(("kind", "path_in_data", "values"), _cases("model") + _cases("policy"))
def test_a_wrong_type_in_any_field_is_refused(kind, path_in_data, values, tmp_path):
    load = TabularQ.load if kind == "model" else TabularPolicy.load
    assert values
    for value in values:
        # The members are untouched, so the stored checksums stay right (and are under test too).
        path = variant(tmp_path, kind, edit=_set(path_in_data, value), fix_checksums=False)
        try:
            load(path)
        except InvalidModelFile:
            continue
        except Exception as error:
            pytest.fail(f"{'.'.join(path_in_data)}={value!r} raised {type(error).__name__}: {error}")
        pytest.fail(f"{'.'.join(path_in_data)}={value!r} was loaded")


# -------------------------------------------------------------- versions and unknown keys
@pytest.mark.parametrize(
    ("version", "extra_key", "message"),
    [
        (FORMAT_VERSION, True, rf"fields unknown to format_version {FORMAT_VERSION}: \['future_field'\]"),
        (FORMAT_VERSION + 1, False, f"format_version {FORMAT_VERSION + 1} is newer .*; upgrade tabular-sb3"),
        (FORMAT_VERSION + 1, True, f"format_version {FORMAT_VERSION + 1} is newer .*; upgrade tabular-sb3"),
        (0, False, "'format_version' must be a positive int"),
    ],
    ids=["same version, unknown key", "newer version", "newer version, unknown key", "version 0"],
)
def test_format_version_rules(version, extra_key, message, tmp_path):
    def edit(data: dict[str, Any]) -> None:
        data["format_version"] = version
        if extra_key:
            data["future_field"] = 1

    path = variant(tmp_path, "model", edit=edit)
    with pytest.raises(InvalidModelFile, match=message):
        TabularQ.load(path)


def test_an_unknown_key_in_a_policy_file_is_refused(tmp_path):
    path = variant(tmp_path, "policy", edit=_set(("future_field",), 1))
    with pytest.raises(InvalidModelFile, match="data must have the keys"):
        TabularPolicy.load(path)


# ------------------------------------------------------------------------- checksums
@pytest.mark.parametrize("member", ["q_table.npy", "visits.npy"])
def test_one_tampered_byte_fails_the_checksum(member, loader, tmp_path):
    kind, load = loader
    content = bytearray(members_of(real_file(kind))[member])
    content[-1] ^= 0x01  # the last byte of the array's data: still a well-formed .npy
    path = variant(tmp_path, kind, replace={member: bytes(content)}, fix_checksums=False)
    with pytest.raises(InvalidModelFile, match=f"the checksum of '{member}' does not match"):
        load(path)


# --------------------------------------------------------------- Stable-Baselines3 files
@pytest.fixture(scope="module")
def dqn_file(tmp_path_factory: pytest.TempPathFactory) -> Any:
    path = tmp_path_factory.mktemp("dqn") / "dqn.zip"
    DQN("MlpPolicy", "CartPole-v1", buffer_size=100, policy_kwargs={"net_arch": [4]}, device="cpu").save(path)
    return path


def test_an_sb3_dqn_file_is_named_as_such_without_unpickling(dqn_file, loader, no_unpickling):
    _, load = loader
    with pytest.raises(InvalidModelFile, match=r"it is a Stable-Baselines3 model file .*unpickled nothing"):
        load(dqn_file)


def test_an_sb3_data_member_alone_is_named_as_such(dqn_file, tmp_path, no_unpickling):
    # Without its .pth members, the cloudpickled values in 'data' still give it away.
    path = write_zip(tmp_path / "bad.zip", {"data": members_of(dqn_file.read_bytes())["data"]})
    with pytest.raises(InvalidModelFile, match=r"Stable-Baselines3 model file .*cloudpickled values"):
        TabularQ.load(path)


# ---------------------------------------------------------------- oversized members
MIB = 2**20


def write_bomb(path: Any, kind: str, member: str, size: int) -> Any:
    """The real file with ``member`` replaced by ``size`` zero bytes, streamed into the zip."""
    members = members_of(real_file(kind))
    chunk = bytes(MIB)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, content in members.items():
            if name != member:
                archive.writestr(name, content)
        with archive.open(member, "w") as stream:
            for _ in range(size // MIB):
                stream.write(chunk)
    return path


def patch_central_directory(path: Any, member: str, offset: int, value: int, fmt: str = "<I") -> None:
    """Overwrite one field of ``member``'s central directory entry (where zipfile reads it)."""
    raw = bytearray(path.read_bytes())
    end = raw.rindex(b"PK\x05\x06")
    count, _, position = struct.unpack_from("<HII", raw, end + 10)
    for _ in range(count):
        name_length, extra_length, comment_length = struct.unpack_from("<HHH", raw, position + 28)
        if raw[position + 46 : position + 46 + name_length] == member.encode():
            struct.pack_into(fmt, raw, position + offset, value)
        position += 46 + name_length + extra_length + comment_length
    path.write_bytes(bytes(raw))


class CountingFile(io.BytesIO):
    """A file in memory that counts the bytes read from it."""

    bytes_read = 0

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        self.bytes_read += len(data)
        return data

    def read1(self, size: int | None = -1) -> bytes:
        data = super().read1(size)
        self.bytes_read += len(data)
        return data

    def readinto(self, buffer: Any) -> int:
        count = super().readinto(buffer)
        self.bytes_read += count
        return count


def refused_without_decompressing(path: Any, member: str, message: str) -> None:
    """The load fails having read under a tenth of the bomb's compressed bytes, within 16 MiB."""
    compressed = zipfile.ZipFile(path).getinfo(member).compress_size
    file = CountingFile(path.read_bytes())
    tracemalloc.start()
    try:
        with pytest.raises(InvalidModelFile, match=message):
            TabularQ.load(file)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert file.bytes_read < compressed / 10, f"read {file.bytes_read} of {compressed} compressed bytes"
    assert peak < 16 * MIB, f"peak memory {peak / MIB:.0f} MiB"


@pytest.mark.parametrize("member", ["data", "q_table.npy"])
def test_a_zip_bomb_is_refused_from_its_declared_size(member, tmp_path):
    path = write_bomb(tmp_path / "bomb.zip", "model", member, 300 * MIB)
    assert path.stat().st_size < 5 * MIB
    refused_without_decompressing(path, member, f"the member '{member}' declares 314572800 bytes, over")


def test_a_member_longer_than_it_declares_is_refused_while_reading(tmp_path):
    path = write_bomb(tmp_path / "bomb.zip", "model", "q_table.npy", 100 * MIB)
    patch_central_directory(path, "q_table.npy", offset=24, value=1000)  # the uncompressed size
    refused_without_decompressing(path, "q_table.npy", "the member 'q_table.npy' cannot be read")


@pytest.mark.parametrize(
    ("offset", "value", "fmt", "message"),
    [(8, 0x1, "<H", "encrypted"), (10, 99, "<H", "compression method")],
    ids=["encrypted", "unknown compression"],
)
def test_a_member_that_zipfile_cannot_read_is_refused(offset, value, fmt, message, loader, tmp_path):
    kind, load = loader
    path = variant(tmp_path, kind)
    patch_central_directory(path, "q_table.npy", offset, value, fmt)
    with pytest.raises(InvalidModelFile, match=f"'q_table.npy' cannot be read.*{message}"):
        load(path)


def test_two_members_of_one_name_are_refused(loader, tmp_path):
    kind, load = loader
    members = members_of(real_file(kind))
    path = write_zip(tmp_path / "bad.zip", [*members.items(), ("q_table.npy", members["q_table.npy"])])
    with pytest.raises(InvalidModelFile, match="two members of the same name"):
        load(path)


def test_load_takes_a_smaller_table_limit(tmp_path):
    path = variant(tmp_path, "model")
    with pytest.raises(InvalidModelFile, match=r"needs 768 bytes .*over the limit of 700 bytes"):
        TabularQ.load(path, max_table_bytes=700)
