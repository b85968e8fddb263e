"""Nothing the package writes goes through a planted link (issue 38, item 2).

A cloned repository may ship links where the package writes: ``runs/compare/ENV_ID/results.csv ->
~/.bashrc``, or ``runs/compare/ENV_ID -> ~``. The atomic writer replaces a link at a file's place
(the link's target is left as it was); a file that is appended to, and any folder below the output
folder, is refused if it is a link, naming it. Each test plants links that point outside
``tmp_path / "repo"`` and checks that their targets are untouched.
"""

from __future__ import annotations

import csv
import errno
import os
import pathlib
import sys

import numpy as np
import pytest

from tabular_sb3 import TabularQ
from tabular_sb3.common.eval_callback import PeriodicEvalCallback
from tabular_sb3.common.files import open_for_writing, real_folder, write_atomically

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="symbolic links need privileges on Windows")

SECRET = b"the user's own file\n"


@pytest.fixture
def outside(tmp_path: pathlib.Path) -> pathlib.Path:
    """A folder outside the output folder, with a file the links point to."""
    folder = tmp_path / "outside"
    folder.mkdir()
    (folder / "precious").write_bytes(SECRET)
    return folder


def untouched(outside: pathlib.Path) -> bool:
    """Whether the outside folder holds exactly what the fixture put there."""
    return [path.name for path in outside.iterdir()] == ["precious"] and (
        outside / "precious"
    ).read_bytes() == SECRET


# ------------------------------------------------------------------------------ the writers
@pytest.mark.parametrize("target", ["file", "folder", "missing"])
def test_the_atomic_writer_replaces_a_link_and_leaves_its_target(target, tmp_path, outside):
    pointed = {"file": outside / "precious", "folder": outside, "missing": outside / "nothing"}[target]
    link = tmp_path / "results.csv"
    link.symlink_to(pointed)
    write_atomically(link, lambda file: file.write(b"new"))
    assert not link.is_symlink()
    assert link.read_bytes() == b"new"
    assert untouched(outside)


def test_a_file_opened_for_writing_replaces_a_link_and_leaves_its_target(tmp_path, outside):
    link = tmp_path / "run.log"
    link.symlink_to(outside / "precious")
    with open_for_writing(link) as file:
        file.write(b"log")
    assert not link.is_symlink()
    assert link.read_bytes() == b"log"
    assert untouched(outside)


def test_a_file_opened_for_writing_truncates_a_regular_file(tmp_path):
    path = tmp_path / "run.log"
    path.write_bytes(b"an earlier attempt's log")
    with open_for_writing(path) as file:
        file.write(b"new")
    assert path.read_bytes() == b"new"


def test_a_file_opened_for_appending_keeps_its_content(tmp_path):
    path = tmp_path / "journal.log"
    path.write_bytes(b"one\n")
    with open_for_writing(path, append=True) as file:
        file.write(b"two\n")
    assert path.read_bytes() == b"one\ntwo\n"


def _fifo(path: pathlib.Path, outside: pathlib.Path) -> None:
    os.mkfifo(path)


APPEND_REFUSED = {
    "a link to a file": (lambda path, outside: path.symlink_to(outside / "precious"), "symbolic link"),
    "a link to nothing": (lambda path, outside: path.symlink_to(outside / "new"), "symbolic link"),
    "a FIFO": (_fifo, "FIFO"),
    "a link to /dev/null": (lambda path, outside: path.symlink_to("/dev/null"), "symbolic link"),
}


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="POSIX only")
@pytest.mark.parametrize("kind", list(APPEND_REFUSED))
def test_a_file_opened_for_appending_refuses_a_link_or_a_special_file_naming_it(kind, tmp_path, outside):
    plant, message = APPEND_REFUSED[kind]
    path = tmp_path / "journal.log"
    plant(path, outside)
    with pytest.raises(ValueError, match=message) as info:
        open_for_writing(path, append=True)  # a FIFO would block here
    assert str(path) in str(info.value)
    assert untouched(outside)


def test_a_file_opened_for_writing_refuses_a_folder_naming_it(tmp_path):
    (tmp_path / "run.log").mkdir()
    with pytest.raises(IsADirectoryError, match=r"run\.log"):
        open_for_writing(tmp_path / "run.log")


# ------------------------------------------------------------------------------ the folders
def test_real_folder_creates_the_missing_folders(tmp_path):
    folder = real_folder(tmp_path / "out" / "runs" / "a", root=tmp_path / "out")
    assert folder.is_dir()


