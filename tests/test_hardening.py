"""Hardening of the model file and of the argument checks: one test (or more) per probe that failed.

An env id from a file imports nothing; paths that are not regular files are refused before any
read; duplicate JSON keys, an even PCG64 increment, huge integers and nonsense step sizes in a file
are refused (or warned about) naming the field; bad path and limit arguments are a TypeError or a
ValueError; echoed values are short; the tile coder checks its size up front; temporary files name
their writer and are cleaned up. Like test_bad_inputs.py, this file also runs under ``python -O``.
"""

from __future__ import annotations

import io
import json
import math
import os
import pathlib
import re
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import tracemalloc
import warnings
import zipfile
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import UNDER_O, frozen_lake, run_under_python_O
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule
from test_resume import DECAYING, StopOrRaise, assert_same_state, current_obs, model_for

from tabular_sb3 import TabularPolicy, TabularQ
from tabular_sb3.common import checks
from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.env_ids import check_env_id
from tabular_sb3.common.files import _HOST, remove_stale_temporaries
from tabular_sb3.common.schedules import (
    CountdownSchedule,
    ExponentialSchedule,
    PerVisitStepSize,
    check_step_size,
    schedule_bounds,
)
from tabular_sb3.common.tile_coding import TileCoder, TileCoding

REPOSITORY = pathlib.Path(__file__).parent.parent
HUGE = 10**400  # fits JSON and Python, not a float


def saved(model: Any) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


_FILES: dict[str, bytes] = {}


def real_file() -> bytes:
    """A saved model made from an env id, so that its file holds an env spec."""
    if "model" not in _FILES:
        _FILES["model"] = saved(TabularQ("FrozenLake-v1", seed=0).learn(200))
    return _FILES["model"]


