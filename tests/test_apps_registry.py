"""The applications (compare, tune, the zoo launcher, the command line) take every algorithm of the
registry, ``tabular_sb3.algorithms.TABULAR_ALGORITHMS``, by its name, and hard-code none.

Tests parametrized over ``REGISTERED`` cover each algorithm the registry holds; the others register
a throwaway subclass of TabularQ (``ThrowawayQ``, under ``throwaway_q``) for the test's duration, so
an app that still built TabularQ by its name would fail them.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest
import yaml

from tabular_sb3 import TabularQ, cli, tune, zoo
from tabular_sb3.algorithms import TABULAR_ALGORITHMS
from tabular_sb3.compare import CompareConfig, parse_algos, parse_timesteps
from tabular_sb3.compare.execute import build_model, execute_run
from tabular_sb3.compare.markdown import render_markdown
from tabular_sb3.compare.settings import algorithm_label, is_tabular, tabular_q_settings
from tabular_sb3.compare.summary import build_summary

REGISTERED = sorted(TABULAR_ALGORITHMS)
ENV_ID = "FrozenLake-v1"
THROWAWAY = "throwaway_q"


class ThrowawayQ(TabularQ):
    """TabularQ under another name; counts its instances, to show which class an app built."""

    algorithm_name = THROWAWAY
    built = 0

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        type(self).built += 1


class NoTracesQ(ThrowawayQ):
    """An algorithm that says it takes no eligibility traces."""

    supports_traces = False


@pytest.fixture
def throwaway(monkeypatch: pytest.MonkeyPatch) -> type[ThrowawayQ]:
    monkeypatch.setitem(TABULAR_ALGORITHMS, THROWAWAY, ThrowawayQ)
    monkeypatch.setattr(ThrowawayQ, "built", 0)
    return ThrowawayQ


@pytest.fixture
def zoo_table():
    """rl-zoo3's algorithm table, restored after the test (register() adds to it)."""
    import rl_zoo3.utils

    saved = dict(rl_zoo3.utils.ALGOS)
    yield rl_zoo3.utils.ALGOS
    rl_zoo3.utils.ALGOS.clear()
    rl_zoo3.utils.ALGOS.update(saved)


# ------------------------------------------------------------------------------------- compare
@pytest.mark.parametrize("algo", REGISTERED)
def test_compare_takes_each_registry_algorithm_with_tabular_q_presets(algo, tmp_path):
    assert parse_algos(f"{algo},dqn") == (algo, "dqn")
    assert parse_timesteps(f"{algo}=2000,dqn=1000") == {algo: 2000, "dqn": 1000}
    assert is_tabular(algo)
    assert not is_tabular("dqn")
    label = TABULAR_ALGORITHMS[algo].__name__
    assert algorithm_label(algo) == label
    config = CompareConfig.create(ENV_ID, algos=(algo, "dqn"), seeds=1, out=tmp_path, quick=True)
    assert config.settings(algo) == tabular_q_settings(ENV_ID)
    specs = config.run_specs()
    assert [spec.tb_log_name for spec in specs] == [f"{label}_seed0", "DQN_seed0"]
    assert type(build_model(specs[0])) is TABULAR_ALGORITHMS[algo]


@pytest.mark.parametrize("algo", REGISTERED)
def test_compare_builds_each_algorithm_from_the_traced_preset(algo, tmp_path):
    # MountainCar's preset has trace_lambda 0.95: an algorithm without traces runs it without them.
    config = CompareConfig.create("MountainCar-v0", algos=(algo,), seeds=1, out=tmp_path, quick=True)
    settings = config.settings(algo)
    preset = tabular_q_settings("MountainCar-v0")
    assert preset["hyperparameters"]["trace_lambda"] == 0.95
    takes_traces = TABULAR_ALGORITHMS[algo].supports_traces
    assert ("trace_lambda" in settings["hyperparameters"]) is takes_traces
    assert {key: value for key, value in settings["hyperparameters"].items() if key != "trace_lambda"} == {
        key: value for key, value in preset["hyperparameters"].items() if key != "trace_lambda"
    }
    if algo == "dyna_q":  # the preset also tile-codes, which Dyna-Q refuses: its model needs states
        with pytest.raises(ValueError, match="DynaQ needs discrete states"):
            build_model(config.run_specs()[0])
        return
    model = build_model(config.run_specs()[0])
    assert type(model) is TABULAR_ALGORITHMS[algo]
    assert model.trace_lambda == (0.95 if takes_traces else 0.0)


