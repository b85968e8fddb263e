"""``tabular-sb3 grade`` and :func:`tabular_sb3.grade.grade`: the grades against an independent
optimum, the refusals of hostile files (nothing in them run), determinism, the outputs, the command."""

from __future__ import annotations

import base64
import csv
import io
import json
import os
import pathlib
import pickle
import zipfile

import gymnasium as gym
import numpy as np
import pytest

from tabular_sb3 import DoubleQ, TabularQ
from tabular_sb3.cli import main
from tabular_sb3.common.optimum import value_iteration
from tabular_sb3.grade import GRADE_COLUMNS, GradingTarget, grade
from tabular_sb3.grade.scoring import _stepped_episodes, exact_value_gap
from tabular_sb3.grade.walker import TransitionWalker

GAMMA = 0.99  # the toy-text presets' discount


def reference_q_star(env_id: str, sweeps: int = 2000) -> np.ndarray:
    """Q* by plain loops over ``P``, independent of the package."""
    table = gym.make(env_id).unwrapped.P  # type: ignore[attr-defined]
    q = np.zeros((len(table), len(table[0])))
    for _ in range(sweeps):
        v = q.max(axis=1)
        q = np.array(
            [
                [sum(p * (r + (0.0 if done else GAMMA * v[s2])) for p, s2, r, done in row[a]) for a in row]
                for row in table.values()
            ]
        )
    return q


def reference_start_value(env_id: str, actions: np.ndarray) -> float:
    """The policy's exact value at the start, by a linear solve built with plain loops over ``P``."""
    env = gym.make(env_id).unwrapped
    n = len(env.P)  # type: ignore[attr-defined]
    matrix, reward = np.eye(n), np.zeros(n)
    for s in range(n):
        for p, s2, r, done in env.P[s][int(actions[s])]:  # type: ignore[attr-defined]
            reward[s] += p * r
            if not done:
                matrix[s, s2] -= GAMMA * p
    values = np.linalg.solve(matrix, reward)
    return float(np.asarray(env.initial_state_distrib) @ values)  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def frozen_q_star() -> np.ndarray:
    return reference_q_star("FrozenLake-v1")


def _rows(folder: pathlib.Path) -> list[dict[str, str]]:
    with open(folder / "grades.csv", newline="", encoding="utf-8") as file:
        return list(csv.DictReader(file))


# ----------------------------------------------------------------------------- grades
@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "CliffWalking-v1"])
def test_value_gaps_match_an_independent_policy_evaluation(tmp_path, env_id):
    q_star = reference_q_star(env_id, sweeps=400 if env_id == "CliffWalking-v1" else 2000)
    rng = np.random.default_rng(3)
    tables = {
        "optimal": q_star,
        "noisy": q_star + rng.normal(0, 0.05, q_star.shape),
        "down": np.eye(4)[[1] * len(q_star)],
    }
    for name, table in tables.items():
        np.save(tmp_path / f"{name}.npy", table.astype(np.float64))
    records = grade([tmp_path], env_id, episodes=3, pictures=False)
    v_star = reference_start_value(env_id, q_star.argmax(axis=1))
    for record in records:
        actions = tables[pathlib.Path(record.submission).stem].argmax(axis=1)
        expected = v_star - reference_start_value(env_id, actions)
        assert record.status == "graded", record.reason
        assert record.value_gap == pytest.approx(expected, abs=1e-6)
    assert {r.submission.split("/")[-1]: r.optimal_action_rate for r in records}["optimal.npy"] == 1.0


def test_the_optimal_table_grades_above_a_trained_one_above_random(tmp_path, frozen_q_star):
    trained = TabularQ("FrozenLake-v1", seed=0)
    trained.learn(3000)
    trained.save(tmp_path / "b_trained.zip")
    np.save(tmp_path / "a_optimal.npy", frozen_q_star)
    np.save(tmp_path / "c_random.npy", np.random.default_rng(0).uniform(-1, 1, (16, 4)))
    records = grade([tmp_path], "FrozenLake-v1", episodes=50, seed=7, pictures=False)
    assert [r.status for r in records] == ["graded"] * 3
    gaps = [r.value_gap for r in records]
    assert gaps[0] == pytest.approx(0.0, abs=1e-9)
    assert gaps[0] < gaps[1] < gaps[2]
    assert records[1].source == "tabular_q"
    assert records[0].source == "table"
    assert records[0].success_rate is not None
    assert records[0].success_rate > records[2].success_rate


