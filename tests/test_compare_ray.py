"""tabular-sb3 compare --backend ray: the local backend's outputs, resuming, failures and crashes.

Every Ray instance here is local: 2 CPUs, no dashboard, on the loopback interface, shut down by
whoever started it (a command without --address, or the helper process of the ``cluster`` fixture,
which stands for a cluster that ``--address`` names). The workers import this checkout's
tabular_sb3 and ``compare_envs`` through PYTHONPATH, which they inherit from the process that
starts the instance, as a user's workers find the package installed in the same environment.
Needs the ray extra: these tests fail, not skip, without it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
from typing import Any

import pytest
import ray
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from test_compare import ALGOS, DQN_KEYS, EVAL_FREQ, TIMESTEPS, TINY, compare, read_csv, result_files

import tabular_sb3
from tabular_sb3.compare import CompareConfig, RayBackend
from tabular_sb3.compare.ray_backend import LOCAL_OBJECT_STORE_BYTES
from tabular_sb3.compare.results import load_result

RAY = ["--backend", "ray"]
# What may differ between two runs of one configuration: times, the machine's load, the command.
RUN_TIMING = {
    "started",
    "finished",
    "train_seconds",
    "wall_seconds",
    "eval_seconds",
    "steps_per_second",
    "figure_seconds",
    "worker",
}
RECORD_TIMING = {"train_time", "wall_time"}
SUMMARY_TIMING = {"created", "runs_started", "runs_finished", "runs_load_average", "command", "backend"}
ALGORITHM_TIMING = {
    "steps_per_second",
    "train_seconds",
    "wall_seconds",
    "train_seconds_to_threshold",
    "figure_seconds",
}
RATIO_TIMING = {"steps_per_second", "train_seconds_to_threshold"}


def without(data: dict[str, Any], keys: set[str]) -> dict[str, Any]:
    return {key: value for key, value in data.items() if key not in keys}


def comparable_result(result: dict[str, Any], out: pathlib.Path) -> dict[str, Any]:
    """A result.json without its timings, its paths relative to its output folder."""
    assert result["spec"]["out"] == str(out)
    assert result["worker"]["torch_threads"] == 1
    return {
        **without(result, RUN_TIMING),
        "spec": without(result["spec"], {"out"}),
        "history": [without(record, RECORD_TIMING) for record in result["history"]],
        "tensorboard": [pathlib.Path(path).relative_to(out).as_posix() for path in result["tensorboard"]],
    }


def comparable_summary(summary: dict[str, Any]) -> dict[str, Any]:
    return {
        **without(summary, SUMMARY_TIMING),
        "machine": without(summary["machine"], {"load_average"}),
        "algorithms": {
            algo: without(entry, ALGORITHM_TIMING) for algo, entry in summary["algorithms"].items()
        },
        "ratios": without(summary["ratios"], RATIO_TIMING),
    }


def stored_results(out: pathlib.Path) -> dict[str, dict[str, Any]]:
    return {path.parent.name: json.loads(path.read_text()) for path in (out / "runs").glob("*/result.json")}


def tensorboard_runs(out: pathlib.Path) -> dict[str, pathlib.Path]:
    return {path.name: path for path in sorted((out / "tb").iterdir())}


@pytest.fixture(scope="module")
def ray_env(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The environment every Ray process here inherits; yields the workers' temporary folder."""
    here = pathlib.Path(__file__).resolve().parent
    package_root = pathlib.Path(tabular_sb3.__file__).resolve().parent.parent
    scratch = tmp_path_factory.mktemp("workers")
    with pytest.MonkeyPatch.context() as patch:
        path = [str(package_root), str(here), *filter(None, [os.environ.get("PYTHONPATH")])]
        patch.setenv("PYTHONPATH", os.pathsep.join(path))
        # The runs' scratch folders go to TMPDIR, where the tests can see what is left of them; Ray
        # keeps its own sessions where they were (its socket paths must stay short).
        patch.setenv("RAY_TMPDIR", os.environ.get("RAY_TMPDIR", tempfile.gettempdir()))
        patch.setenv("TMPDIR", str(scratch))
        # Set by conftest.py before ray was imported, which is when ray reads it.
        assert os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] == "0"
        yield scratch


