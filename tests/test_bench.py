"""``tabular-sb3 bench``: its report's structure and consistency (speed itself is not asserted)."""

from __future__ import annotations

import json
import math
import statistics

import pytest
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3 import TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.bench import (
    ALGORITHM_ENVS,
    BENCH_ENVS,
    algorithm_names,
    algorithm_rows,
    bench_env,
    bench_model,
    bench_rows,
    bench_vector,
    discretizer_costs,
    format_report,
    interleaved_seconds,
    make_bench_env,
    run_bench,
)
from tabular_sb3.bench.breakdown import ENV_EXTRA, WHOLE, step_breakdown
from tabular_sb3.cli import main
from tabular_sb3.common import kernels


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "Taxi-v4"])
def test_bench_env_reports_consistent_figures(env_id):
    result = bench_env(env_id, steps=1_000, repeats=2)
    assert result["env_id"] == env_id
    assert len(result["ratios"]) == 2
    assert result["bare_steps_per_second"] > 0
    assert result["learn_steps_per_second"] > 0
    # The row's ratio is the median of its rounds (two rounds: their mean, not either one).
    assert result["ratio"] == statistics.median(result["ratios"])
    assert all(math.isfinite(ratio) and ratio > 0 for ratio in result["ratios"])
    assert result["peak_rss_bytes"] > 10 * 2**20
    assert {"action selection", "TD update", "callbacks", "info handling"} <= set(result["breakdown_us"])
    assert all(value > 0 for value in result["breakdown_us"].values())
    if env_id == "Taxi-v4":
        assert result["discretizer"] is None
    else:
        costs = result["discretizer"]
        assert costs["ratio"] == pytest.approx(costs["ours_ns"] / costs["lab_rounding_ns"])
        assert costs["tile_coding_ns"] > 0  # MountainCar's preset tile-codes


@pytest.mark.parametrize(
    ("name", "wrapper"), [("MountainCar-v0:grid", "DiscretizeObservation"), ("MountainCar-v0", "TileCoding")]
)
def test_bench_rows_step_their_presets_env(name, wrapper):
    env = make_bench_env(name)
    assert wrapper in str(env.envs[0])
    result = bench_env(name, steps=500, repeats=1)
    assert (result["env_id"], result["name"]) == ("MountainCar-v0", name)
    label = "MountainCar-v0 (grid)" if name.endswith(":grid") else "MountainCar-v0"
    report = {"date": "d", "machine": {"platform": "p", "cpus": 2}, "envs": [result]}
    assert f"| {label} |" in format_report(report)


def test_discretizer_costs_compare_with_the_lab_rounding():
    costs = discretizer_costs("CartPole-v1", n_observations=200)
    assert set(costs) == {"ours_ns", "lab_rounding_ns", "ratio"}


def test_bench_command_prints_tables_and_writes_json(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--envs", "Taxi-v4", "--steps", "500", "--repeats", "1", "--json", str(path)]) == 0
    printed = capsys.readouterr().out
    report = json.loads(path.read_text())
    assert report["envs"][0]["env_id"] == "Taxi-v4"
    assert report["vector"] == []  # only what was asked: the vector path covers no Taxi
    assert {"date", "machine", "versions"} <= set(report)
    assert "| Taxi-v4 |" in printed
    assert printed.startswith(format_report(report).splitlines()[0].split(",")[0])


def test_bench_command_refuses_bad_numbers(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "--steps", "0"])
    assert "--steps must be a positive int" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("envs", "message"),
    [("MountainCar-v0:nope", "no preset 'nope'"), ("Pong-v5", "needs an env id with a preset")],
)
def test_bench_command_refuses_unknown_rows(envs, message, capsys):
    with pytest.raises(SystemExit):
        main(["bench", "--envs", envs])
    assert message in capsys.readouterr().err


def test_the_vector_bench_interleaves_its_sides_in_chunks():
    result = bench_vector("CartPole-v1", n_envs=8, steps=8 * 300, repeats=2)
    assert result["chunk_vector_steps"] == 300
    assert len(result["ratios"]) == len(result["ratios_callbacks"]) == len(result["ratios_infos"]) == 2
    for clock in (result, result["cpu"]):
        assert clock["ratio"] == statistics.median(clock["ratios"])
        assert all(math.isfinite(ratio) and ratio > 0 for ratio in clock["ratios"])
        assert clock["learn_steps_per_second"] > 0
        assert clock["bare_steps_per_second"] > 0
    assert result["kernels"] is kernels.AVAILABLE
    taxi = bench_env("Taxi-v4", steps=500, repeats=1)
    report = {"date": "d", "machine": {"platform": "p", "cpus": 2}, "envs": [taxi], "vector": [result]}
    title = "compiled kernels (numba)" if kernels.AVAILABLE else "numpy"
    assert f"vector path, N=8, {title}" in format_report(report)