def members_of(raw: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(raw)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def with_data(tmp_path: pathlib.Path, content: bytes | Callable[[dict[str, Any]], None]) -> pathlib.Path:
    """The real file with its ``data`` member edited (a function) or replaced (bytes)."""
    members = members_of(real_file())
    if callable(content):
        data = json.loads(members["data"])
        content(data)
        content = json.dumps(data).encode()
    members["data"] = content
    path = tmp_path / "edited.zip"
    with zipfile.ZipFile(path, "w") as archive:
        for name, member in members.items():
            archive.writestr(name, member)
    return path


def setter(*keys: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        target = data
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value

    return edit


# ------------------------------------------------------- 1. env ids from a file import nothing
@pytest.fixture
def planted_module(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> pathlib.Path:
    """An importable module that, when imported, creates the returned marker file."""
    marker = tmp_path / "module-imported"
    (tmp_path / "planted_module_for_tests.py").write_text(
        f"import pathlib\npathlib.Path({str(marker)!r}).touch()\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "planted_module_for_tests", raising=False)
    return marker


def test_a_module_prefix_in_a_loaded_env_id_is_refused_and_nothing_is_imported(planted_module, tmp_path):
    path = with_data(tmp_path, setter("env_spec", "env_id", value="planted_module_for_tests:FrozenLake-v1"))
    model = TabularQ.load(path)  # loading builds no env, so it succeeds
    with pytest.raises(ValueError, match=r"'planted_module_for_tests:FrozenLake-v1' names a module"):
        model.make_env()
    assert not planted_module.exists()
    # The explicit opt-in makes it as Gymnasium would: the module is imported.
    env = model.make_env(allow_import=True)
    assert planted_module.exists()
    assert env.unwrapped.spec.id == "FrozenLake-v1"


@pytest.mark.parametrize("env_id", ["NoSuchEnv-v0", "FrozenLake-v99", "not an id"])
def test_an_unregistered_env_id_from_a_file_is_refused(env_id, tmp_path):
    model = TabularQ.load(with_data(tmp_path, setter("env_spec", "env_id", value=env_id)))
    with pytest.raises(ValueError, match=f"env_id '{env_id}' is not registered"):
        model.make_env()


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "FrozenLake", "MountainCar-v0", "CliffWalking-v1"])
def test_a_registered_env_id_is_accepted(env_id):
    assert check_env_id(env_id) == env_id


def test_a_registered_env_id_from_a_file_is_made(tmp_path):
    model = TabularQ.load(io.BytesIO(real_file()))
    assert model.make_env().unwrapped.spec.id == "FrozenLake-v1"
    # The loaded spec equals the one it was saved from, as before.
    assert model.env_spec == TabularQ("FrozenLake-v1").env_spec


@pytest.mark.parametrize(("env_id", "error"), [(123, TypeError), (None, TypeError), ("os:X-v0", ValueError)])
def test_check_env_id_refuses_bad_ids(env_id, error):
    with pytest.raises(error, match="env_id"):
        check_env_id(env_id)


# ------------------------------------------------------------------ 2. what checksums cover
def test_data_is_not_covered_by_the_checksums_as_security_md_says(tmp_path):
    # An edit of 'data' needs no checksum recomputed: the checksums are for damage only.
    model = TabularQ.load(with_data(tmp_path, setter("gamma", value=0.5)))
    assert model.gamma == 0.5
    security = (REPOSITORY / "SECURITY.md").read_text()
    assert "`data` member itself is not covered" in security
    assert "accidental damage" in security


# ------------------------------------------------------------- 3. paths that are not files
def _load_in_thread(path: pathlib.Path) -> BaseException | None:
    """Load ``path`` in a thread, so that a regression that blocks fails instead of hanging."""
    outcome: list[BaseException | None] = []

    def target() -> None:
        try:
            TabularQ.load(path)
            outcome.append(None)
        except BaseException as error:
            outcome.append(error)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout=120)
    assert outcome, f"load({path}) did not return"
    return outcome[0]


def _fifo(tmp_path: pathlib.Path, opened: list[socket.socket]) -> pathlib.Path:
    os.mkfifo(tmp_path / "fifo")
    return tmp_path / "fifo"


def _link_to_dev_zero(tmp_path: pathlib.Path, opened: list[socket.socket]) -> pathlib.Path:
    (tmp_path / "model.zip").symlink_to("/dev/zero")
    return tmp_path / "model.zip"


def _socket(tmp_path: pathlib.Path, opened: list[socket.socket]) -> pathlib.Path:
    server = socket.socket(socket.AF_UNIX)
    opened.append(server)
    try:
        server.bind(str(tmp_path / "sock"))
    except OSError as error:  # a temporary folder too long for a socket's address
        pytest.skip(f"cannot bind a socket there: {error}")
    return tmp_path / "sock"


@pytest.fixture
def opened_sockets() -> Any:
    opened: list[socket.socket] = []
    yield opened
    for server in opened:
        server.close()


SPECIAL_FILES = {
    "a FIFO": (_fifo, "FIFO"),
    "a symlink to /dev/zero": (_link_to_dev_zero, r"a link to /dev/zero\) is a character device"),
    "/dev/null": (lambda tmp_path, opened: pathlib.Path("/dev/null"), "character device"),
    "a socket": (_socket, "socket"),
}


@pytest.mark.skipif(not hasattr(os, "mkfifo") or not os.path.exists("/dev/zero"), reason="POSIX only")
@pytest.mark.parametrize("kind", list(SPECIAL_FILES))
def test_a_path_that_is_not_a_regular_file_is_refused_before_reading(kind, tmp_path, opened_sockets):
    build, message = SPECIAL_FILES[kind]
    path = build(tmp_path, opened_sockets)
    error = _load_in_thread(path)
    assert isinstance(error, ValueError), repr(error)
    assert not isinstance(error, InvalidModelFile)
    assert str(path) in str(error)
    assert re.search(message, str(error)), str(error)


def test_a_directory_keeps_is_a_directory_error(tmp_path):
    (tmp_path / "folder").mkdir()
    with pytest.raises(IsADirectoryError, match="folder"):
        TabularQ.load(tmp_path / "folder")


# ----------------------------------------------------------------------- 4. duplicate keys
@pytest.mark.parametrize(
    ("duplicate", "key"),
    [(', "gamma": 0.5}', "gamma"), (', "file_kind": "model"}', "file_kind")],
    ids=["gamma", "file_kind"],
)
def test_a_duplicate_top_level_key_is_refused(duplicate, key, tmp_path):
    text = members_of(real_file())["data"].decode().rstrip()
    path = with_data(tmp_path, (text[:-1] + duplicate).encode())
    with pytest.raises(InvalidModelFile, match=f"'data' holds the key '{key}' twice"):
        TabularQ.load(path)


def test_a_duplicate_nested_key_is_refused(tmp_path):
    text = members_of(real_file())["data"].decode()
    edited = text.replace('"bit_generator": "PCG64"', '"bit_generator": "PCG64", "bit_generator": "PCG64"')
    assert edited != text
    with pytest.raises(InvalidModelFile, match="'bit_generator' twice"):
        TabularQ.load(with_data(tmp_path, edited.encode()))


# ---------------------------------------------------------------------- 5. the PCG64 state
@pytest.mark.parametrize("inc", [0, 2, 2**127])
def test_an_even_pcg64_increment_is_refused(inc, tmp_path):
    path = with_data(tmp_path, setter("rng_state", "state", "inc", value=inc))
    with pytest.raises(InvalidModelFile, match=r"rng_state\.state\.inc must be odd"):
        TabularQ.load(path)


def test_an_odd_pcg64_increment_loads_and_draws_as_numpy_would(tmp_path):
    path = with_data(tmp_path, setter("rng_state", "state", "inc", value=12345))
    draws = TabularQ.load(path)._rng.random(3)
    reference = np.random.Generator(np.random.PCG64())
    reference.bit_generator.state = json.loads(members_of(path.read_bytes())["data"])["rng_state"]
    np.testing.assert_array_equal(draws, reference.random(3))


# ------------------------------------------------------------- 6. huge integers in a file
HUGE_FIELDS = {
    "num_timesteps": (("num_timesteps",), "num_timesteps must be <="),
    "gamma": (("gamma",), "gamma must be finite: <an int of about 401 digits>"),
    "learning_rate": (("learning_rate",), "learning_rate must be finite"),
    "q_init": (("q_init",), "q_init must be finite"),
    "_current_progress_remaining": (("_current_progress_remaining",), "_current_progress_remaining must be"),
    "observation_space.n": (("observation_space", "n"), "observation_space.n must be <="),
    "exploration_rate": (("exploration_rate",), "exploration_rate must be finite"),
    "exploration_schedule.start": (("exploration_schedule", "start"), "exploration_schedule.start must be"),
    "seed": (("seed",), "seed must be <="),
    "rng_state.state.state": (("rng_state", "state", "state"), "rng_state.state.state must be <="),
}


@pytest.mark.parametrize("field", list(HUGE_FIELDS))
@pytest.mark.parametrize("sign", [1, -1], ids=["positive", "negative"])
def test_a_huge_integer_in_a_field_is_refused_naming_it(field, sign, tmp_path):
    keys, message = HUGE_FIELDS[field]
    path = with_data(tmp_path, setter(*keys, value=sign * HUGE))
    with pytest.raises(InvalidModelFile) as info:
        TabularQ.load(path)
    assert field in str(info.value)
    if sign == 1:
        assert message in str(info.value)
    assert len(str(info.value)) < 600


def _number_paths(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """The path of every number in ``data`` (the first three items of each list)."""
    if isinstance(node, dict):
        return [found for key, value in node.items() for found in _number_paths(value, (*path, key))]
    if isinstance(node, list):
        return [found for i, value in enumerate(node[:3]) for found in _number_paths(value, (*path, i))]
    return [path] if isinstance(node, (int, float)) and not isinstance(node, bool) else []


@pytest.mark.parametrize(
    ("env_id", "preset"),
    [("FrozenLake-v1", "default"), ("CartPole-v0", "lab"), ("MountainCar-v0", "default")],
    ids=["FrozenLake (success threshold)", "CartPole lab (penalty, grid)", "MountainCar (tile coding)"],
)
def test_a_huge_integer_in_any_numeric_field_is_refused_as_invalid(env_id, preset, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # CartPole-v0 is an old version
        members = members_of(saved(TabularQ(env_id, preset=preset, seed=0)))
    data = json.loads(members["data"])
    paths = [path for path in _number_paths(data) if path[0] != "checksums"]
    assert len(paths) > 25
    failures = []
    for path in paths:
        for value in (HUGE, -HUGE):
            edited = json.loads(members["data"])
            setter(*path, value=value)(edited)
            archive = tmp_path / "edited.zip"
            with zipfile.ZipFile(archive, "w") as out:
                for name, content in {**members, "data": json.dumps(edited).encode()}.items():
                    out.writestr(name, content)
            try:
                TabularQ.load(archive)
            except InvalidModelFile:
                continue
            except Exception as error:
                failures.append(
                    f"{path} = {'-' if value < 0 else ''}10**400: {type(error).__name__}: {error}"
                )
                continue
            failures.append(f"{path} = {'-' if value < 0 else ''}10**400 was loaded")
    assert failures == []


# --------------------------------------------------------------------------- 7. bad paths
BAD_PATHS = [None, 123, 1.5, b"model.zip", ["model.zip"], object()]
LOADERS: dict[str, Callable[[Any], Any]] = {
    "TabularQ.load": TabularQ.load,
    "TabularPolicy.load": TabularPolicy.load,
}


@pytest.mark.parametrize("path", BAD_PATHS, ids=lambda value: type(value).__name__)
@pytest.mark.parametrize("loader", list(LOADERS))
def test_load_refuses_a_path_of_the_wrong_type(loader, path):
    with pytest.raises(TypeError, match=r"path must be a str, an os\.PathLike or a binary file object"):
        LOADERS[loader](path)


@pytest.mark.parametrize("path", BAD_PATHS, ids=lambda value: type(value).__name__)
@pytest.mark.parametrize("saver", ["model", "policy"])
def test_save_refuses_a_path_of_the_wrong_type(saver, path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    model = TabularQ(frozen_lake())
    with pytest.raises(TypeError, match=r"path must be a str, an os\.PathLike or a binary file object"):
        (model if saver == "model" else model.policy).save(path)
    assert list(tmp_path.iterdir()) == []


def test_save_below_an_existing_file_is_refused_naming_the_path_before_writing(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    target = tmp_path / "file" / "sub" / "model.zip"
    with pytest.raises(NotADirectoryError, match="is a file, not a folder") as info:
        TabularQ(frozen_lake()).save(target)
    assert str(target) in str(info.value)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["file"]
    assert (tmp_path / "file").read_text() == "not a folder"


def test_save_onto_a_folder_is_refused_naming_it(tmp_path):
    (tmp_path / "model.zip").mkdir()
    with pytest.raises(IsADirectoryError, match="cannot save over a folder") as info:
        TabularQ(frozen_lake()).save(tmp_path / "model.zip")
    assert str(tmp_path / "model.zip") in str(info.value)
    assert list((tmp_path / "model.zip").iterdir()) == []


def test_a_folder_that_refuses_the_temporary_file_names_the_target(tmp_path, monkeypatch):
    # As in a read-only folder (which root could still write, so the refusal is simulated).
    original = os.open

    def refuse(path: Any, flags: int, *args: Any) -> int:
        if str(path).endswith(".tmp"):
            raise PermissionError(13, "Permission denied", str(path))
        return original(path, flags, *args)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(PermissionError, match=r"cannot save to .*model\.zip: Permission denied") as info:
        TabularQ(frozen_lake()).save(tmp_path / "model.zip")
    assert info.value.filename == str(tmp_path / "model.zip")
    assert list(tmp_path.iterdir()) == []


def test_an_empty_path_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="path must not be empty"):
        TabularQ(frozen_lake()).save("")
    with pytest.raises(ValueError, match="path must not be empty"):
        TabularQ.load("")


def test_file_objects_in_the_wrong_mode_are_refused(tmp_path):
    model = TabularQ(frozen_lake())
    model.save(tmp_path / "model.zip")
    with (
        open(tmp_path / "model.zip", encoding="latin-1") as text,
        pytest.raises(TypeError, match="text file"),
    ):
        TabularQ.load(text)
    with (
        open(tmp_path / "model.zip", "rb") as readable,
        pytest.raises(ValueError, match="not open for writing"),
    ):
        model.save(readable)
    closed = io.BytesIO()
    closed.close()
    with pytest.raises(ValueError, match="closed file"):
        TabularQ.load(closed)


def test_str_pathlike_and_binary_files_are_accepted(tmp_path):
    model = TabularQ(frozen_lake(), seed=0)
    model.save(str(tmp_path / "a"))
    model.save(tmp_path / "b.zip")
    with open(tmp_path / "c.zip", "wb") as file:
        model.save(file)
    for name in ("a", "a.zip", "b.zip"):
        np.testing.assert_array_equal(TabularQ.load(str(tmp_path / name)).q_table, model.q_table)
    with open(tmp_path / "c.zip", "rb") as file:
        np.testing.assert_array_equal(TabularQ.load(file).q_table, model.q_table)


# ------------------------------------------------------------- 8. step sizes in a file
def test_a_step_size_above_1_in_a_file_loads_with_a_warning(tmp_path):
    path = with_data(tmp_path, setter("learning_rate", value=5))
    with pytest.warns(UserWarning, match="learning_rate reaches 5.0, above 1"):
        model = TabularQ.load(path)
    assert model.learning_rate == 5.0


def test_a_schedule_above_1_in_a_file_loads_with_a_warning(tmp_path):
    schedule = {"type": "LinearSchedule", "start": 1.5, "end": 0.1, "end_fraction": 1.0}
    with pytest.warns(UserWarning, match="learning_rate reaches 1.5"):
        TabularQ.load(with_data(tmp_path, setter("learning_rate", value=schedule)))


@pytest.mark.parametrize(
    "value",
    [-0.1, {"type": "LinearSchedule", "start": 0.5, "end": -0.1, "end_fraction": 1.0}],
    ids=["constant", "schedule"],
)
def test_a_negative_step_size_in_a_file_stays_refused(value, tmp_path):
    with pytest.raises(InvalidModelFile, match=r"learning_rate must (lie|stay) in \[0, 1\]"):
        TabularQ.load(with_data(tmp_path, setter("learning_rate", value=value)))


@pytest.mark.parametrize(
    "schedule",
    [
        LinearSchedule(0.5, 0.0, 1.0),
        FloatSchedule(LinearSchedule(0.5, 0.0, 0.5)),
        CountdownSchedule(0.5, 0.0, duration=10),
    ],
    ids=["LinearSchedule", "FloatSchedule", "CountdownSchedule"],
)
def test_a_step_size_schedule_that_reaches_0_saves_and_loads(schedule, tmp_path):
    model = TabularQ(frozen_lake(), learning_rate=schedule, seed=0)
    model.save(tmp_path / "model.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = TabularQ.load(tmp_path / "model.zip")
    assert schedule_bounds(loaded.learning_rate) == (0.0, 0.5)


def test_a_constant_step_size_of_0_in_a_file_loads(tmp_path):
    assert TabularQ.load(with_data(tmp_path, setter("learning_rate", value=0.0))).learning_rate == 0.0


@pytest.mark.parametrize("value", [5, 1.0000001])
def test_a_progress_above_1_in_a_file_is_refused(value, tmp_path):
    with pytest.raises(InvalidModelFile, match=r"_current_progress_remaining must lie in \[-inf, 1.0\]"):
        TabularQ.load(with_data(tmp_path, setter("_current_progress_remaining", value=value)))


def test_a_slightly_negative_progress_loads(tmp_path):
    # SB3's 1 - num_timesteps / total goes below 0 when several envs overshoot the last step.
    loaded = TabularQ.load(with_data(tmp_path, setter("_current_progress_remaining", value=-0.02)))
    assert loaded._current_progress_remaining == -0.02


SCHEDULE_BOUNDS = [
    (0.3, (0.3, 0.3)),
    (ConstantSchedule(0.2), (0.2, 0.2)),
    (LinearSchedule(0.5, 0.0, 1.0), (0.0, 0.5)),
    (FloatSchedule(LinearSchedule(0.1, 0.9, 0.5)), (0.1, 0.9)),
    (ExponentialSchedule(1.0, 0.01), (0.01, 1.0)),
    (CountdownSchedule(0.8, 0.1, duration=5, count=100), (0.1, 0.8)),
    (PerVisitStepSize(0.5, floor=0.05), (0.05, 0.5)),
]


@pytest.mark.parametrize(("schedule", "bounds"), SCHEDULE_BOUNDS, ids=lambda v: type(v).__name__)
def test_schedule_bounds(schedule, bounds):
    assert schedule_bounds(schedule) == pytest.approx(bounds)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (1.5, r"learning_rate must lie in \[0, 1\], got 1.5"),
        (-0.5, r"learning_rate must lie in \[0, 1\], got -0.5"),
        (1e9, r"must lie in \[0, 1\], got 1000000000.0"),
        (LinearSchedule(2.0, 0.1, 1.0), r"learning_rate must stay in \[0, 1\], got values 0.1 to 2.0"),
        (CountdownSchedule(5.0, 0.1, duration=10, count=100), r"got values 0.1 to 5.0"),
    ],
)
def test_check_step_size_refuses_values_outside_0_1(value, message):
    with pytest.raises(ValueError, match=message):
        check_step_size("learning_rate", value)


@pytest.mark.parametrize("value", [0.0, 1.0, 0.5, LinearSchedule(1.0, 0.0, 1.0)])
def test_check_step_size_accepts_values_in_0_1(value):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_step_size("learning_rate", value)
        check_step_size("learning_rate", value, warn_above_one=True)


# --------------------------------------------------------------------- 9. max_table_bytes
@pytest.mark.parametrize(
    ("limit", "error", "message"),
    [
        (0, ValueError, "max_table_bytes must be >= 1, got 0"),
        (-5, ValueError, "max_table_bytes must be >= 1, got -5"),
        ("x", TypeError, "max_table_bytes must be an int, got str 'x'"),
        (1.5, TypeError, "max_table_bytes must be an int"),
        (True, TypeError, "max_table_bytes must be an int"),
    ],
)
def test_load_refuses_a_bad_max_table_bytes_before_reading(limit, error, message, tmp_path):
    with pytest.raises(error, match=message):
        TabularQ.load(tmp_path / "missing.zip", max_table_bytes=limit)


def test_load_takes_a_positive_max_table_bytes(tmp_path):
    path = with_data(tmp_path, lambda data: None)
    TabularQ.load(path, max_table_bytes=10**6)
    with pytest.raises(InvalidModelFile, match="over the limit of 1 bytes"):
        TabularQ.load(path, max_table_bytes=1)


# ------------------------------------------------------------------------ 10. message size
def test_a_five_million_number_learning_rate_gives_a_short_message():
    with pytest.raises(TypeError, match="learning_rate must be") as info:
        TabularQ(frozen_lake(), learning_rate=[0.1] * 5_000_000)
    assert len(str(info.value)) < 1000
    assert "..." in str(info.value)


@pytest.mark.parametrize(
    ("keys", "value"),
    [
        (("file_kind",), "x" * 10**6),
        (("tensorboard_log",), list(range(10**5))),
        (("learning_rate",), {"type": "y" * 10**6}),
        (("observation_space", "dtype"), "z" * 10**6),
        (("policy_kwargs", "dtype"), ["w"] * 10**5),
    ],
    ids=["file_kind", "tensorboard_log", "learning_rate", "observation_space.dtype", "policy_kwargs.dtype"],
)
def test_a_huge_value_in_a_file_gives_a_short_message(keys, value, tmp_path):
    with pytest.raises(InvalidModelFile) as info:
        TabularQ.load(with_data(tmp_path, setter(*keys, value=value)))
    assert len(str(info.value)) < 1000


class BadRepr:
    def __repr__(self) -> str:
        raise RuntimeError("no repr")


@pytest.mark.parametrize(
    ("value", "start"),
    [
        (list(range(5_000_000)), "[0, 1, 2"),
        ("s" * 10**6, "'sss"),
        (10**5000, "<an int of about 5001 digits>"),
        (-(10**400), "-<an int of about 401 digits>"),
        (np.zeros(10**6), "array("),
        ({i: i for i in range(10**5)}, "{0: 0"),
        (BadRepr(), "<BadRepr instance"),
    ],
    ids=["list", "str", "int beyond str digits", "negative int", "array", "dict", "failing repr"],
)
def test_shown_caps_every_value(value, start):
    text = checks.shown(value)
    assert text.startswith(start)
    assert len(text) <= checks.MAX_SHOWN


# ------------------------------------------------------------------------ the checks module
CHECK_CASES = [
    (checks.check_int, ("n", "3"), TypeError, "n must be an int, got str '3'"),
    (checks.check_int, ("n", 2.0), TypeError, "n must be an int, got float 2.0"),
    (checks.check_int, ("n", True), TypeError, "n must be an int, got bool True"),
    (checks.check_int, ("n", 0, 1), ValueError, "n must be >= 1, got 0"),
    (checks.check_int, ("n", 5, None, 4), ValueError, "n must be <= 4, got 5"),
    (checks.check_int, ("seed", -1, 0, 2**32 - 1), ValueError, "seed must be between 0 and 4294967295"),
    (checks.check_int, ("n", HUGE, 0, 10), ValueError, "n must be between 0 and 10, got <an int of about"),
    (checks.check_range, ("gamma", "0.9", 0, 1), TypeError, "gamma must be a number, got str '0.9'"),
    (checks.check_range, ("gamma", HUGE, 0, 1), ValueError, "gamma must be finite: <an int of about 401"),
    (checks.check_range, ("gamma", -HUGE, 0, 1), ValueError, "gamma must be finite"),
    (checks.check_range, ("gamma", math.nan, 0, 1), ValueError, "gamma must be finite, got nan"),
    (checks.check_range, ("gamma", 1.5, 0.0, 1.0), ValueError, r"gamma must lie in \[0.0, 1.0\], got 1.5"),
    (checks.check_range, ("lr", 0.0, 0.0, None, True), ValueError, r"lr must lie in \(0.0, inf\), got 0.0"),
    (checks.check_finite, ("r", "1"), TypeError, "r must be a finite number, got str '1'"),
    (checks.check_finite, ("r", math.inf), ValueError, "r must be finite, got inf"),
    (checks.check_unit_interval, ("p", 2), ValueError, r"p must lie in \[0, 1\], got 2.0"),
    (checks.check_unit_interval, ("p", None), TypeError, "p must be a number, got NoneType None"),
    (checks.check_str, ("s", 3), TypeError, "s must be a string, got int 3"),
    (checks.check_str, ("s", " ", False), ValueError, "s must not be empty"),
]


@pytest.mark.parametrize(("check", "arguments", "error", "message"), CHECK_CASES)
def test_each_check_names_the_argument_and_raises_type_or_value_error(check, arguments, error, message):
    with pytest.raises(error, match=message) as info:
        check(*arguments)
    assert type(info.value) is error  # never an OverflowError or a numpy error


@pytest.mark.parametrize(
    ("check", "arguments", "expected"),
    [
        (checks.check_int, ("n", np.int64(3), 0), 3),
        (checks.check_int, ("n", 2**63, 0), 2**63),
        (checks.check_range, ("x", np.float32(0.5), 0, 1), 0.5),
        (checks.check_range, ("x", 1, 0, 1), 1.0),
        (checks.check_finite, ("x", -(2**60)), float(-(2**60))),
        (checks.check_unit_interval, ("x", 0), 0.0),
        (checks.check_str, ("s", ""), ""),
    ],
)
def test_each_check_returns_the_accepted_value(check, arguments, expected):
    result = check(*arguments)
    assert result == expected
    assert type(result) is type(expected)


# ------------------------------------------------------------------------ 11. tile coder sizes
MOUNTAIN_CAR = "MountainCar-v0"


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"tiles": 2.5, "n_tilings": 8}, TypeError, "tiles must be a positive int .*got float 2.5"),
        ({"tiles": "8", "n_tilings": 8}, TypeError, "tiles must be a positive int"),
        ({"tiles": [8, 2.5], "n_tilings": 8}, TypeError, r"tiles\[1\] must be a positive int"),
        ({"tiles": [8, 8, 8], "n_tilings": 8}, ValueError, r"one positive int per dimension \(2\)"),
        ({"tiles": 8, "n_tilings": 2.0}, TypeError, "n_tilings must be a positive int"),
        ({"tiles": 8, "n_tilings": 0}, ValueError, "n_tilings must be a positive int"),
        (
            {"tiles": 8, "n_tilings": 10**7},
            ValueError,
            r"tiles=\[8, 8\] and n_tilings=10000000 .*max_table_bytes",
        ),
        ({"tiles": 10**6, "n_tilings": 8}, ValueError, r"tiles=\[1000000, 1000000\] .*over the limit"),
        ({"tiles": 8, "n_tilings": HUGE}, ValueError, "n_tilings=<an int of about 401 digits>"),
        ({"tiles": 8, "n_tilings": 8, "max_table_bytes": 0}, ValueError, "max_table_bytes must be >= 1"),
    ],
)
def test_tile_coding_checks_its_arguments_and_size_up_front(kwargs, error, message):
    env = gym.make(MOUNTAIN_CAR)
    tracemalloc.start()
    try:
        with pytest.raises(error, match=message):
            TileCoding(env, **kwargs)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, f"{peak / 2**20:.0f} MiB allocated before the refusal"


