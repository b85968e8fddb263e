"""A stored result.json is checked before it is reused: each kind of damage is named."""

from __future__ import annotations

import copy
import json
import os
from typing import Any

import pytest

from tabular_sb3.common.optimality import OPTIMALITY_KEYS
from tabular_sb3.compare.config import CompareConfig
from tabular_sb3.compare.results import MAX_RESULT_BYTES, RESULT_FORMAT, read_result, write_result
from tabular_sb3.compare.validate import result_problem

KEY = "0123456789ab"


def sound() -> dict[str, Any]:
    record = {
        "timestep": 1000,
        "episode": 5,
        "train_time": 0.5,
        "wall_time": 0.7,
        "mean_reward": 20.0,
        "std_reward": 1.0,
        "mean_ep_length": 20.0,
        "std_ep_length": 1.0,
        "min_ep_length": 19,
        "max_ep_length": 21,
        "success_rate": None,
    }
    return {
        "format": RESULT_FORMAT,
        "key": KEY,
        "history": [record],
        "final": {"mean_reward": 20.0, "std_reward": 1.0, "success_rate": 0.5},
        "steps_per_second": 2000.0,
        "train_seconds": 0.5,
        "wall_seconds": 0.7,
        "timesteps": 1000,
        "started": "2026-01-01T00:00:00+00:00",
        "finished": "2026-01-01T00:00:01+00:00",
        "worker": {"load_average": 0.5},
        "tensorboard": [],
        "effective_hyperparameters": {},
    }


def damaged(path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    result = copy.deepcopy(sound())
    target = result
    for step in path[:-1]:
        target = target[step]
    target[path[-1]] = value
    return result


def without(path: tuple[Any, ...]) -> dict[str, Any]:
    result = damaged(path, None)
    target = result
    for step in path[:-1]:
        target = target[step]
    del target[path[-1]]
    return result


# The figures of a run on an env with P; inf and NaN are figures too (a greedy policy that loops).
OPTIMAL = {key: 0.5 for key in OPTIMALITY_KEYS}


@pytest.mark.parametrize("optimality", [None, OPTIMAL, {**OPTIMAL, "eval/value_gap": float("inf")}])
def test_a_sound_result_has_no_problem(optimality):
    assert result_problem({**sound(), "optimality": optimality}, KEY, RESULT_FORMAT) is None


@pytest.mark.parametrize(
    ("result", "message"),
    [
        ([1, 2], "it holds a list, not an object"),
        (damaged(("format",), 0), "format 0, where this version writes"),
        (damaged(("key",), "other"), "its key is 'other'"),
        (damaged(("history",), "abc"), "its history is not a list"),
        (damaged(("history", 0), "abc"), "history[0] is not an object"),
        (damaged(("history", 0, "mean_reward"), "x"), "history[0]'s mean_reward is 'x', not a finite number"),
        (damaged(("history", 0, "timestep"), True), "history[0]'s timestep is True"),
        (damaged(("history", 0, "train_time"), float("nan")), "history[0]'s train_time is nan"),
        (damaged(("final",), 3), "its final evaluation is not an object"),
        (damaged(("final", "mean_reward"), None), "final mean_reward is None"),
        (damaged(("final", "success_rate"), "most"), "final success_rate is 'most'"),
        (damaged(("steps_per_second",), "fast"), "steps_per_second is 'fast'"),
        (damaged(("timesteps",), 1.5), "timesteps is 1.5, not an integer"),
        (damaged(("worker",), []), "worker is []"),
        (damaged(("worker", "load_average"), "high"), "worker load_average is 'high'"),
        (damaged(("effective_hyperparameters",), None), "effective_hyperparameters is not an object"),
        (damaged(("tensorboard",), [1]), "tensorboard is [1], not a list of paths"),
        (damaged(("optimality",), "near"), "optimality is 'near', not an object or null"),
        (damaged(("optimality",), [1, 2]), "optimality is [1, 2], not an object or null"),
        (damaged(("optimality",), {"eval/q_error_max": 0.5}), "optimality eval/q_error_mean is None"),
        (damaged(("optimality",), {**OPTIMAL, "eval/value_gap": "0"}), "optimality eval/value_gap is '0'"),
        (damaged(("optimality",), {**OPTIMAL, "eval/value_gap": True}), "optimality eval/value_gap is True"),
        (without(("final", "success_rate")), "final success_rate is missing"),
    ],
)
def test_each_kind_of_damage_is_named(result, message):
    assert message in str(result_problem(result, KEY, RESULT_FORMAT))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, None),  # no file: nothing stored, nothing to say
        (b"{", "it is not JSON"),
        (b"\xff\xfe", "it cannot be read"),
        (json.dumps({"format": RESULT_FORMAT}).encode(), "its key is None"),
    ],
)
def test_read_result_says_why_a_file_cannot_be_used(tmp_path, content, message):
    config = CompareConfig.create("CartPole-v1", algos=("tabular_q",), seeds=1, out=tmp_path, jobs=1)
    (spec,) = config.run_specs()
    spec.run_dir.mkdir(parents=True)
    if content is not None:
        (spec.run_dir / "result.json").write_bytes(content)
    result, problem = read_result(spec)
    assert result is None
    assert problem is None if message is None else message in str(problem)