def test_compare_refuses_an_unknown_algorithm_listing_the_registry(tmp_path):
    with pytest.raises(ValueError, match=r"--algos: unknown nope; choose from .*tabular_q.*dqn"):
        parse_algos("nope,dqn")
    with pytest.raises(ValueError, match="--timesteps: 'nope=5' is not ALGO=N"):
        parse_timesteps("nope=5")
    with pytest.raises(ValueError, match="--algos: unknown nope"):
        CompareConfig.create(ENV_ID, algos=("nope",), out=tmp_path)
    with pytest.raises(ValueError, match="unknown algorithm 'nope'"):
        algorithm_label("nope")


def test_compare_runs_a_newly_registered_algorithm_end_to_end(throwaway, tmp_path):
    # No DQN: two tabular algorithms side by side, without a ratio.
    config = CompareConfig.create(
        ENV_ID,
        algos=(THROWAWAY, "tabular_q"),
        seeds=1,
        timesteps={"*": 400},
        eval_freq=200,
        n_eval_episodes=2,
        final_eval_episodes=2,
        out=tmp_path,
        jobs=1,
    )
    specs = config.run_specs()
    outcomes = [execute_run(spec) for spec in specs]
    assert [outcome.status for outcome in outcomes] == ["finished", "finished"], outcomes
    assert throwaway.built == 1  # the spec of throwaway_q built a ThrowawayQ, tabular_q a TabularQ
    result = outcomes[0].result
    assert pathlib.Path(result["tensorboard"][0]).name == "ThrowawayQ_seed0_1"
    assert result["effective_hyperparameters"]["trace_lambda"] == 0.0  # TabularQ's fields recorded
    summary = build_summary(config, specs, {o.spec.run_id: o.result for o in outcomes}, [], "test")
    assert [entry["label"] for entry in summary["algorithms"].values()] == ["ThrowawayQ", "TabularQ"]
    assert summary["ratios"] is None
    assert render_markdown(summary).splitlines()[0] == f"# ThrowawayQ vs TabularQ on {ENV_ID}"


def test_the_ratio_column_names_the_first_tabular_algorithm(throwaway, tmp_path):
    from tabular_sb3.compare.markdown import results_table

    config = CompareConfig.create(ENV_ID, algos=("dqn", THROWAWAY), seeds=1, out=tmp_path, quick=True)
    summary = build_summary(config, config.run_specs(), {}, [], "test")
    assert summary["ratios"]["algo"] == THROWAWAY
    assert results_table(summary).splitlines()[0] == "|  | DQN | ThrowawayQ | ThrowawayQ / DQN |"


# ---------------------------------------------------------------------------------------- tune
@pytest.mark.parametrize("algo", REGISTERED)
def test_tune_records_the_algorithm_in_its_name_and_protocol(algo, tmp_path):
    config = tune.TuneConfig.create(ENV_ID, out=tmp_path, algo=algo)
    assert config.study_name == f"{algo}-{ENV_ID}"
    assert config.protocol()["algo"] == algo
    parsed = cli.tune_config(cli.build_parser().parse_args(["tune", ENV_ID, "--algo", algo]))
    assert parsed.algo == algo