def test_tile_coding_takes_the_table_limit_that_tabular_q_takes():
    # 8 tilings of 81 tiles: 648 weights per action, 7776 bytes at the least.
    with pytest.raises(ValueError, match="at least 7776 bytes, over the limit of 7000 bytes"):
        TileCoder([0.0, 0.0], [1.0, 1.0], 8, 8, max_table_bytes=7000)
    coder = TileCoder([0.0, 0.0], [1.0, 1.0], 8, 8, max_table_bytes=7776)
    assert TileCoder.from_config(coder.config()) == coder
    with pytest.raises(ValueError, match="over the limit of 7000 bytes"):
        TileCoder.from_config(coder.config(), max_table_bytes=7000)


# ------------------------------------------------------------------------ 17. temporary files
def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_temporary_file_names_its_writer(tmp_path, monkeypatch):
    seen = []
    original = os.replace

    def spy(source: Any, target: Any) -> None:
        seen.append(pathlib.Path(source).name)
        original(source, target)

    monkeypatch.setattr(os, "replace", spy)
    TabularQ(frozen_lake()).save(tmp_path / "model.zip")
    assert len(seen) == 1
    assert re.fullmatch(rf"\.model\.zip\.{os.getpid()}\.{_HOST}[0-9a-f]{{8}}\.tmp", seen[0]), seen[0]


