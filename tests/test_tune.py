"""tabular-sb3 tune: studies in a journal file and in SQLite, workers sharing a study, pruning, the
search space and the report.

Budgets are tiny (FrozenLake, a thousand steps a trial), so the values say nothing about the
hyperparameters; the tests check what is stored, reported and shared. Needs the tune extra (Optuna)
and, for the yml entries, the zoo extra: these tests fail, not skip, without them.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import gymnasium as gym
import pytest

from tabular_sb3 import cli, tune
from tabular_sb3.common.tile_coding import find_tile_coder
from tabular_sb3.common.wrappers import find_discretizer
from tabular_sb3.tune import study as tune_study

ENV_ID = "FrozenLake-v1"
TIMESTEPS = 1_000
EVAL_FREQ = 250
EVAL_STEPS = [250, 500, 750, 1000]
TINY = ["--n-timesteps", str(TIMESTEPS), "--eval-freq", str(EVAL_FREQ), "--n-eval-episodes", "3"]


def optuna():
    import optuna as module

    module.logging.set_verbosity(module.logging.WARNING)
    return module


def journal(path: pathlib.Path):
    storages = optuna().storages
    return storages.JournalStorage(storages.journal.JournalFileBackend(str(path)))


def tune_cli(*args: str) -> int:
    return cli.main(["tune", ENV_ID, *TINY, *args])


def config(tmp_path: pathlib.Path, **overrides) -> tune.TuneConfig:
    options = {
        "trials": 2,
        "out": tmp_path,
        "timesteps": TIMESTEPS,
        "eval_freq": EVAL_FREQ,
        "n_eval_episodes": 3,
        "seed": 0,
        **overrides,
    }
    return tune.TuneConfig.create(ENV_ID, **options)


def check_study(study, n_trials: int) -> None:
    """Every trial finished, reported each evaluation, and is scored by its last one."""
    trials = study.get_trials()
    assert len(trials) == n_trials
    assert sorted(trial.number for trial in trials) == list(range(n_trials))
    for trial in trials:
        assert trial.state.name == "COMPLETE"
        assert sorted(trial.intermediate_values) == EVAL_STEPS
        assert trial.value == trial.intermediate_values[TIMESTEPS]
        assert 0.0 <= trial.value <= 1.0  # FrozenLake: the fraction of greedy episodes reaching the goal
        assert trial.user_attrs["timesteps"] == TIMESTEPS


# ------------------------------------------------------------------------------------ storages


def test_the_tune_extra_is_installed():
    # CI installs the tune extra; without it, fail here with the reason rather than skip.
    import importlib.util

    assert importlib.util.find_spec("optuna") is not None, 'install the tune extra: pip install ".[tune]"'


def test_three_trials_against_the_default_journal_file(tmp_path, capsys):
    assert tune_cli("--n-trials", "3", "--seed", "0", "--out", str(tmp_path)) == 0
    path = tmp_path / "journal.log"
    assert path.is_file()
    study = optuna().load_study(study_name=f"tabular_q-{ENV_ID}", storage=journal(path))
    check_study(study, 3)

    report = json.loads((tmp_path / f"tabular_q-{ENV_ID}.best.json").read_text())
    best = max(study.get_trials(), key=lambda trial: trial.value)
    assert report["best"]["value"] == best.value == study.best_value
    assert report["best"]["params"] == study.best_params
    assert report["best"]["intermediate_values"] == {str(s): v for s, v in best.intermediate_values.items()}
    assert report["trials"] == {"total": 3, "complete": 3, "pruned": 0, "fail": 0, "running": 0}
    assert report["protocol"]["timesteps"] == TIMESTEPS
    assert report["best"]["representation"] == "table"  # FrozenLake's observations need no grid
    # The TabularQ arguments are the sampled values, and the zoo entry holds them.
    assert report["best"]["tabular_q"] == {key: study.best_params[key] for key in report["best"]["tabular_q"]}
    entry = report["zoo"][ENV_ID]
    assert entry["policy"] == "TabularPolicy"
    assert entry["n_timesteps"] == TIMESTEPS
    assert {key: entry[key] for key in report["best"]["tabular_q"]} == report["best"]["tabular_q"]
    printed = capsys.readouterr().out
    assert f"best trial: #{best.number}" in printed
    assert "wrote" in printed


def test_three_trials_against_sqlite(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    assert tune_cli("--trials", "3", "--storage", url, "--study-name", "lake", "--out", str(tmp_path)) == 0
    assert (tmp_path / "study.db").is_file()
    assert not (tmp_path / "journal.log").exists()
    check_study(optuna().load_study(study_name="lake", storage=url), 3)
    assert json.loads((tmp_path / "lake.best.json").read_text())["storage"] == url


def test_a_worker_joins_an_existing_study(tmp_path):
    run = tune.run_tune(config(tmp_path, trials=1))
    assert len(run.study.trials) == 1
    again = tune.run_tune(config(tmp_path, trials=2, seed=1))
    check_study(again.study, 3)
    assert again.report is not None
    assert again.report["trials"]["total"] == 3


def test_two_workers_started_at_once_share_one_study(tmp_path):
    storage = tmp_path / "shared" / "journal.log"
    command = [
        sys.executable,
        "-m",
        "tabular_sb3",
        "tune",
        ENV_ID,
        "--n-trials",
        "2",
        "--storage",
        str(storage),
    ]
    command += [*TINY, "--out", str(tmp_path)]
    # Their own seeds, as the docs advise: workers with one seed would sample the same points.
    workers = [
        subprocess.Popen(
            [*command, "--seed", str(seed)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for seed in (1, 2)
    ]
    outputs = [worker.communicate(timeout=300) for worker in workers]
    for worker, (_, stderr) in zip(workers, outputs, strict=True):
        assert worker.returncode == 0, stderr
    study = optuna().load_study(study_name=f"tabular_q-{ENV_ID}", storage=journal(storage))
    check_study(study, 4)  # four trials, numbered 0 to 3: none lost, none numbered twice
    by_worker: dict[str, int] = {}
    for trial in study.trials:
        by_worker[trial.user_attrs["worker"]] = by_worker.get(trial.user_attrs["worker"], 0) + 1
    assert sorted(by_worker.values()) == [2, 2]
    assert {name.split(":")[1] for name in by_worker} == {str(worker.pid) for worker in workers}


# ------------------------------------------------------------------------------------- pruning


def test_the_pruner_sees_every_evaluation_and_stops_the_run_it_prunes(tmp_path):
    # A pruner that prunes every trial at its first report: FrozenLake's returns are below 2.
    pruner = optuna().pruners.ThresholdPruner(lower=2.0)
    run = tune.run_tune(config(tmp_path), pruner=pruner)
    trials = run.study.get_trials()
    assert [trial.state.name for trial in trials] == ["PRUNED", "PRUNED"]
    for trial in trials:
        assert list(trial.intermediate_values) == [EVAL_FREQ]  # reported, then stopped
        assert trial.user_attrs["timesteps"] == EVAL_FREQ  # training ended at that evaluation
    assert run.report is None  # nothing finished, nothing written
    assert run.path is None
    assert not list(tmp_path.glob("*.best.json"))


def test_a_trial_is_reported_at_every_evaluation_when_nothing_prunes(tmp_path):
    run = tune.run_tune(config(tmp_path, pruner="none"))
    check_study(run.study, 2)


def test_the_median_pruner_waits_for_the_startup_trials_and_the_first_third(tmp_path):
    pruner = tune_study._pruner(config(tmp_path, timesteps=9_000, eval_freq=1_000, startup_trials=3))
    assert type(pruner).__name__ == "MedianPruner"
    assert pruner._n_startup_trials == 3
    assert pruner._n_warmup_steps == 3_000
    assert type(tune_study._pruner(config(tmp_path, pruner="none"))).__name__ == "NopPruner"


def test_a_worker_with_another_protocol_is_refused(tmp_path):
    tune.run_tune(config(tmp_path, trials=1))
    with pytest.raises(ValueError, match=r"timesteps 1000 \(this worker: 2000\)"):
        tune.run_tune(config(tmp_path, trials=1, timesteps=2_000))


# ---------------------------------------------------------------------------------- search space


def test_box_observations_search_a_grid_or_tile_coding_over_the_presets_bounds():
    space = tune.SearchSpace.for_env("CartPole-v1")
    assert space.representations == ("grid", "tiles")
    assert space.bounds == {"low": [-2.4, -3.0, -0.21, -3.5], "high": [2.4, 3.0, 0.21, 3.5]}
    assert space.ignored == (True, True, False, False)  # the preset gives the cart one bin
    fixed = optuna().trial.FixedTrial
    common = {
        "learning_rate": 0.1,
        "gamma": 0.99,
        "trace_lambda": 0.0,
        "exploration_initial_eps": 1.0,
        "exploration_final_eps": 0.0,
        "exploration_fraction": 0.5,
    }
    grid = space.sample(fixed({"representation": "grid", "bins": 7, **common}))
    assert grid.wrapper == {"bins": [1, 1, 7, 7], **space.bounds}
    assert grid.hyperparameters == common
    assert grid.make_env(space.base).observation_space == gym.spaces.Discrete(49)
    tiles = space.sample(fixed({"representation": "tiles", "tiles": 5, "n_tilings": 4, **common}))
    env = tiles.make_env(space.base)
    assert find_tile_coder(env).config() == {
        "format": "tabular_sb3.TileCoder",
        "low": [-2.4, -3.0, -0.21, -3.5],
        "high": [2.4, 3.0, 0.21, 3.5],
        "tiles": [5, 5, 5, 5],
        "n_tilings": 4,
    }


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "CartPole-v1"])
def test_an_algorithm_without_tile_coding_searches_grids_only(env_id):
    assert tune.SearchSpace.for_env(env_id, "tabular_q").representations == ("grid", "tiles")
    assert tune.SearchSpace.for_env(env_id, "dyna_q").representations == ("grid",)


def test_a_dyna_q_study_on_mountain_car_finishes_every_trial(tmp_path):
    # With tiles in its space, the first trial that drew them failed and stopped the study.
    args = ["tune", "MountainCar-v0", "--algo", "dyna_q", "--n-trials", "3", "--seed", "1"]
    assert cli.main([*args, *TINY, "--out", str(tmp_path)]) == 0
    study = optuna().load_study(study_name="dyna_q-MountainCar-v0", storage=journal(tmp_path / "journal.log"))
    assert [trial.state.name for trial in study.get_trials()] == ["COMPLETE"] * 3
    assert {trial.params["bins"] >= 2 for trial in study.get_trials()} == {True}


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "Acrobot-v1", "CartPole-v1"])
def test_the_largest_tables_searched_fit_the_limit(env_id):
    space = tune.SearchSpace.for_env(env_id)
    env = gym.make(env_id)
    n_dims, n_actions = env.observation_space.shape[0], int(env.action_space.n)
    active = n_dims - sum(space.ignored)
    limit = tune.TABLE_ENTRIES_LIMIT
    assert space.max_bins**active * n_actions <= limit
    assert space.max_bins == tune.MAX_BINS or (space.max_bins + 1) ** active * n_actions > limit
    largest_tiling = max(tune.N_TILINGS) * n_actions
    assert (space.max_tiles + 1) ** n_dims * largest_tiling <= limit
    assert space.max_tiles == tune.MAX_TILES or (space.max_tiles + 2) ** n_dims * largest_tiling > limit


def test_discrete_observations_are_tabulated_and_the_presets_time_limit_is_kept():
    space = tune.SearchSpace.for_env("CliffWalking-v1")
    assert space.representations == ("table",)
    params = dict.fromkeys(_PARAMS, 0.05) | {"gamma": 0.99, "trace_lambda": 0.5}
    candidate = space.sample(optuna().trial.FixedTrial(params))
    assert candidate.wrapper is None
    env = candidate.make_env(space.base)
    assert env.spec.max_episode_steps == 200  # the preset's: the env has none
    assert candidate.zoo_entry(space.base, 5_000)["env_kwargs"] == {"max_episode_steps": 200}


_PARAMS = (
    "learning_rate",
    "trace_lambda",
    "exploration_initial_eps",
    "exploration_final_eps",
    "exploration_fraction",
)


def test_the_zoo_entry_builds_the_trials_env_through_rl_zoo3():
    from rl_zoo3.utils import get_wrapper_class

    space = tune.SearchSpace.for_env("CartPole-v1")
    params = {"representation": "grid", "bins": 5, "gamma": 1.0, **dict.fromkeys(_PARAMS, 0.0)}
    params["learning_rate"] = 0.2
    candidate = space.sample(optuna().trial.FixedTrial(params))
    entry = json.loads(json.dumps(candidate.zoo_entry(space.base, 10_000)))  # as read from the JSON
    wrapped = get_wrapper_class(entry)(gym.make("CartPole-v1"))
    assert find_discretizer(wrapped) == find_discretizer(candidate.make_env(space.base))


def test_envs_tabularq_cannot_learn_are_refused():
    with pytest.raises(ValueError, match="Discrete actions"):
        tune.SearchSpace.for_env("Pendulum-v1")


# -------------------------------------------------------------------------------- command line


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--n-trials", "0"], "--n-trials must be >= 1"),
        (["--trials", "0"], "--n-trials must be >= 1"),
        (["-n", "0"], "--n-timesteps must be >= 1"),
        (["--n-startup-trials", "-1"], "--n-startup-trials must be >= 0"),
        (["-n", "100", "--eval-freq", "500"], "--eval-freq 500 exceeds --n-timesteps 100"),
        (["--n-eval-episodes", "0"], "--n-eval-episodes must be >= 1"),
        (["--sampler", "cmaes"], "--sampler: unknown 'cmaes'"),
        (["--pruner", "hyperband"], "--pruner: unknown 'hyperband'"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--study-name", " "], "--study-name must not be empty"),
    ],
)
def test_bad_options_are_argparse_errors_naming_the_option(args, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["tune", ENV_ID, *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_an_unknown_env_id_is_an_error_before_any_trial(capsys, tmp_path):
    with pytest.raises(SystemExit):
        cli.main(["tune", "NoSuchEnv-v0", "--out", str(tmp_path)])
    assert "ENV_ID 'NoSuchEnv-v0'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_without_optuna_the_error_names_the_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna now raises ImportError
    assert tune_cli("--out", str(tmp_path)) == 2
    err = capsys.readouterr().err
    assert "'tune' extra" in err
    assert 'pip install "tabular-sb3[tune]"' in err


def test_the_default_storage_is_a_journal_file_under_runs_tune(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    default = tune.TuneConfig.create("CartPole-v1")
    assert default.storage == os.path.join("runs", "tune", "CartPole-v1", "journal.log")
    assert default.study_name == "tabular_q-CartPole-v1"
    assert default.eval_freq == tune.DEFAULT_TIMESTEPS // 10
    assert default.best_path == pathlib.Path("runs/tune/CartPole-v1/tabular_q-CartPole-v1.best.json")
    assert isinstance(tune.make_storage(default.storage), optuna().storages.JournalStorage)
    assert isinstance(tune.make_storage("sqlite:///x.db"), optuna().storages.RDBStorage)


def test_reports_never_show_a_storage_password():
    assert tune.redact_storage("postgresql://me:pw@host:5432/db") == "postgresql://me:***@host:5432/db"
    assert tune.redact_storage("sqlite:///study.db") == "sqlite:///study.db"
    assert tune.redact_storage("runs/tune/x/journal.log") == "runs/tune/x/journal.log"


def test_non_finite_values_are_written_as_null():
    assert tune_study._plain({"a": [math.inf, 1.0], "b": (2,)}) == {"a": [None, 1.0], "b": [2]}


def tune_args(*args: str) -> tune.TuneConfig:
    """The configuration ``tabular-sb3 tune ENV_ID ARGS`` would run."""
    return cli.tune_config(cli.build_parser().parse_args(["tune", ENV_ID, *args]))


@pytest.mark.parametrize(
    ("args", "field", "value"),
    [
        (["--n-trials", "7"], "trials", 7),
        (["--trials", "7"], "trials", 7),
        (["-n", "3000"], "timesteps", 3_000),
        (["--n-timesteps", "3000"], "timesteps", 3_000),
        (["--timesteps", "3000"], "timesteps", 3_000),
        (["--n-startup-trials", "2"], "startup_trials", 2),
        (["--startup-trials", "2"], "startup_trials", 2),
    ],
)
def test_rl_zoos_flag_names_and_the_earlier_ones_set_the_same_option(args, field, value):
    config = tune_args(*args)
    assert getattr(config, field) == value
    defaults = tune_args()
    others = {name for name in ("trials", "timesteps", "startup_trials") if name != field}
    assert {name: getattr(config, name) for name in others} == {
        name: getattr(defaults, name) for name in others
    }


def test_the_eval_freq_default_follows_n_timesteps():
    assert tune_args("-n", "3000").eval_freq == 300


def test_tune_help_names_rl_zoos_flags_and_the_aliases(capsys):
    with pytest.raises(SystemExit):
        cli.main(["tune", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for flags in ("--n-trials N, --trials N", "-n N, --n-timesteps N, --timesteps N"):
        assert flags in text
    assert "--n-startup-trials N, --startup-trials N" in text


# ------------------------------------------------------- refused before any trial (issue 38, item 8)
@pytest.mark.parametrize(
    ("storage", "message"),
    [
        (
            "nosuchdialect://host/db",
            "--storage 'nosuchdialect://host/db' cannot be opened: NoSuchModuleError",
        ),
        ("sqlite:////no/such/folder/x.db", "--storage 'sqlite:////no/such/folder/x.db' cannot be opened"),
        ("://", "--storage '://' cannot be opened"),
        ("postgresql://me:secret@127.0.0.1:1/db", "--storage 'postgresql://me:***@127.0.0.1:1/db' cannot"),
    ],
)
def test_a_bad_storage_url_is_one_line_and_exit_2_before_any_trial(storage, message, tmp_path, capsys):
    assert tune_cli("--storage", storage, "--out", str(tmp_path)) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
    assert "secret" not in err
    assert not list(tmp_path.iterdir())  # no trial, no report


@pytest.mark.parametrize("below", [False, True])
def test_an_out_that_is_a_file_is_refused_before_any_trial(below, tmp_path, capsys):
    file = tmp_path / "a-file"
    file.write_text("not a folder")
    out = file / "below" if below else file
    with pytest.raises(SystemExit) as exit_info:
        tune_cli("--out", str(out))
    assert exit_info.value.code == 2
    where = f"lies below {file}, which is a file" if below else "is a file"
    assert f"--out {str(out)!r} {where}: give a folder" in capsys.readouterr().err
    assert file.read_text() == "not a folder"


# ------------------------------------------------------------ rl-zoo3's spelling (issue 40, item 9)
def test_env_is_rl_zoos_spelling_of_the_positional():
    parse = cli.build_parser().parse_args
    assert cli.tune_config(parse(["tune", "--env", ENV_ID])).env_id == ENV_ID
    assert cli.tune_config(parse(["tune", ENV_ID, "--env", ENV_ID])).env_id == ENV_ID


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "give the env: tune ENV_ID, or tune --env ENV_ID"),
        ([ENV_ID, "--env", "Taxi-v4"], f"ENV_ID '{ENV_ID}' and --env 'Taxi-v4' name two envs"),
        ([ENV_ID, "--n-jobs", "0"], "--n-jobs must be >= 1"),
    ],
)
def test_env_and_n_jobs_are_checked(args, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["tune", *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_eval_episodes_and_n_jobs_are_rl_zoos_flags():
    assert tune_args("--eval-episodes", "4").n_eval_episodes == 4
    assert tune_args("--n-eval-episodes", "4").n_eval_episodes == 4
    assert tune_args().n_jobs == 1
    assert tune_args("--n-jobs", "2").n_jobs == 2


def test_n_jobs_runs_trials_in_threads_of_one_worker(tmp_path):
    args = ["--n-trials", "2", "--n-jobs", "2", "--out", str(tmp_path)]
    assert cli.main(["tune", "--env", ENV_ID, *TINY, *args]) == 0
    study = optuna().load_study(study_name=f"tabular_q-{ENV_ID}", storage=journal(tmp_path / "journal.log"))
    check_study(study, 2)
    assert len({trial.user_attrs["worker"] for trial in study.trials}) == 1  # one process
