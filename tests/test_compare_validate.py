"""A stored result.json is checked before it is reused: each kind of damage is named."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest

from tabular_sb3.compare.config import CompareConfig
from tabular_sb3.compare.results import RESULT_FORMAT, read_result, write_result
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


def test_a_sound_result_has_no_problem():
    assert result_problem(sound(), KEY, RESULT_FORMAT) is None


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
    ],
)
def test_each_kind_of_damage_is_named(result, message):
    assert message in result_problem(result, KEY, RESULT_FORMAT)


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
    assert problem is None if message is None else message in problem


def test_read_result_returns_a_sound_result(tmp_path):
    config = CompareConfig.create("CartPole-v1", algos=("tabular_q",), seeds=1, out=tmp_path, jobs=1)
    (spec,) = config.run_specs()
    spec.run_dir.mkdir(parents=True)
    stored = {**sound(), "key": spec.key}
    write_result(spec.run_dir, stored)
    assert read_result(spec) == (stored, None)
