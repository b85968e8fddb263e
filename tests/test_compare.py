"""tabular-sb3 compare, end to end on tiny budgets: every output's content, resuming, failures.

The runs execute in worker processes, as they do for users. Budgets are tiny (a few thousand
CartPole steps), so the numbers say nothing about the algorithms; the tests check that the
outputs agree with each other and with what the callbacks recorded.
"""

from __future__ import annotations

import csv
import io
import json
import pathlib
import shutil

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from tabular_sb3.cli import main
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.schedules import schedule_to_json
from tabular_sb3.compare.config import QUICK
from tabular_sb3.compare.report import CSV_FIELDS
from tabular_sb3.compare.settings import dqn_settings, tabular_q_settings

ALGOS = ("tabular_q", "dqn")
TIMESTEPS = {"tabular_q": 3_000, "dqn": 2_000}
EVAL_FREQ = 1_000
THRESHOLD = 30.0
# --quick chooses the seeds (2); the other budgets are given, smaller than --quick's.
TINY = [
    "--quick",
    "--timesteps",
    "tabular_q=3000,dqn=2000",
    "--eval-freq",
    str(EVAL_FREQ),
    "--n-eval-episodes",
    "2",
    "--final-eval-episodes",
    "5",
    "--threshold",
    str(THRESHOLD),
    "--jobs",
    "2",
]
# The callback's keys and DQN's: both algorithms must log all of them to TensorBoard.
DQN_KEYS = {
    "eval/mean_reward",
    "eval/mean_ep_length",
    "eval/min_ep_length",
    "eval/max_ep_length",
    "eval/success_rate",
    "rollout/ep_len_mean",
    "rollout/ep_rew_mean",
    "rollout/exploration_rate",
    "time/fps",
    "train/learning_rate",
    "train/loss",
}


def compare(out: pathlib.Path, *args: str, env_id: str = "CartPole-v1") -> int:
    return main(["compare", env_id, *args, "--out", str(out)])


def read_csv(path: pathlib.Path) -> list[dict[str, str]]:
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def result_files(out: pathlib.Path) -> dict[str, int]:
    """Each stored result.json by run id, with its modification time in ns."""
    return {path.parent.name: path.stat().st_mtime_ns for path in (out / "runs").glob("*/result.json")}


# The comparison these tests read, ``tiny``, is conftest.py's: test_compare_ray.py reads it too.
@pytest.fixture(scope="module")
def summary(tiny: pathlib.Path) -> dict:
    return json.loads((tiny / "summary.json").read_text())


@pytest.fixture(scope="module")
def results(tiny: pathlib.Path) -> dict[tuple[str, int], dict]:
    stored = [json.loads(path.read_text()) for path in (tiny / "runs").glob("*/result.json")]
    return {(result["spec"]["algo"], result["spec"]["seed"]): result for result in stored}


# --------------------------------------------------------------------------------- results.csv