@pytest.mark.parametrize("linked", ["out", "out/runs", "out/runs/a"])
def test_real_folder_refuses_a_linked_folder_below_the_root_naming_it(linked, tmp_path, outside):
    tmp_path.joinpath(linked).parent.mkdir(parents=True, exist_ok=True)
    tmp_path.joinpath(linked).symlink_to(outside, target_is_directory=True)
    with pytest.raises(ValueError, match="is a symbolic link") as info:
        real_folder(tmp_path / "out" / "runs" / "a", root=tmp_path / "out")
    assert str(tmp_path / linked) in str(info.value)
    assert str(outside) in str(info.value)  # where it points
    assert untouched(outside)


def test_real_folder_refuses_a_file_in_the_way(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "runs").write_text("a file")
    with pytest.raises(ValueError, match=r"runs is a file, not a folder"):
        real_folder(tmp_path / "out" / "runs" / "a", root=tmp_path / "out")


def test_the_folders_above_an_absolute_root_may_be_links(tmp_path, outside):
    # The user chose the path: /tmp may be a link (macOS), or a home folder on another disk.
    (tmp_path / "home").symlink_to(outside, target_is_directory=True)
    folder = real_folder(tmp_path / "home" / "out" / "runs", root=tmp_path / "home" / "out")
    assert folder.is_dir()
    assert (outside / "out" / "runs").is_dir()


def test_every_folder_of_a_relative_root_must_be_real(tmp_path, outside, monkeypatch):
    # runs/compare/ENV_ID, relative to a cloned repository: its folders are the repository's.
    monkeypatch.chdir(tmp_path)
    pathlib.Path("runs").symlink_to(outside, target_is_directory=True)
    with pytest.raises(ValueError, match=r"runs is a symbolic link"):
        real_folder(pathlib.Path("runs", "compare", "Taxi-v4"))
    assert untouched(outside)


def test_real_folder_can_check_without_creating(tmp_path):
    assert real_folder(tmp_path / "out" / "runs", root=tmp_path / "out", create=False) == (
        tmp_path / "out" / "runs"
    )
    assert not (tmp_path / "out").exists()


def test_the_atomic_writer_names_a_folder_in_the_way(tmp_path):
    (tmp_path / "results.csv").mkdir()
    with pytest.raises(IsADirectoryError) as info:
        write_atomically(tmp_path / "results.csv", lambda file: file.write(b"x"))
    assert info.value.errno == errno.EISDIR