@pytest.mark.parametrize("algo", REGISTERED)
def test_tune_runs_each_registry_algorithm_with_the_traces_it_takes(algo, tmp_path):
    algorithm = TABULAR_ALGORITHMS[algo]
    space = tune.SearchSpace.for_env("CartPole-v1", algo)
    assert space.trace_lambdas == (tune.TRACE_LAMBDAS if algorithm.supports_traces else (0.0,))
    config = tune.TuneConfig.create(
        ENV_ID, trials=2, out=tmp_path, timesteps=400, eval_freq=200, n_eval_episodes=2, seed=0, algo=algo
    )
    result = tune.run_tune(config)
    assert result.report["algorithm"] == algorithm.__name__
    assert result.report["trials"]["fail"] == 0
    if not algorithm.supports_traces:
        assert all(trial.params["trace_lambda"] == 0.0 for trial in result.study.trials)


def test_tune_defaults_to_tabular_q_and_refuses_an_unknown_algorithm(tmp_path):
    assert tune.TuneConfig.create(ENV_ID, out=tmp_path).algo == "tabular_q"
    with pytest.raises(ValueError, match="--algo: unknown tabular algorithm 'nope'"):
        tune.TuneConfig.create(ENV_ID, out=tmp_path, algo="nope")
    with pytest.raises(ValueError, match="--algo: an algorithm name must be a str"):
        tune.TuneConfig.create(ENV_ID, out=tmp_path, algo=3)


def test_tune_searches_a_newly_registered_algorithm(throwaway, tmp_path):
    config = tune.TuneConfig.create(
        ENV_ID,
        trials=1,
        out=tmp_path,
        timesteps=400,
        eval_freq=200,
        n_eval_episodes=2,
        seed=0,
        algo=THROWAWAY,
    )
    result = tune.run_tune(config)
    assert throwaway.built == 1  # the trial trained a ThrowawayQ
    report = json.loads(result.path.read_text())
    assert result.path.name == f"{THROWAWAY}-{ENV_ID}.best.json"
    assert (report["algo"], report["algorithm"], report["protocol"]["algo"]) == (
        THROWAWAY,
        "ThrowawayQ",
        THROWAWAY,
    )
    assert report["best"]["algo"] == THROWAWAY
    assert set(report["best"]["hyperparameters"]) >= {"learning_rate", "gamma", "trace_lambda"}
    assert "tabular_q" not in report["best"]  # the old key is TabularQ's only


def test_a_study_from_before_the_registry_is_tabular_qs(throwaway, tmp_path):
    import optuna

    old = tune.TuneConfig.create(ENV_ID, out=tmp_path, study_name="shared", timesteps=400, eval_freq=200)
    storage = tune.make_storage(old.storage)
    study = optuna.create_study(study_name="shared", storage=storage, direction="maximize")
    study.set_user_attr("protocol", {key: value for key, value in old.protocol().items() if key != "algo"})
    tune.open_study(old)  # TabularQ joins the study
    other = tune.TuneConfig.create(
        ENV_ID, out=tmp_path, study_name="shared", timesteps=400, eval_freq=200, algo=THROWAWAY
    )
    with pytest.raises(ValueError, match=r"algo 'tabular_q' \(this worker: 'throwaway_q'\)"):
        tune.open_study(other)


def test_an_algorithm_without_traces_is_searched_without_them(monkeypatch):
    import optuna

    monkeypatch.setitem(TABULAR_ALGORITHMS, "no_traces", NoTracesQ)
    space = tune.SearchSpace.for_env(ENV_ID, "no_traces")
    assert space.trace_lambdas == (0.0,)
    assert tune.SearchSpace.for_env(ENV_ID).trace_lambdas == tune.TRACE_LAMBDAS
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(5):
        assert space.sample(study.ask()).hyperparameters["trace_lambda"] == 0.0


# ----------------------------------------------------------------------------------------- zoo
@pytest.mark.parametrize("algo", REGISTERED)
def test_register_puts_each_registry_algorithm_in_rl_zoo3s_table(algo, zoo_table):
    zoo.register()
    registered = zoo_table[algo]
    assert registered is zoo.zoo_algorithm(algo)
    assert issubclass(registered, TABULAR_ALGORITHMS[algo])
    assert zoo.zoo_algorithm("tabular_q") is zoo.ZooTabularQ