@pytest.mark.parametrize("algorithm", [TabularQ, DoubleQ])
def test_a_model_file_of_any_algorithm_is_graded_as_its_table(tmp_path, algorithm):
    model = algorithm("CliffWalking-v1", seed=1)
    model.save(tmp_path / "model.zip")
    np.save(tmp_path / "table.npy", np.asarray(model.q_table, dtype=np.float64))
    from_file, from_table = grade(
        [tmp_path / "model.zip", tmp_path / "table.npy"], "CliffWalking-v1", episodes=2
    )
    assert from_file.graded
    assert from_table.graded
    assert (from_file.value_gap, from_file.mean_return) == (from_table.value_gap, from_table.mean_return)


def test_two_runs_give_the_same_grades(tmp_path, frozen_q_star):
    (tmp_path / "in").mkdir()
    np.save(tmp_path / "in" / "noisy.npy", frozen_q_star + np.random.default_rng(2).normal(0, 0.1, (16, 4)))
    np.save(tmp_path / "in" / "random.npy", np.random.default_rng(1).uniform(0, 1, (16, 4)))
    for out in ("one", "two"):
        grade([tmp_path / "in"], "FrozenLake-v1", out=tmp_path / out, episodes=20, seed=5, pictures=False)
    assert (tmp_path / "one" / "grades.csv").read_bytes() == (tmp_path / "two" / "grades.csv").read_bytes()
    assert (tmp_path / "one" / "report.md").read_text() == (tmp_path / "two" / "report.md").read_text()


def test_the_lab_preset_grades_the_course_labs_mountain_car_table(tmp_path):
    # The course lab's table: Q ~ U(-1, 1) of shape (19, 15, 3), the rounding grid plus the actions.
    np.save(tmp_path / "lab.npy", np.random.default_rng(0).uniform(-1, 1, (19, 15, 3)))
    np.save(tmp_path / "flat.npy", np.random.default_rng(0).uniform(-1, 1, (19 * 15, 3)))
    np.save(tmp_path / "wrong.npy", np.zeros((15, 19, 3)))
    records = grade([tmp_path], "MountainCar-v0", preset="lab", episodes=2)
    by_name = {pathlib.Path(r.submission).name: r for r in records}
    assert by_name["lab.npy"].graded
    assert by_name["flat.npy"].graded
    assert by_name["lab.npy"].mean_return == by_name["flat.npy"].mean_return
    assert by_name["lab.npy"].value_gap is None
    assert by_name["lab.npy"].success_rate is not None
    assert "shape (15, 19, 3)" in by_name["wrong.npy"].reason