def scratch_folders(ray_env: pathlib.Path) -> list[pathlib.Path]:
    """What is left of the runs' temporary folders on the workers."""
    return sorted(ray_env.glob("tabular-sb3-run-*"))


@pytest.fixture(scope="module")
def local_out(tiny: pathlib.Path) -> pathlib.Path:
    """The local backend's run of the same configuration (conftest.py: shared with test_compare.py)."""
    return tiny


@pytest.fixture(scope="module")
def cluster(ray_env: Any) -> Any:
    """The address of a Ray instance that a helper process holds: the cluster --address names."""
    script = (
        "import logging, sys, ray\n"
        "ray.init(address='local', num_cpus=2, include_dashboard=False, "
        f"object_store_memory={LOCAL_OBJECT_STORE_BYTES}, logging_level=logging.WARNING)\n"
        "print(ray.get_runtime_context().gcs_address, flush=True)\n"
        "sys.stdin.read()\n"  # until the fixture closes it
        "ray.shutdown()\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert holder.stdin is not None
    assert holder.stdout is not None
    try:
        address = holder.stdout.readline().strip()
        assert address, "the helper process started no Ray instance"
        yield address
    finally:
        holder.stdin.close()
        try:
            holder.wait(timeout=60)
        except subprocess.TimeoutExpired:
            holder.kill()
            holder.wait()


@pytest.fixture(scope="module")
def ray_out(ray_env: pathlib.Path, cluster: str, tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """The same comparison as ``local_out``, on the cluster."""
    out = tmp_path_factory.mktemp("ray") / "out"
    assert compare(out, *TINY, *RAY, "--address", cluster) == 0
    assert not ray.is_initialized()  # the command closed its connection
    assert scratch_folders(ray_env) == []  # each task removed its own
    return out


# -------------------------------------------------------------------- the local backend's outputs


def test_results_csv_rows_are_the_local_backends(local_out, ray_out):
    local, remote = read_csv(local_out / "results.csv"), read_csv(ray_out / "results.csv")
    assert len(remote) == len(local) == 2 * sum(steps // EVAL_FREQ for steps in TIMESTEPS.values())
    assert tuple(remote[0]) == tuple(local[0])
    for ours, theirs in zip(remote, local, strict=True):
        assert without(ours, RECORD_TIMING) == without(theirs, RECORD_TIMING)


def test_summary_is_the_local_backends_but_for_timings(local_out, ray_out):
    local = json.loads((local_out / "summary.json").read_text())
    remote = json.loads((ray_out / "summary.json").read_text())
    assert (local["backend"], remote["backend"]) == ("local", "ray")
    assert remote["failed_runs"] == []
    assert comparable_summary(remote) == comparable_summary(local)
    assert "(ray backend)" in (ray_out / "summary.md").read_text()


def test_run_folders_are_the_local_backends(local_out, ray_out):
    def listing(out: pathlib.Path) -> list[str]:
        return sorted(path.relative_to(out).as_posix() for path in (out / "runs").rglob("*"))

    assert listing(ray_out) == listing(local_out)
    local, remote = stored_results(local_out), stored_results(ray_out)
    assert sorted(remote) == sorted(local)
    assert len(remote) == 4
    for run_id, result in remote.items():
        assert comparable_result(result, ray_out) == comparable_result(local[run_id], local_out), run_id
        ours, theirs = ray_out / "runs" / run_id, local_out / "runs" / run_id
        evaluations = [
            [without(row, RECORD_TIMING) for row in read_csv(d / "evaluations.csv")] for d in (ours, theirs)
        ]
        assert evaluations[0] == evaluations[1]
        assert len(evaluations[0]) == len(result["history"])
        assert (ours / "run.log").read_text() == (theirs / "run.log").read_text()


def test_figures_are_the_same_png_files(local_out, ray_out):
    from matplotlib import image

    names = sorted(path.name for path in ray_out.glob("*.png"))
    assert names == sorted(path.name for path in local_out.glob("*.png"))
    assert names == ["learning_curve_timesteps.png", "learning_curve_wall_clock.png"]
    for name in names:
        assert (ray_out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        height, width, _ = image.imread(ray_out / name).shape
        assert (width, height) == image.imread(local_out / name).shape[1::-1]


def test_tensorboard_layout_is_the_local_backends(local_out, ray_out):
    remote, local = tensorboard_runs(ray_out), tensorboard_runs(local_out)
    assert sorted(remote) == sorted(local)
    assert sorted(remote) == ["DQN_seed0_1", "DQN_seed1_1", "TabularQ_seed0_1", "TabularQ_seed1_1"]
    for run, folder in remote.items():
        assert len(list(folder.glob("events.out.tfevents.*"))) == 1, run
        ours, theirs = EventAccumulator(str(folder)), EventAccumulator(str(local[run]))
        ours.Reload()
        theirs.Reload()
        tags = set(ours.Tags()["scalars"])
        assert tags >= DQN_KEYS, (run, DQN_KEYS - tags)
        assert tags == set(theirs.Tags()["scalars"])
        assert ours.Tags()["images"] == theirs.Tags()["images"]
        assert ours.Tags()["images"] == (["tabular/visits"] if run.startswith("TabularQ") else [])
        for tag in ("eval/mean_reward", "rollout/ep_rew_mean", "eval/final_mean_reward"):
            values = [[(e.step, e.value) for e in side.Scalars(tag)] for side in (ours, theirs)]
            assert values[0] == values[1], (run, tag)


def test_the_tasks_report_their_steps_to_the_caller(cluster, tmp_path):
    config = CompareConfig.create(
        "CartPole-v1",
        algos=("tabular_q",),
        seeds=2,
        timesteps={"*": 500},
        eval_freq=250,
        out=tmp_path / "out",
        jobs=2,
        backend="ray",
    )
    specs = config.run_specs()
    reports: dict[str, list[int]] = {spec.run_id: [] for spec in specs}
    ray.init(address=cluster, logging_level=logging.WARNING)
    try:
        outcomes = RayBackend(2).run(
            specs, lambda outcome: None, lambda run, steps: reports[run].append(steps)
        )
    finally:
        ray.shutdown()
    for spec, outcome in zip(specs, outcomes, strict=True):
        assert outcome.status == "finished", outcome.error
        # Every 5 steps (a hundredth of the budget) and at the end, all of them, in order.
        assert reports[spec.run_id] == [*range(5, 501, 5), 500]


# ------------------------------------------------------------------------------------ resuming


def test_a_second_invocation_runs_nothing_and_starts_no_ray(ray_out, tmp_path, monkeypatch, capsys):
    out = tmp_path / "again"
    shutil.copytree(ray_out, out)
    before = result_files(out)
    rows = read_csv(out / "results.csv")

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("Ray was started with nothing to run")

    monkeypatch.setattr(ray, "init", refuse)
    assert compare(out, *TINY, *RAY) == 0
    assert result_files(out) == before
    assert read_csv(out / "results.csv") == rows
    assert "Keeping 4 finished runs" in capsys.readouterr().err


def test_only_the_missing_run_is_submitted(cluster, ray_out, tmp_path):
    out = tmp_path / "partial"
    shutil.copytree(ray_out, out)
    before = result_files(out)
    missing = next(run_id for run_id in before if run_id.startswith("tabular_q_seed1_"))
    original = json.loads((out / "runs" / missing / "result.json").read_text())
    (out / "runs" / missing / "result.json").unlink()
    shutil.rmtree(out / "tb" / "TabularQ_seed1_1")
    assert compare(out, *TINY, *RAY, "--address", cluster) == 0
    after = result_files(out)
    assert sorted(after) == sorted(before)
    assert {run: after[run] for run in before if run != missing} == {
        run: stamp for run, stamp in before.items() if run != missing
    }
    rerun = json.loads((out / "runs" / missing / "result.json").read_text())
    assert comparable_result(rerun, out) == comparable_result(original, ray_out)
    assert list((out / "tb" / "TabularQ_seed1_1").glob("events.out.tfevents.*"))


# ------------------------------------------------------------------------------------ failures


def test_failed_and_crashed_runs_are_reported_and_the_others_finish(ray_env, tmp_path, capsys):
    # Without --address: the command starts a local instance of --jobs CPUs, and stops it.
    out = tmp_path / "fragile"
    args = ["--seeds", "3", "--timesteps", "200", "--eval-freq", "100", "--n-eval-episodes", "2"]
    args += ["--final-eval-episodes", "2", "--jobs", "2", *RAY]
    assert compare(out, *args, env_id="compare_envs:FragileChain-v0") == 1
    assert not ray.is_initialized()
    err = capsys.readouterr().err
    assert "FlakyChain fails with seed 1" in err
    assert "4 of 6 runs failed" in err
    summary = json.loads((out / "summary.json").read_text())
    failed = {(run["algo"], run["seed"]): run for run in summary["failed_runs"]}
    assert set(failed) == {(algo, seed) for algo in ALGOS for seed in (1, 2)}
    for algo in ALGOS:
        raised, crashed = failed[(algo, 1)], failed[(algo, 2)]
        assert raised["error"] == "RuntimeError: FlakyChain fails with seed 1, on purpose"
        # The traceback execute_run wrote on the worker, gathered into --out.
        assert pathlib.Path(raised["traceback"]).parent == out / "runs" / raised["run_id"]
        assert "RuntimeError" in pathlib.Path(raised["traceback"]).read_text()
        assert crashed["error"].startswith("WorkerCrashedError"), crashed["error"]
        assert pathlib.Path(crashed["traceback"]).parent == out / "runs" / crashed["run_id"]
        assert "WorkerCrashedError" in pathlib.Path(crashed["traceback"]).read_text()
        entry = summary["algorithms"][algo]
        assert (entry["finished_seeds"], entry["failed_seeds"]) == ([0], [1, 2])
    assert {int(row["seed"]) for row in read_csv(out / "results.csv")} == {0}
    # A crashed run gathered nothing, and left its temporary folder; the others' logs are in place.
    runs = set(tensorboard_runs(out))
    assert {"DQN_seed0_1", "TabularQ_seed0_1"} <= runs
    assert not {run for run in runs if "_seed2" in run}
    left = {run.name for folder in scratch_folders(ray_env) for run in (folder / "runs").iterdir()}
    assert left == {failed[(algo, 2)]["run_id"] for algo in ALGOS}


def test_a_worker_with_other_versions_is_refused(cluster, tmp_path):
    config = CompareConfig.create(
        "CartPole-v1",
        algos=("tabular_q",),
        seeds=1,
        timesteps={"*": 200},
        eval_freq=100,
        out=tmp_path / "out",
        jobs=1,
        backend="ray",
    )
    (spec,) = config.run_specs()
    spec = dataclasses.replace(spec, versions={**spec.versions, "torch": "0.0"})
    seen = []
    # A connection that this process opened itself is used, and left open.
    ray.init(address=cluster, logging_level=logging.WARNING)
    try:
        (outcome,) = RayBackend(1).run([spec], seen.append)
        assert ray.is_initialized()
    finally:
        ray.shutdown()
    assert seen == [outcome]
    assert outcome.status == "failed"
    assert outcome.error.startswith("RuntimeError: the worker on ")
    assert "(the caller has 0.0)" in outcome.error
    text = pathlib.Path(outcome.traceback_path).read_text()
    assert "check_versions" in text  # the worker's own traceback
    assert load_result(spec) is None