@pytest.mark.skipif(sys.platform == "win32", reason="stale temporaries are kept on Windows")
def test_the_next_save_removes_only_the_stale_temporaries_of_its_target(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        other_host = "0" * 8 if _HOST != "0" * 8 else "1" * 8
        names = {
            "stale": f".model.zip.{_dead_pid()}.{_HOST}0123abcd.tmp",
            "live writer": f".model.zip.{sleeper.pid}.{_HOST}0123abcd.tmp",
            "this process": f".model.zip.{os.getpid()}.{_HOST}0123abcd.tmp",
            "another host": f".model.zip.{_dead_pid()}.{other_host}0123abcd.tmp",
            "another target": f".other.zip.{_dead_pid()}.{_HOST}0123abcd.tmp",
            "older name": ".model.zip.0123456789abcdef.tmp",
            "not ours": f".model.zip.{_dead_pid()}.notatoken.tmp",
        }
        for name in names.values():
            (tmp_path / name).write_bytes(b"partial")
        TabularQ(frozen_lake()).save(tmp_path / "model.zip")
        left = {path.name for path in tmp_path.iterdir()}
    finally:
        sleeper.kill()
        sleeper.wait()
    assert left == {"model.zip"} | set(names.values()) - {names["stale"]}
    assert remove_stale_temporaries(tmp_path / "other.zip") == [tmp_path / names["another target"]]


SLOW_SAVE = textwrap.dedent(
    """
    import sys, time, zipfile
    from tabular_sb3 import TabularQ
    from conftest import frozen_lake

    original = zipfile.ZipFile.writestr

    def slow(self, name, data, *args, **kwargs):
        original(self, name, data, *args, **kwargs)
        if name == "q_table.npy":
            print("writing", flush=True)
            time.sleep(60)

    zipfile.ZipFile.writestr = slow
    TabularQ(frozen_lake(), q_init=(-1.0, 1.0), seed=1).save(sys.argv[1])
    print("saved", flush=True)
    """
)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigterm_during_a_save_removes_the_temporary_and_keeps_the_previous_file(tmp_path):
    target = tmp_path / "model.zip"
    TabularQ(frozen_lake(), seed=0).save(target)
    before = target.read_bytes()
    environment = {**os.environ, "PYTHONPATH": str(REPOSITORY / "tests")}
    child = subprocess.Popen(
        [sys.executable, "-c", SLOW_SAVE, str(target)], stdout=subprocess.PIPE, text=True, env=environment
    )
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "writing"
        assert any(path.name.endswith(".tmp") for path in tmp_path.iterdir())
        child.send_signal(signal.SIGTERM)
        returncode = child.wait(timeout=120)
    finally:
        child.kill()
        child.wait()
    assert returncode == -signal.SIGTERM  # it still dies of the signal, as the default action does
    assert sorted(path.name for path in tmp_path.iterdir()) == ["model.zip"]
    assert target.read_bytes() == before


# ------------------------------------------------------------------------------ python -O
@pytest.mark.skipif(bool(os.environ.get(UNDER_O)), reason="already running under python -O")
def test_this_file_passes_under_python_O():
    run_under_python_O(__file__)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"learning_rate": 1.5}, r"learning_rate must lie in \[0, 1\], got 1.5"),
        ({"learning_rate": 1e9}, r"learning_rate must lie in \[0, 1\]"),
        ({"learning_rate": -0.1}, r"learning_rate must lie in \[0, 1\]"),
        ({"gamma": 10**400}, "gamma"),
        ({"exploration_fraction": 10**400}, "exploration_fraction"),
    ],
)
def test_the_constructor_refuses_step_sizes_above_1_and_huge_numbers(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TabularQ(frozen_lake(), **kwargs)


@pytest.mark.parametrize("learning_rate", [0.0, 1.0, LinearSchedule(0.5, 0.0, 1.0)])
def test_the_constructor_takes_step_sizes_from_0_to_1(learning_rate, tmp_path):
    model = TabularQ(frozen_lake(), learning_rate=learning_rate, seed=0).learn(200)
    model.save(tmp_path / "model")
    assert TabularQ.load(tmp_path / "model").num_timesteps == 200


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"callback": 123}, TypeError, "callback must be a BaseCallback"),
        ({"callback": [None, "x"]}, TypeError, "callback must be a BaseCallback"),
        ({"tb_log_name": 5}, TypeError, "tb_log_name must be a str"),
        ({"reset_num_timesteps": "no"}, TypeError, "reset_num_timesteps must be a bool"),
        ({"progress_bar": 1}, TypeError, "progress_bar must be a bool"),
        ({"log_interval": 0}, ValueError, "log_interval must be >= 1"),
    ],
)
def test_a_refused_learn_changes_nothing(kwargs, error, message, tmp_path):
    model = TabularQ(frozen_lake(), seed=0).learn(3_000)
    model.save(tmp_path / "before")
    before = (model.num_timesteps, model.exploration_rate, model._episode_num, model._rng.bit_generator.state)
    with pytest.raises(error, match=message):
        model.learn(100, **kwargs)
    assert (
        model.num_timesteps,
        model.exploration_rate,
        model._episode_num,
        model._rng.bit_generator.state,
    ) == (before)
    np.testing.assert_array_equal(model.q_table, TabularQ.load(tmp_path / "before").q_table)