def test_read_result_returns_a_sound_result(tmp_path):
    config = CompareConfig.create("CartPole-v1", algos=("tabular_q",), seeds=1, out=tmp_path, jobs=1)
    (spec,) = config.run_specs()
    spec.run_dir.mkdir(parents=True)
    stored = {**sound(), "key": spec.key}
    write_result(spec.run_dir, stored)
    assert read_result(spec) == (stored, None)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs and /dev/zero are POSIX")
@pytest.mark.parametrize(
    ("plant", "message"),
    [
        (lambda path: os.mkfifo(path), "is a FIFO (named pipe), not a regular file"),
        (lambda path: path.symlink_to("/dev/zero"), "(a link to /dev/zero) is a character device"),
        (lambda path: path.mkdir(), "is a folder, not a file"),
        (lambda path: path.write_bytes(b" " * (MAX_RESULT_BYTES + 1)), "holds more than 16,777,216 bytes"),
    ],
    ids=["fifo", "dev-zero", "folder", "too-large"],
)
def test_read_result_never_blocks_nor_reads_unbounded(tmp_path, plant, message):
    config = CompareConfig.create("CartPole-v1", algos=("tabular_q",), seeds=1, out=tmp_path, jobs=1)
    (spec,) = config.run_specs()
    spec.run_dir.mkdir(parents=True)
    plant(spec.run_dir / "result.json")
    result, problem = read_result(spec)
    assert result is None
    assert str(problem).startswith("it cannot be read")
    assert message in str(problem)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs and /dev/zero are POSIX")
@pytest.mark.parametrize(
    ("plant", "code"),
    [
        (lambda path: os.mkfifo(path), 0),
        (lambda path: path.symlink_to("/dev/zero"), 0),
        (lambda path: path.mkdir(), 1),  # the run cannot store its result: reported, not run
    ],
    ids=["fifo", "dev-zero", "folder"],
)
def test_compare_finishes_with_its_report_when_a_result_cannot_be_read(tmp_path, plant, code, capsys):
    from tabular_sb3.cli import main

    args = ["--algos", "tabular_q", "--seeds", "1", "--timesteps", "200", "--eval-freq", "100"]
    args += ["--n-eval-episodes", "2", "--final-eval-episodes", "2", "--jobs", "1", "--out", str(tmp_path)]
    config = CompareConfig.create(
        "FrozenLake-v1", algos=("tabular_q",), seeds=1, timesteps={"*": 200}, eval_freq=100,
        n_eval_episodes=2, final_eval_episodes=2, out=tmp_path, jobs=1,
    )  # fmt: skip
    (spec,) = config.run_specs()
    spec.run_dir.mkdir(parents=True)
    plant(spec.run_dir / "result.json")
    assert main(["compare", "FrozenLake-v1", *args]) == code
    err = capsys.readouterr().err
    assert f"{spec.run_id}: its result.json is damaged (it cannot be read" in err
    assert (tmp_path / "summary.md").is_file()
    if code == 0:
        assert read_result(spec)[0] is not None  # run again, and stored in the link's place
    else:
        assert "result.json is a folder: remove it" in err