def test_the_breakdown_sets_its_parts_against_the_measured_whole():
    result = bench_env("Taxi-v4", steps=500, repeats=1)
    assert set(result["breakdown_whole_us"]) == {ENV_EXTRA, WHOLE}
    assert "loop statements (the rest of the SB3 path's loop)" in result["breakdown_us"]
    report = {"date": "d", "machine": {"platform": "p", "cpus": 2}, "envs": [result]}
    printed = format_report(report)
    share = sum(result["breakdown_us"].values()) + result["breakdown_whole_us"][ENV_EXTRA]
    assert f"| (parts / whole) | {share / result['breakdown_whole_us'][WHOLE]:.0%} |" in printed
    assert f"| {WHOLE} | {result['breakdown_whole_us'][WHOLE]:.2f} |" in printed


def test_algorithm_rows_follow_the_registry(monkeypatch):
    registered = tuple(TABULAR_ALGORITHMS)
    assert registered[0] == TabularQ.algorithm_name
    assert algorithm_rows() == [(env_id, registered) for env_id in ALGORITHM_ENVS]
    assert algorithm_rows(()) == []
    # TabularQ is every family's reference, first, whether named or not
    assert algorithm_rows(("sarsa",)) == [(env_id, ("tabular_q", "sarsa")) for env_id in ALGORITHM_ENVS]
    assert algorithm_rows(("sarsa", "tabular_q"))[0][1] == ("tabular_q", "sarsa")
    with pytest.raises(ValueError, match="unknown tabular algorithm 'nope'"):
        algorithm_rows(("nope",))

    class Other(TabularQ):
        algorithm_name = "other"

    monkeypatch.setitem(TABULAR_ALGORITHMS, "other", Other)
    assert dict(algorithm_rows())["CliffWalking-v1"] == (*registered, "other")
    assert algorithm_names("all") == (*registered, "other")
    assert algorithm_names("other,") == ("other",)
    assert algorithm_names("") == ()


def test_bench_rows_interleave_a_family_on_one_env():
    rows = bench_rows("CliffWalking-v1", steps=600, repeats=2, algorithms=("tabular_q", "double_q"))
    assert [row["algorithm"] for row in rows] == ["tabular_q", "double_q"]
    for row in rows:
        assert len(row["ratios"]) == 2
        assert row["ratio"] == statistics.median(row["ratios"])
        assert all(math.isfinite(ratio) and ratio > 0 for ratio in row["ratios"])
        assert row["learn_steps_per_second"] > 0
    # Double Q's two tables cost memory: tables A and B beside the acting table and the counts
    assert rows[1]["table_bytes"] - rows[0]["table_bytes"] == 2 * TabularQ("CliffWalking-v1").q_table.nbytes
    report = {"date": "d", "machine": {"platform": "p", "cpus": 2}, "envs": rows}
    printed = format_report(report)
    assert "| CliffWalking-v1, double_q |" in printed
    gap = rows[1]["ratio"] - rows[0]["ratio"]
    assert (
        f"| CliffWalking-v1 | double_q | {rows[1]['ratio']:.3f} | {rows[0]['ratio']:.3f} | {gap:+.3f} |"
        in printed
    )


@pytest.mark.parametrize("name", ["CliffWalking-v1", "MountainCar-v0:grid"])
def test_the_bare_loop_replays_the_learners_episodes(name):
    learn_env, bare_env = make_bench_env(name), make_bench_env(name)
    seen = []

    class Observations(BaseCallback):
        def _on_step(self) -> bool:
            seen.append((self.locals["new_obs"].copy(), bool(self.locals["dones"][0])))
            return True

    bench_model(name, 0, TabularQ, learn_env).learn(600, callback=Observations())
    assert len(learn_env.taken) == 600
    bare_env.reset()
    replayed = [bare_env.step(action) for action in learn_env.taken]
    assert [(obs.tolist(), bool(dones[0])) for obs, _, dones, _ in replayed] == [
        (obs.tolist(), done) for obs, done in seen
    ]
    assert any(done for _, done in seen)  # the replay ends and resets episodes where learn did


