"""Saving to a path is atomic: a save that fails leaves the previous file as it was, and no litter."""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from conftest import frozen_lake

from tabular_sb3 import TabularPolicy, TabularQ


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