# ----------------------------------------------------------------------------- hostile files
class Payload:
    """Unpickling this creates the marker file: a refused file must never be unpickled."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def _npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def _sb3_zip(path: pathlib.Path, marker: pathlib.Path) -> None:
    payload = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": payload}}
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        archive.writestr("policy.pth", b"\x80\x02" + pickle.dumps(Payload(marker)))
        archive.writestr("_stable_baselines3_version", "2.4.0")


def _table_with(value: float) -> np.ndarray:
    table = np.zeros((16, 4))
    table[3, 1] = value
    return table


def _truncated(path: pathlib.Path, keep: float) -> None:
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * keep)])


def _nested(folder: pathlib.Path) -> None:
    folder.mkdir()
    np.save(folder / "table.npy", np.zeros((16, 4)))


# Each hostile file: its name and how to write it (given the path and the marker a payload creates).
MAKERS = {
    "object_npy": ("o.npy", lambda p, m: np.save(p, np.array([Payload(m)], dtype=object), allow_pickle=True)),
    "raw_pickle": ("p.npy", lambda p, m: p.write_bytes(pickle.dumps(Payload(m)))),
    "sb3_zip": ("sb3.zip", _sb3_zip),
    "nan": ("nan.npy", lambda p, m: np.save(p, _table_with(np.nan))),
    "inf": ("inf.npy", lambda p, m: np.save(p, _table_with(-np.inf))),
    "wrong_shape": ("s.npy", lambda p, m: np.save(p, np.zeros((4, 16)))),
    "int_dtype": ("i.npy", lambda p, m: np.save(p, np.zeros((16, 4), dtype=np.int64))),
    "other_env_table": ("8x8.npy", lambda p, m: np.save(p, np.zeros((64, 4)))),
    "other_env_model": ("cliff.zip", lambda p, m: TabularQ("CliffWalking-v1", seed=0).save(p)),
    "empty": ("e.npy", lambda p, m: p.write_bytes(b"")),
    "truncated_npy": ("t.npy", lambda p, m: (np.save(p, np.zeros((16, 4))), _truncated(p, 0.8))),
    "truncated_zip": ("t.zip", lambda p, m: (TabularQ("FrozenLake-v1", seed=0).save(p), _truncated(p, 0.5))),
    "huge_header": ("h.npy", lambda p, m: p.write_bytes(_npy_header((10**12, 4)) + b"\0" * 64)),
    "long_header": (
        "l.npy",
        lambda p, m: p.write_bytes(b"\x93NUMPY\x02\x00" + b"\xff\xff\xff\x7f" + b"{" * 9999),
    ),
    "fifo": ("f.npy", lambda p, m: os.mkfifo(p)),
    "text": ("notes.npy", lambda p, m: p.write_text("print('hello')\n")),
    "nested_folder": ("inner", lambda p, m: _nested(p)),
}


def _make(kind: str, folder: pathlib.Path, marker: pathlib.Path) -> pathlib.Path:
    if kind == "dev_zero":
        return pathlib.Path("/dev/zero")
    name, write = MAKERS[kind]
    write(folder / name, marker)
    # A folder inside the class's folder: the class's folder is the submission.
    return folder if kind == "nested_folder" else folder / name


HOSTILE = [
    ("object_npy", "object"),
    ("raw_pickle", "neither"),
    ("sb3_zip", "Stable-Baselines3"),
    ("nan", "NaN or infinite"),
    ("inf", "NaN or infinite"),
    ("wrong_shape", "shape (4, 16)"),
    ("int_dtype", "int64"),
    ("other_env_table", "shape (64, 4)"),
    ("other_env_model", "CliffWalking-v1"),
    ("empty", "empty"),
    ("truncated_npy", "declares shape"),
    ("truncated_zip", "zip"),
    ("huge_header", "declares shape"),
    ("long_header", "larger than the cap"),
    ("fifo", "FIFO"),
    ("dev_zero", "device"),
    ("text", "neither"),
    ("nested_folder", "folder"),
]


@pytest.mark.parametrize(("kind", "reason"), HOSTILE, ids=[kind for kind, _ in HOSTILE])
def test_a_hostile_or_broken_file_is_a_refused_row_and_nothing_in_it_runs(
    tmp_path, kind, reason, frozen_q_star
):
    if kind in ("fifo", "dev_zero") and not os.path.exists("/dev/zero"):
        pytest.skip("no FIFOs or /dev/zero here")
    folder, marker = tmp_path / "class", tmp_path / "ran.txt"
    folder.mkdir()
    hostile = _make(kind, folder, marker)
    np.save(tmp_path / "good.npy", frozen_q_star)
    records = grade([hostile, tmp_path / "good.npy"], "FrozenLake-v1", out=tmp_path / "out", episodes=2)
    bad = [r for r in records if not r.graded]
    assert len(bad) == 1, records
    assert reason.lower() in bad[0].reason.lower()
    assert records[-1].graded
    assert records[-1].value_gap == pytest.approx(0.0, abs=1e-9)
    assert not marker.exists()
    rows = _rows(tmp_path / "out")
    assert [row["status"] for row in rows] == [r.status for r in records]
    assert rows[0]["mean_return"] == ""
    assert rows[0]["reason"] == bad[0].reason


# ----------------------------------------------------------------------------- outputs
def test_the_outputs_hold_every_column_the_report_and_the_pictures(tmp_path, frozen_q_star):
    np.save(tmp_path / "optimal.npy", frozen_q_star)
    (tmp_path / "broken.npy").write_bytes(b"\x93NUMPY")
    records = grade([tmp_path], "FrozenLake-v1", out=tmp_path / "out", episodes=3)
    rows = _rows(tmp_path / "out")
    assert tuple(rows[0]) == GRADE_COLUMNS
    assert [row["status"] for row in rows] == ["refused", "graded"]
    assert float(rows[1]["optimal_action_rate"]) == 1.0
    assert float(rows[1]["value_gap"]) == records[1].value_gap
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Graded (1 of 2)" in report
    assert "## Refused (1)" in report
    picture = tmp_path / "out" / records[1].picture
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not records[0].picture


def test_a_file_name_that_looks_like_a_formula_is_text_in_the_csv(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save("=cmd.npy", np.zeros((16, 4)))
    grade(["=cmd.npy"], "FrozenLake-v1", out="out", episodes=1, pictures=False)
    assert _rows(tmp_path / "out")[0]["submission"] == "'=cmd.npy"


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"episodes": 0}, ValueError, "episodes"),
        ({"seed": -1}, ValueError, "seed"),
        ({"pictures": "yes"}, TypeError, "pictures"),
        ({"preset": "nope"}, ValueError, "nope"),
        ({"env_id": "NoSuchEnv-v0"}, ValueError, "NoSuchEnv"),
        ({"submissions": []}, ValueError, "no file"),
        ({"submissions": [3]}, TypeError, "paths"),
        ({"out": 3}, TypeError, "out must be a folder path"),
    ],
)
def test_bad_arguments_raise_and_write_nothing(tmp_path, kwargs, error, match):
    np.save(tmp_path / "table.npy", np.zeros((16, 4)))
    call = {"submissions": [tmp_path / "table.npy"], "env_id": "FrozenLake-v1", "out": tmp_path / "out"}
    call.update(kwargs)
    with pytest.raises(error, match=match):
        grade(call.pop("submissions"), call.pop("env_id"), **call)
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- the command
def test_an_out_below_a_file_is_refused_before_grading(tmp_path):
    np.save(tmp_path / "table.npy", np.zeros((16, 4)))
    with pytest.raises(ValueError, match="is a file, so"):
        grade([tmp_path / "table.npy"], "FrozenLake-v1", out=tmp_path / "table.npy" / "out")


def test_the_command_exits_0_with_refused_rows(tmp_path, capsys, frozen_q_star):
    np.save(tmp_path / "good.npy", frozen_q_star)
    (tmp_path / "bad.npy").write_bytes(b"")
    out = tmp_path / "out"
    code = main(
        [
            "grade",
            str(tmp_path / "good.npy"),
            str(tmp_path / "bad.npy"),
            "--env",
            "FrozenLake-v1",
            "--out",
            str(out),
            "--episodes",
            "4",
            "--seed",
            "2",
            "--no-pictures",
        ]
    )
    assert code == 0
    assert [row["status"] for row in _rows(out)] == ["graded", "refused"]
    assert "graded 1, refused 1" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["grade", "x.npy"], "--env"),
        (["grade", "--env", "FrozenLake-v1"], "SUBMISSION"),
        (["grade", "x.npy", "--env", "FrozenLake-v1", "--episodes", "0"], "episodes"),
        (["grade", "x.npy", "--env", "FrozenLake-v1", "--episodes", "many"], "episodes"),
        (["grade", "x.npy", "--env", "NoSuchEnv-v0"], "NoSuchEnv"),
    ],
)
def test_a_usage_error_exits_2_with_argparse_message(tmp_path, capsys, argv, match):
    with pytest.raises(SystemExit) as exited:
        main([*argv, "--out", str(tmp_path / "out")])
    assert exited.value.code == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_default_out_folder_is_grades_env_id(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save(tmp_path / "t.npy", np.zeros((16, 4)))
    assert main(["grade", "t.npy", "--env", "FrozenLake-v1", "--episodes", "1", "--no-pictures"]) == 0
    assert (tmp_path / "grades" / "FrozenLake-v1" / "grades.csv").is_file()


def test_a_csv_is_readable_as_numbers(tmp_path, frozen_q_star):
    np.save(tmp_path / "t.npy", frozen_q_star)
    grade([tmp_path / "t.npy"], "FrozenLake-v1", out=tmp_path / "out", episodes=3, pictures=False)
    row = _rows(tmp_path / "out")[0]
    numbers = {key: float(row[key]) for key in ("mean_return", "std_return", "success_rate", "value_gap")}
    assert all(np.isfinite(list(numbers.values())))
    header = io.StringIO((tmp_path / "out" / "grades.csv").read_text()).readline()
    assert header.startswith("submission,status,reason,")


# ----------------------------------------------------------------------------- fast paths
@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "FrozenLake8x8-v1", "CliffWalking-v1", "Taxi-v4"])
def test_the_walker_plays_the_same_episodes_as_env_step(env_id):
    target = GradingTarget.create(env_id)
    assert target.walker is not None
    table = np.random.default_rng(4).uniform(-1, 1, target.table_shape)
    model = target.load_table(table)
    walked = target.walker.play(target.episode_envs(1)[0], table.argmax(axis=1), 30, 11, cap=500)
    stepped = _stepped_episodes([target.make_env() for _ in range(30)], model, 11, cap=500)
    for ours, theirs in zip(walked, stepped, strict=True):
        np.testing.assert_array_equal(ours, theirs)
    target.close()


def test_an_env_whose_steps_are_not_ps_draws_has_no_walker():
    shaped = gym.wrappers.TransformReward(gym.make("FrozenLake-v1"), lambda reward: 2 * reward)
    assert TransitionWalker.of(shaped) is None
    assert TransitionWalker.of(gym.make("Taxi-v4", fickle_passenger=True)) is None


@pytest.mark.parametrize("env_id", ["Taxi-v4", "CliffWalking-v1", "FrozenLake-v1"])
def test_the_path_values_give_the_dense_solves_gap(env_id):
    optimum = value_iteration(gym.make(env_id), gamma=GAMMA)
    rng = np.random.default_rng(5)
    for _ in range(5):
        actions = rng.integers(0, optimum.q.shape[1], optimum.q.shape[0])
        assert exact_value_gap(optimum, actions) == pytest.approx(optimum.value_gap(actions), abs=1e-9)