@pytest.mark.parametrize("algo", REGISTERED)
def test_each_registry_algorithm_has_its_yml_of_tabular_qs_entries(algo):
    # tests/test_zoo.py checks tabular_q.yml against the presets; the others agree with it.
    with zoo.hyperparams_path() as path:
        expected = yaml.safe_load(path.read_text())
    if not TABULAR_ALGORITHMS[algo].supports_traces:
        expected = {
            env: {k: v for k, v in entry.items() if k != "trace_lambda"} for env, entry in expected.items()
        }
    with zoo.hyperparams_path(algo) as path:
        assert path.name == f"{algo}.yml"
        found = yaml.safe_load(path.read_text())
    # An algorithm's own constructor arguments (DynaQ's planning_steps) come on top of the entries;
    # one that needs discrete states (DynaQ) leaves out the tile-coded ones, and may add envs.
    own = {field.argument for field in TABULAR_ALGORITHMS[algo].extra_fields.values() if field.argument}
    tiled = {env for env, entry in expected.items() if "TileCoding" in str(entry.get("env_wrapper"))}
    kept = set(expected) - tiled if set(expected) - set(found) else set(expected)
    assert set(expected) - set(found) <= tiled
    assert {env: {k: v for k, v in found[env].items() if k not in own} for env in kept} == {
        env: expected[env] for env in kept
    }
    assert set(found) == set(expected) or own, "only an algorithm with arguments of its own adds envs"


def test_a_newly_registered_algorithm_goes_to_the_zoo_under_its_name(throwaway, zoo_table, tmp_path):
    zoo.register()
    registered = zoo_table[THROWAWAY]
    assert registered.__name__ == "ZooThrowawayQ"
    assert issubclass(registered, ThrowawayQ)
    with zoo.hyperparams_path(THROWAWAY) as path:
        assert path.name == "tabular_q.yml"  # no yml of its own: TabularQ's, as its presets are
    model = ThrowawayQ(ENV_ID, learning_rate=0.3, seed=0).learn(200)
    model.save(tmp_path / "model")
    # What rl-zoo3's enjoy passes: dropped, so the file's own step size is kept.
    custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    loaded = registered.load(tmp_path / "model", custom_objects=custom, q_init=5.0)
    assert type(loaded) is registered
    assert loaded.learning_rate == 0.3
    assert (loaded.q_table == model.q_table).all()


def test_the_zoo_refuses_an_unknown_algorithm_and_optimize_names_tune(throwaway, zoo_table, capsys):
    with pytest.raises(ValueError, match="unknown tabular algorithm 'nope'"):
        zoo.zoo_algorithm("nope")
    with pytest.raises(ValueError, match="unknown tabular algorithm 'nope'"), zoo.hyperparams_path("nope"):
        pass
    assert zoo.main(["train", "--algo", THROWAWAY, "--env", ENV_ID, "-optimize"]) == 2
    assert f"tabular-sb3 tune ENV_ID --algo {THROWAWAY}" in capsys.readouterr().err


@pytest.mark.parametrize("algo", REGISTERED)
def test_zoo_train_runs_each_registry_algorithm(algo, tmp_path):
    args = ["--algo", algo, "--env", ENV_ID, "-n", "500", "-f", "logs", "--eval-freq", "-1", "--seed", "0"]
    result = subprocess.run(
        [sys.executable, "-m", "tabular_sb3.zoo", "train", *args, "--log-interval", "-2"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert result.returncode == 0, result.stderr[-3000:]
    model = TABULAR_ALGORITHMS[algo].load(tmp_path / "logs" / algo / f"{ENV_ID}_1" / f"{ENV_ID}.zip")
    assert type(model) is TABULAR_ALGORITHMS[algo]
    assert model.num_timesteps == 500