def test_interleaved_seconds_gives_each_algorithm_its_chunks():
    pairs = interleaved_seconds("Taxi-v4", 500, (TabularQ, TabularQ), chunk=200)
    assert [len(chunks) for chunks in pairs] == [3, 3]
    assert all(bare > 0 and learn > 0 for chunks in pairs for bare, learn in chunks)


def test_an_algorithm_row_is_labelled_with_its_algorithm(monkeypatch):
    monkeypatch.setitem(TABULAR_ALGORITHMS, "copy", TabularQ)
    result = bench_env("CliffWalking-v1", steps=300, repeats=1, algorithm="copy")
    assert result["algorithm"] == "copy"
    report = {"date": "d", "machine": {"platform": "p", "cpus": 2}, "envs": [result]}
    assert "| CliffWalking-v1, copy |" in format_report(report)


def test_bench_command_refuses_unknown_algorithms(capsys):
    with pytest.raises(ValueError, match="unknown tabular algorithm 'nope'"):
        algorithm_names("tabular_q,nope")
    with pytest.raises(SystemExit):
        main(["bench", "--algos", "nope"])
    assert "--algos: unknown tabular algorithm 'nope'" in capsys.readouterr().err


def test_run_bench_gives_each_env_one_tabular_q_row_beside_its_family(tmp_path):
    report = run_bench(("Taxi-v4",), steps=300, repeats=1, vector_envs=(), algorithms=("double_q",))
    rows = [(row["env_id"], row["algorithm"]) for row in report["envs"]]
    assert rows == [(env_id, name) for env_id in ALGORITHM_ENVS for name in ("tabular_q", "double_q")]
    assert "| Taxi-v4 | double_q |" in format_report(report)


# --------------------------------------------------- refused before any work (issue 38, item 8)
@pytest.fixture
def no_run(monkeypatch):
    """run_bench replaced by a recorder: the command's checks, not the figures."""
    from tabular_sb3 import bench

    calls = []

    def record(envs, **kwargs):
        calls.append((envs, kwargs))
        return {"envs": [], "vector": []}

    monkeypatch.setattr(bench, "run_bench", record)
    monkeypatch.setattr(bench, "format_report", lambda report: "")
    return calls


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--steps", "1" + "0" * 400],
            "--steps must be a positive int of at most 1,000,000,000, got a number",
        ),
        (
            ["--steps", "1000000001"],
            "--steps must be a positive int of at most 1,000,000,000, got 1000000001",
        ),
        (["--repeats", "1001"], "--repeats must be a positive int of at most 1,000"),
        (["--json", "{tmp}"], "--json '{tmp}' is a folder: give a file path"),
        (["--json", "{tmp}/no/such/bench.json"], "its folder {tmp}/no/such does not exist"),
    ],
)
def test_bench_refuses_before_any_work(args, message, tmp_path, no_run, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["bench", *(arg.format(tmp=tmp_path) for arg in args)])
    assert exit_info.value.code == 2
    assert message.format(tmp=tmp_path) in capsys.readouterr().err
    assert no_run == []


@pytest.mark.parametrize(
    ("envs", "vector"),
    [
        ("Taxi-v4", ()),
        ("CartPole-v1", ("CartPole-v1",)),
        ("Taxi-v4,MountainCar-v0:grid", ("MountainCar-v0",)),
        (None, ("CartPole-v1", "MountainCar-v0")),  # the default: every row, both vector envs
    ],
)
def test_bench_runs_only_the_envs_asked_for_also_on_the_vector_path(envs, vector, tmp_path, no_run):
    args = ["--json", str(tmp_path / "bench.json")] + ([] if envs is None else ["--envs", envs])
    assert main(["bench", *args]) == 0
    ((rows, kwargs),) = no_run
    assert rows == (tuple(envs.split(",")) if envs else BENCH_ENVS)
    assert kwargs["vector_envs"] == vector


@pytest.mark.parametrize("algorithm", list(TABULAR_ALGORITHMS.values()), ids=list(TABULAR_ALGORITHMS))
def test_the_breakdown_times_every_registered_algorithms_own_calls(algorithm):
    # The parts call what the loop calls (learn, learn_final, after_actions): a rule whose
    # transitions wait (SARSA, n-step SARSA's windows) has its writes timed under "TD update".
    parts = step_breakdown("CliffWalking-v1", steps=300, algorithm=algorithm)
    assert parts["TD update"] > 0.0
    assert math.isfinite(parts[WHOLE])