# ---------------------------------------------------------------------------- the callbacks
def test_the_evaluation_callback_replaces_links_at_its_files(tmp_path, outside):
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("evaluations.csv", "evaluations.npz"):
        (logs / name).symlink_to(outside / "precious")
    evaluation = PeriodicEvalCallback(
        "FrozenLake-v1", eval_freq=100, n_eval_episodes=2, log_path=str(logs), verbose=0
    )
    TabularQ("FrozenLake-v1", seed=0).learn(300, callback=evaluation)
    assert untouched(outside)
    assert not any(path.is_symlink() for path in logs.iterdir())
    with open(logs / "evaluations.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [int(row["timestep"]) for row in rows] == [100, 200, 300]
    with np.load(logs / "evaluations.npz") as stored:
        assert stored["timesteps"].tolist() == [100, 200, 300]
        assert stored["results"].shape == (3, 2)


# ------------------------------------------------------------------------------------ compare
# One tiny run: FrozenLake has P, so its result also holds the optimality figures.
COMPARE_ARGS = ["--algos", "tabular_q", "--seeds", "1", "--timesteps", "200", "--eval-freq", "100"]
COMPARE_ARGS += ["--n-eval-episodes", "2", "--final-eval-episodes", "2", "--jobs", "1"]


def compare_specs(out: pathlib.Path) -> list:
    from tabular_sb3.compare.config import CompareConfig

    config = CompareConfig.create(
        "FrozenLake-v1",
        algos=("tabular_q",),
        seeds=1,
        timesteps={"*": 200},
        eval_freq=100,
        n_eval_episodes=2,
        final_eval_episodes=2,
        out=out,
        jobs=1,
    )
    return config.run_specs()


def run_compare_cli(out: pathlib.Path) -> int:
    from tabular_sb3.cli import main

    return main(["compare", "FrozenLake-v1", *COMPARE_ARGS, "--out", str(out)])


def test_compare_replaces_links_at_every_file_it_writes(tmp_path, outside):
    out = tmp_path / "repo" / "runs" / "compare" / "FrozenLake-v1"
    (spec,) = compare_specs(out)
    spec.run_dir.mkdir(parents=True)
    names = ["results.csv", "summary.json", "summary.md"]
    names += ["learning_curve_timesteps.png", "learning_curve_wall_clock.png"]
    planted = [out / name for name in names]
    planted += [spec.run_dir / name for name in ("run.log", "evaluations.csv", "evaluations.npz")]
    planted += [spec.run_dir / "traceback.txt"]
    for path in planted:
        path.symlink_to(outside / "precious")
    assert run_compare_cli(out) == 0
    assert untouched(outside)
    assert [path for path in planted[:-1] if path.is_symlink() or not path.is_file()] == []
    assert not os.path.lexists(planted[-1])  # a finished run has no traceback


@pytest.mark.parametrize("linked", ["runs", "tb", "run_dir", "tensorboard_dir"])
def test_compare_refuses_linked_folders_before_any_run(linked, tmp_path, outside, capsys):
    out = tmp_path / "repo" / "runs" / "compare" / "FrozenLake-v1"
    (spec,) = compare_specs(out)
    folder = {"runs": out / "runs", "tb": out / "tb"}.get(linked) or getattr(spec, linked)
    folder.parent.mkdir(parents=True, exist_ok=True)
    folder.symlink_to(outside, target_is_directory=True)
    assert run_compare_cli(out) == 2
    err = capsys.readouterr().err
    assert f"{folder} is a symbolic link (to {outside})" in err
    assert untouched(outside)
    assert not (out / "summary.md").exists()  # refused before any work


def test_compare_refuses_a_linked_output_folder_of_a_cloned_repository(tmp_path, outside, monkeypatch):
    # The default --out, runs/compare/ENV_ID, lies in the working folder: a clone may ship it as a link.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").symlink_to(outside, target_is_directory=True)
    from tabular_sb3.cli import main

    assert main(["compare", "FrozenLake-v1", *COMPARE_ARGS]) == 2
    assert untouched(outside)


# --------------------------------------------------------------------------------------- tune
TUNE_ARGS = ["--n-trials", "1", "-n", "200", "--eval-freq", "100", "--n-eval-episodes", "2", "--seed", "0"]


def run_tune_cli(*args: str) -> int:
    from tabular_sb3.cli import main

    return main(["tune", "FrozenLake-v1", *TUNE_ARGS, *args])


def test_tune_refuses_a_linked_journal_and_replaces_a_linked_report(tmp_path, outside, capsys):
    out = tmp_path / "repo" / "runs" / "tune" / "FrozenLake-v1"
    out.mkdir(parents=True)
    journal = out / "journal.log"
    journal.symlink_to(outside / "precious")
    # Optuna appends to its journal: a link there would be written through, so it is refused.
    assert run_tune_cli("--out", str(out)) == 2
    assert (
        f"--storage journal '{journal}' is a symbolic link (to {outside / 'precious'})"
        in capsys.readouterr().err
    )
    assert untouched(outside)
    journal.unlink()
    report = out / "tabular_q-FrozenLake-v1.best.json"
    report.symlink_to(outside / "precious")
    assert run_tune_cli("--out", str(out)) == 0
    assert untouched(outside)
    assert not report.is_symlink()
    assert report.read_text().startswith("{")


def test_tune_refuses_a_linked_output_folder_of_a_cloned_repository(tmp_path, outside, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").symlink_to(outside, target_is_directory=True)
    assert run_tune_cli() == 2
    assert f"runs is a symbolic link (to {outside})" in capsys.readouterr().err
    assert untouched(outside)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs are POSIX")
def test_tune_refuses_a_fifo_journal_rather_than_hang(tmp_path, capsys):
    os.mkfifo(tmp_path / "journal.log")
    assert run_tune_cli("--out", str(tmp_path)) == 2
    assert "is a FIFO, a device or a socket, not a regular file" in capsys.readouterr().err


# -------------------------------------------------------------------------------------- bench
def test_bench_replaces_a_link_at_its_json(tmp_path, outside):
    from tabular_sb3.bench import run_bench

    link = tmp_path / "bench.json"
    link.symlink_to(outside / "precious")
    run_bench(("Taxi-v4",), steps=300, repeats=1, json_path=str(link), vector_envs=())
    assert untouched(outside)
    assert not link.is_symlink()
    assert link.read_text().startswith("{")