@pytest.mark.parametrize("shape", [(3,), (1, 5), (2, 3, 4), ()])
def test_float_observations_of_neither_the_raw_shape_nor_a_batch_of_it_are_refused(shape):
    model = TabularQ("CartPole-v1", seed=0)
    with pytest.raises(ValueError, match=r"raw one of the env .* of shape \(4,\) or \(batch, 4\)"):
        model.predict(np.zeros(shape))


def test_integer_observations_are_encoded_rows_and_raw_floats_are_encoded():
    model = TabularQ("CartPole-v1", seed=0)
    rows, _ = model.predict([0, 0, 0, 0], deterministic=True)
    assert rows.shape == (4,)  # four encoded observations, as the docstring says
    raw, _ = model.predict(np.zeros(4), deterministic=True)
    assert raw.shape == ()


def test_the_policy_predicts_on_tensors_as_sb3_policies_do():
    import torch

    policy = TabularPolicy(gym.spaces.Discrete(3), gym.spaces.Discrete(2))
    policy.q_table[2] = [0.0, 1.0]
    actions = policy._predict(torch.tensor([1, 2]))
    assert isinstance(actions, torch.Tensor)
    assert actions.tolist() == [0, 1]


# Item 16: an exception out of a callback leaves the model as a callback returning False would
# (here, so that it runs under python -O too).
@pytest.mark.parametrize(
    ("make_model", "total"),
    [
        (lambda: model_for("Taxi-v4", trace_lambda=0.5, **DECAYING), 3_000),
        (lambda: TabularQ(make_vec_env("FrozenLake-v1", n_envs=3, seed=0), seed=0, trace_lambda=0.5), 3_000),
        (lambda: TabularQ("MountainCar-v0", seed=0), 3_000),
    ],
    ids=["one env", "three envs", "tile coding"],
)
@pytest.mark.parametrize("at", [1, 777])
def test_an_exception_in_a_callback_leaves_the_model_as_a_stop_does(make_model, total, at):
    raised, stopped = make_model(), make_model()
    with pytest.raises(KeyboardInterrupt):
        raised.learn(total, callback=StopOrRaise(at, raise_=True))
    stopped.learn(total, callback=StopOrRaise(at, raise_=False))
    np.testing.assert_array_equal(raised._last_obs, current_obs(raised.get_env()))
    assert_same_state(raised, stopped)
    np.testing.assert_array_equal(raised._traces, stopped._traces)
    raised.learn(1_000, reset_num_timesteps=False)
    stopped.learn(1_000, reset_num_timesteps=False)
    assert_same_state(raised, stopped)