def test_results_csv_has_one_row_per_evaluation_of_every_run(tiny):
    rows = read_csv(tiny / "results.csv")
    assert tuple(rows[0]) == CSV_FIELDS
    assert len(rows) == QUICK["seeds"] * sum(steps // EVAL_FREQ for steps in TIMESTEPS.values())
    for algo in ALGOS:
        for seed in range(QUICK["seeds"]):
            own = [row for row in rows if row["algo"] == algo and int(row["seed"]) == seed]
            expected = list(range(EVAL_FREQ, TIMESTEPS[algo] + 1, EVAL_FREQ))
            assert [int(row["timestep"]) for row in own] == expected
            train = [float(row["train_time"]) for row in own]
            wall = [float(row["wall_time"]) for row in own]
            assert train == sorted(train)
            assert all(0 < t <= w for t, w in zip(train, wall, strict=True))


def test_results_csv_values_are_the_callbacks_own(tiny):
    rows = read_csv(tiny / "results.csv")
    for run_dir in (tiny / "runs").iterdir():
        spec = json.loads((run_dir / "result.json").read_text())["spec"]
        # evaluations.csv is written by PeriodicEvalCallback itself, in the worker.
        own = read_csv(run_dir / "evaluations.csv")
        mine = [row for row in rows if row["algo"] == spec["algo"] and int(row["seed"]) == spec["seed"]]
        assert len(own) == len(mine)
        for theirs, ours in zip(own, mine, strict=True):
            for field in ("timestep", "episode", "mean_reward", "std_reward", "mean_ep_length"):
                assert float(ours[field]) == pytest.approx(float(theirs[field])), field
    for row in rows:
        # CartPole pays 1 per step: an episode's return is its length.
        assert float(row["mean_reward"]) == float(row["mean_ep_length"])
        assert int(row["min_ep_length"]) <= float(row["mean_ep_length"]) <= int(row["max_ep_length"])
        assert 0.0 <= float(row["success_rate"]) <= 1.0


# -------------------------------------------------------------------------------- summary.json


def test_summary_final_return_is_the_iqm_of_the_final_evaluations(summary, results):
    for algo in ALGOS:
        final = summary["algorithms"][algo]["final_return"]
        per_seed = {int(seed): value for seed, value in final["per_seed"].items()}
        assert per_seed == {
            seed: results[(algo, seed)]["final"]["mean_reward"] for seed in range(QUICK["seeds"])
        }
        values = list(per_seed.values())
        assert min(values) <= final["iqm"] <= max(values)
        assert final["iqm"] == pytest.approx(np.mean(values))  # 2 seeds: the IQM cuts nothing
        # Below 5 seeds there is no confidence interval: the seeds' range is given, as a range.
        assert (final["interval"], final["ci_low"], final["ci_high"]) == ("range", None, None)
        assert (final["min"], final["max"]) == (min(values), max(values))
        assert final["n"] == QUICK["seeds"]
        for seed in range(QUICK["seeds"]):
            assert len(results[(algo, seed)]["final"]["episode_rewards"]) == 5


def test_summary_threshold_metrics_follow_the_first_evaluation_reaching_it(tiny, summary):
    rows = read_csv(tiny / "results.csv")
    for algo in ALGOS:
        entry = summary["algorithms"][algo]
        expected_steps, expected_seconds = {}, {}
        for seed in range(QUICK["seeds"]):
            own = [r for r in rows if r["algo"] == algo and int(r["seed"]) == seed]
            first = next((r for r in own if float(r["mean_reward"]) >= THRESHOLD), None)
            expected_steps[str(seed)] = None if first is None else int(first["timestep"])
            expected_seconds[str(seed)] = None if first is None else float(first["train_time"])
        steps = entry["steps_to_threshold"]
        assert steps["per_seed"] == expected_steps
        assert entry["train_seconds_to_threshold"]["per_seed"] == pytest.approx(expected_seconds)
        reached = [value for value in expected_steps.values() if value is not None]
        assert steps["reached"] == len(reached)
        if len(reached) == QUICK["seeds"]:
            assert steps["median"] == pytest.approx(np.median(reached))
            assert (steps["min"], steps["max"]) == (min(reached), max(reached))
            assert steps["interval"] == "range"
        else:  # an unreached seed is +inf: the median of 2 seeds is then +inf, written null
            assert steps["median"] is None


def test_summary_speeds_and_ratios_are_the_quotients(summary, results):
    algorithms = summary["algorithms"]
    for algo in ALGOS:
        speeds = algorithms[algo]["steps_per_second"]["per_seed"]
        for seed in range(QUICK["seeds"]):
            result = results[(algo, seed)]
            # DQN collects train_freq (256) steps per rollout, so it may pass its budget: 2048 here.
            assert TIMESTEPS[algo] <= result["timesteps"] < TIMESTEPS[algo] + 256
            assert speeds[str(seed)] == pytest.approx(result["timesteps"] / result["train_seconds"])
            assert 0 < result["train_seconds"] < result["wall_seconds"]
            assert result["worker"]["torch_threads"] == 1
    tq, dqn = algorithms["tabular_q"], algorithms["dqn"]
    ratios = summary["ratios"]
    assert ratios["steps_per_second"] == pytest.approx(
        tq["steps_per_second"]["iqm"] / dqn["steps_per_second"]["iqm"]
    )
    assert ratios["final_return_difference"] == pytest.approx(
        tq["final_return"]["iqm"] - dqn["final_return"]["iqm"]
    )
    for name in ("steps_to_threshold", "train_seconds_to_threshold"):
        if tq[name]["median"] is None or dqn[name]["median"] is None:
            assert ratios[name] is None
        else:
            assert ratios[name] == pytest.approx(tq[name]["median"] / dqn[name]["median"])


def test_summary_records_protocol_settings_machine_and_versions(summary):
    protocol = summary["protocol"]
    budgets = (protocol["eval_freq"], protocol["n_eval_episodes"], protocol["final_eval_episodes"])
    assert budgets == (1000, 2, 5)
    assert protocol["deterministic"] is True
    assert (protocol["threshold"], protocol["threshold_source"]) == (THRESHOLD, "--threshold")
    assert "PeriodicEvalCallback" in protocol["text"]
    assert "deterministic=True" in protocol["text"]
    assert summary["quick"] is True
    assert summary["notice"].startswith("Quick check, not a comparison")
    assert summary["statistics"]["min_seeds_for_ci"] == 5
    assert summary["machine"]["cpu_count"] >= 1
    assert summary["machine"]["platform"]
    assert summary["versions"]["stable-baselines3"]
    assert summary["versions"]["scipy"]
    assert summary["failed_runs"] == []
    dqn = summary["algorithms"]["dqn"]
    assert dqn["settings"] == dqn_settings("CartPole-v1")
    assert "rl-baselines3-zoo" in dqn["settings"]["source"]
    assert dqn["effective_hyperparameters"]["learning_rate"] == 2.3e-3
    assert dqn["effective_hyperparameters"]["train_freq"] == [256, "step"]
    tabular = summary["algorithms"]["tabular_q"]
    assert tabular["settings"] == tabular_q_settings("CartPole-v1")
    assert tabular["settings"]["preset"] == "default"
    preset_values = dict(get_preset("CartPole-v1").hyperparameters)
    preset_values["learning_rate"] = schedule_to_json(preset_values["learning_rate"])  # as in model files
    assert tabular["settings"]["hyperparameters"] == preset_values
    assert tabular["effective_hyperparameters"]["learning_rate"]["type"] == "PerVisitStepSize"
    assert tabular["effective_hyperparameters"]["exploration_fraction"] == 0.5


# ------------------------------------------------------------------ summary.md, figures, TensorBoard


def test_summary_md_states_the_protocol_and_the_per_seed_values(tiny, summary):
    text = (tiny / "summary.md").read_text()
    headings = ("Results", "Per seed", "Evaluation protocol", "Statistics", "Hyperparameters")
    for heading in headings:
        assert f"## {heading}" in text
    assert summary["protocol"]["text"] in text
    assert "scipy.stats.bootstrap" in text
    for algo in ALGOS:
        for value in summary["algorithms"][algo]["final_return"]["per_seed"].values():
            assert f"{value:.2f}" in text
    assert f"Seeds reaching {THRESHOLD:g}" in text


def test_a_quick_summary_says_so_at_the_top_and_shows_ranges(tiny, summary):
    lines = (tiny / "summary.md").read_text().splitlines()
    assert lines[0] == "# TabularQ vs DQN on CartPole-v1: quick check, not a comparison"
    assert lines[2] == f"> **{summary['notice']}**"
    results = "\n".join(lines[lines.index("## Results") : lines.index("## Per seed")])
    assert "95% CI" not in results  # two seeds give no confidence interval
    final = summary["algorithms"]["tabular_q"]["final_return"]
    assert f"{final['iqm']:.1f} (range {final['min']:.1f} to {final['max']:.1f})" in results


def test_figures_are_png_images(tiny):
    from matplotlib import image

    for name in ("learning_curve_timesteps.png", "learning_curve_wall_clock.png"):
        path = tiny / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10_000
        height, width, _ = image.imread(path).shape
        assert width > 400
        assert height > 300


TB_RUNS = {"DQN_seed0_1": ("dqn", 0), "DQN_seed1_1": ("dqn", 1), "TabularQ_seed0_1": ("tabular_q", 0)}
TB_RUNS["TabularQ_seed1_1"] = ("tabular_q", 1)


def test_tensorboard_runs_are_named_by_algorithm_and_seed_with_dqns_keys(tiny, results):
    runs = sorted(path.relative_to(tiny / "tb").as_posix() for path in (tiny / "tb").iterdir())
    assert runs == sorted(TB_RUNS)
    for run, (algo, seed) in TB_RUNS.items():
        assert list((tiny / "tb" / run).glob("events.out.tfevents.*"))
        assert results[(algo, seed)]["tensorboard"] == [str(tiny / "tb" / run)]
        accumulator = EventAccumulator(str(tiny / "tb" / run))
        accumulator.Reload()
        tags = set(accumulator.Tags()["scalars"])
        assert tags >= DQN_KEYS, (run, DQN_KEYS - tags)
        steps = [event.step for event in accumulator.Scalars("eval/mean_reward")]
        assert steps == list(range(EVAL_FREQ, TIMESTEPS[algo] + 1, EVAL_FREQ))


def test_drawing_the_pictures_counts_in_no_time_of_the_protocol(tiny, results):
    for (algo, seed), result in results.items():
        if algo == "dqn":
            assert result["figure_seconds"] == 0.0
            continue
        assert result["figure_seconds"] > 0.0
        # The callback's own evaluations.csv holds the drawing in wall_time; the result does not.
        own = read_csv(tiny / "runs" / result["run_id"] / "evaluations.csv")
        drawn = float(own[-1]["wall_time"]) - result["history"][-1]["wall_time"]
        assert drawn == pytest.approx(result["figure_seconds"], rel=1e-6), (algo, seed)
        assert float(own[-1]["train_time"]) == pytest.approx(result["history"][-1]["train_time"])
        assert result["wall_seconds"] == pytest.approx(result["train_seconds"] + result["eval_seconds"])


@pytest.mark.parametrize("run", sorted(TB_RUNS))
def test_tensorboard_has_the_final_evaluation_at_the_last_step(tiny, results, run):
    result = results[TB_RUNS[run]]
    accumulator = EventAccumulator(str(tiny / "tb" / run))
    accumulator.Reload()
    for tag, field in (("eval/final_mean_reward", "mean_reward"), ("eval/final_std_reward", "std_reward")):
        (event,) = accumulator.Scalars(tag)
        assert event.step == result["timesteps"]
        assert event.value == pytest.approx(result["final"][field], rel=1e-6)  # float32 in TensorBoard


@pytest.mark.parametrize("run", sorted(TB_RUNS))
def test_tensorboard_shows_tabularqs_table_at_the_last_evaluation(tiny, run):
    from matplotlib import image

    algo, _ = TB_RUNS[run]
    accumulator = EventAccumulator(str(tiny / "tb" / run), size_guidance={"images": 0})
    accumulator.Reload()
    if algo == "dqn":  # no table to draw
        assert accumulator.Tags()["images"] == []
        return
    # CartPole's preset grid is 4-D (its cart dimensions have one bin): the visits over the pole's.
    assert accumulator.Tags()["images"] == ["tabular/visits"]
    events = accumulator.Images("tabular/visits")
    assert [event.step for event in events] == [TIMESTEPS[algo]]  # once: the maps cost more than training
    picture = image.imread(io.BytesIO(events[-1].encoded_image_string), format="png")
    assert picture.shape[0] > 200 and picture.shape[1] > 300  # noqa: PT018
    assert len(np.unique(picture.reshape(-1, picture.shape[-1]), axis=0)) > 10  # drawn, not blank


# ------------------------------------------------------------------------------------ resuming


def test_rerunning_keeps_finished_runs_and_reruns_only_changed_ones(tiny, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(tiny, out)  # the keys do not depend on the folder
    before = result_files(out)
    csv_before = read_csv(out / "results.csv")
    assert compare(out, *TINY) == 0
    assert result_files(out) == before  # nothing ran again
    assert read_csv(out / "results.csv") == csv_before

    changed = [*TINY]
    changed[changed.index("tabular_q=3000,dqn=2000")] = "tabular_q=3000,dqn=1000"
    assert compare(out, *changed) == 0
    after = result_files(out)
    assert {run: after[run] for run in before} == before  # nothing done is lost
    new = set(after) - set(before)
    assert sorted(run.rsplit("_", 1)[0] for run in new) == ["dqn_seed0", "dqn_seed1"]
    rows = read_csv(out / "results.csv")
    assert [int(row["timestep"]) for row in rows if row["algo"] == "dqn"] == [1000, 1000]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algorithms"]["dqn"]["timesteps"] == 1000
    assert set(summary["algorithms"]["dqn"]["runs"].values()) == new


# ------------------------------------------------------------------------------------- failures


def test_a_failed_run_is_reported_and_the_others_finish(tmp_path, capsys):
    out = tmp_path / "flaky"
    args = ["--seeds", "2", "--timesteps", "200", "--eval-freq", "100", "--n-eval-episodes", "2"]
    args += ["--final-eval-episodes", "2", "--jobs", "2"]
    code = compare(out, *args, env_id="compare_envs:FlakyChain-v0")
    assert code == 1
    err = capsys.readouterr().err
    assert "failed" in err
    assert "FlakyChain fails with seed 1" in err
    summary = json.loads((out / "summary.json").read_text())
    failed = {(run["algo"], run["seed"]) for run in summary["failed_runs"]}
    assert failed == {("tabular_q", 1), ("dqn", 1)}
    for run in summary["failed_runs"]:
        assert "on purpose" in run["error"]
        assert "RuntimeError" in pathlib.Path(run["traceback"]).read_text()
    for algo in ALGOS:
        entry = summary["algorithms"][algo]
        assert (entry["finished_seeds"], entry["failed_seeds"]) == ([0], [1])
        assert entry["final_return"]["n"] == 1
        assert entry["final_return"]["ci_low"] is None
    assert summary["protocol"]["threshold"] is None  # no threshold for an env without one
    assert summary["algorithms"]["dqn"]["steps_to_threshold"] is None
    assert "defaults" in summary["algorithms"]["dqn"]["settings"]["source"]  # no rl-zoo entry
    assert {int(row["seed"]) for row in read_csv(out / "results.csv")} == {0}
    assert "## Failed runs" in (out / "summary.md").read_text()
    # Again: the finished runs are kept, the failed ones are tried again (and fail again).
    before = result_files(out)
    assert compare(out, *args, env_id="compare_envs:FlakyChain-v0") == 1
    assert result_files(out) == before


# ------------------------------------------------------------------------------ damaged results


def test_a_damaged_result_is_named_in_one_line_and_its_run_done_again(tiny, tmp_path, capsys):
    out = tmp_path / "damaged"
    shutil.copytree(tiny, out)
    before = result_files(out)
    damaged = next(run_id for run_id in before if run_id.startswith("tabular_q_seed1_"))
    path = out / "runs" / damaged / "result.json"
    result = json.loads(path.read_text())
    path.write_text(json.dumps({**result, "history": "string indices must be integers"}))
    assert compare(out, *TINY) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "is damaged" in line]
    assert lines == [
        f"{damaged}: its result.json is damaged (its history is not a list); the run is done again"
    ]
    assert "Traceback" not in err
    after = result_files(out)
    assert {run: after[run] for run in before if run != damaged} == {
        run: stamp for run, stamp in before.items() if run != damaged
    }
    redone = json.loads(path.read_text())
    # The same run, again: seeded, so it learns the same.
    assert [r["mean_reward"] for r in redone["history"]] == [r["mean_reward"] for r in result["history"]]
    assert redone["final"] == result["final"]
