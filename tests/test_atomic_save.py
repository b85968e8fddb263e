"""Saving to a path is atomic: a save that fails leaves the previous file as it was, and no litter."""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from conftest import frozen_lake

from tabular_sb3 import TabularPolicy, TabularQ
from tabular_sb3.common.files import _HOST


class Halfway(Exception):
    """Raised on purpose in the middle of a save."""


def fail_on_call(original: Callable[..., Any], failing_call: int, error: BaseException) -> Callable[..., Any]:
    calls = []

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        calls.append(None)
        if len(calls) == failing_call:
            raise error
        return original(*args, **kwargs)

    return wrapper


SAVERS: dict[str, tuple[Callable[[TabularQ, Any], None], Callable[[Any], Any]]] = {
    "model": (lambda model, path: model.save(path), TabularQ.load),
    "policy": (lambda model, path: model.policy.save(path), TabularPolicy.load),
}


@pytest.mark.parametrize("saved", list(SAVERS))
@pytest.mark.parametrize(
    ("target", "failing_call", "error"),
    [
        ((zipfile.ZipFile, "writestr"), 2, Halfway("disk full")),  # after the 'data' member
        ((zipfile.ZipFile, "writestr"), 4, KeyboardInterrupt()),
        ((np, "save"), 2, Halfway("disk full")),  # while the arrays are being encoded
        ((os, "fsync"), 1, OSError("I/O error")),  # the whole file written, not yet on disk
        ((os, "replace"), 1, OSError("rename failed")),
    ],
    ids=["writestr raises", "interrupted", "numpy.save raises", "fsync fails", "rename fails"],
)
def test_a_failed_save_keeps_the_previous_file_and_leaves_no_temporary(
    saved, target, failing_call, error, tmp_path, monkeypatch
):
    save, load = SAVERS[saved]
    first = TabularQ(frozen_lake(), q_init=(-1.0, 1.0), seed=0)
    save(first, tmp_path / "model.zip")
    before = (tmp_path / "model.zip").read_bytes()

    second = TabularQ(frozen_lake(), q_init=(-1.0, 1.0), seed=1)
    owner, name = target
    monkeypatch.setattr(owner, name, fail_on_call(getattr(owner, name), failing_call, error))
    with pytest.raises(type(error)):
        save(second, tmp_path / "model.zip")
    monkeypatch.undo()

    assert sorted(path.name for path in tmp_path.iterdir()) == ["model.zip"]
    assert (tmp_path / "model.zip").read_bytes() == before
    np.testing.assert_array_equal(load(tmp_path / "model.zip").q_table, first.q_table)


def test_a_save_replaces_the_previous_file(tmp_path):
    TabularQ(frozen_lake(), seed=0).save(tmp_path / "model.zip")
    second = TabularQ(frozen_lake(), q_init=(-1.0, 1.0), seed=1)
    second.save(tmp_path / "model.zip")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["model.zip"]
    np.testing.assert_array_equal(TabularQ.load(tmp_path / "model.zip").q_table, second.q_table)


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_a_saved_file_gets_the_usual_permissions(umask, tmp_path):
    # As for a file written with open(): 0o666 less the umask, not the temporary file's 0o600.
    previous = os.umask(umask)
    try:
        TabularQ(frozen_lake()).save(tmp_path / "model.zip")
    finally:
        os.umask(previous)
    assert (tmp_path / "model.zip").stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("length", [200, 240, 251])
def test_a_model_saves_under_any_legal_file_name(length, tmp_path):
    # The temporary name adds about 30 bytes to the target's: cut, it still fits 255 bytes.
    target = tmp_path / ("m" * (length - len(".zip")) + ".zip")
    TabularQ(frozen_lake(), seed=0).save(target)
    assert sorted(path.name for path in tmp_path.iterdir()) == [target.name]
    np.testing.assert_array_equal(TabularQ.load(target).q_table, TabularQ(frozen_lake(), seed=0).q_table)


@pytest.mark.skipif(sys.platform == "win32", reason="stale temporaries are kept on Windows")
def test_a_long_names_temporaries_keep_the_writers_token_and_are_cleaned_up(tmp_path, monkeypatch):
    # Two long names that start alike: a killed writer's temporary of one is removed by the next
    # save of that one only.
    first, second = (tmp_path / ("m" * 236 + suffix) for suffix in (".zip", "x.zip"))
    seen = []
    original = os.replace

    def spy(source: Any, target: Any) -> None:
        seen.append(pathlib.Path(source).name)
        original(source, target)

    monkeypatch.setattr(os, "replace", spy)
    TabularQ(frozen_lake()).save(first)
    monkeypatch.undo()
    (name,) = seen
    assert len(name.encode()) <= 255
    assert re.fullmatch(rf"\.m+~[0-9a-f]{{8}}\.{os.getpid()}\.{_HOST}[0-9a-f]{{8}}\.tmp", name), name
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / name.replace(f".{os.getpid()}.", f".{dead.pid}.")
    stale.write_bytes(b"partial")
    TabularQ(frozen_lake()).save(second)
    assert stale.exists()  # another target's
    TabularQ(frozen_lake()).save(first)
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted([first.name, second.name])
