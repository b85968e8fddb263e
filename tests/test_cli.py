"""The tabular-sb3 command line and the compare configuration, without training anything."""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from tabular_sb3 import cli
from tabular_sb3.compare import extras, stats
from tabular_sb3.compare.config import QUICK, SOLVED_THRESHOLDS, CompareConfig
from tabular_sb3.compare.options import default_out, parse_timesteps
from tabular_sb3.compare.settings import dqn_settings, zoo_entry
from tabular_sb3.extras import MissingExtraError


def config_of(*args: str) -> CompareConfig:
    """The configuration ``tabular-sb3 compare ARGS`` would run."""
    return cli.compare_config(cli.build_parser().parse_args(["compare", *args]))


# ------------------------------------------------------------------------------- the command


def test_python_m_and_help_list_the_compare_command():
    result = subprocess.run(
        [sys.executable, "-m", "tabular_sb3", "--help"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    assert "compare" in result.stdout


def test_the_console_script_is_declared():
    text = (pathlib.Path(__file__).resolve().parent.parent / "pyproject.toml").read_text()
    assert 'tabular-sb3 = "tabular_sb3.cli:main"' in text
    assert '"scipy>=' in text and '"matplotlib>=' in text  # noqa: PT018


def test_a_subcommand_is_one_add_function():
    assert cli.add_compare_parser in cli.SUBCOMMANDS
    parser = argparse.ArgumentParser()
    sub = cli.add_compare_parser(parser.add_subparsers())
    assert sub.prog.endswith("compare")
    assert parser.parse_args(["compare", "CartPole-v1"]).handler is not None


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algos", "tabular_q,ppo"], "--algos: unknown ppo"),
        (["--algos", "dqn,dqn"], "--algos names an algorithm twice"),
        (["--timesteps", "many"], "--timesteps must be a positive integer"),
        (["--timesteps", "1e400"], "--timesteps must be a positive integer"),
        (["--timesteps", "sac=5"], "is not ALGO=N"),
        (["--timesteps", "dqn=0"], "--timesteps dqn must be a positive integer"),
        (["--timesteps", "dqn=2000", "--algos", "tabular_q"], "which --algos leaves out"),
        (["--seeds", "0"], "--seeds must be a positive integer"),
        (["--eval-freq", "0"], "--eval-freq must be a positive integer"),
        (["--timesteps", "1000", "--eval-freq", "5000"], "--eval-freq 5000 exceeds"),
        (["--jobs", "-1"], "--jobs must be a positive integer"),
        (["--threshold", "nan"], "--threshold must be finite"),
        (["--backend", "dask"], "--backend: unknown 'dask'; choose from local, ray"),
        (["--address", "auto"], "--address names a Ray cluster: it needs --backend ray, not local"),
    ],
)
def test_bad_arguments_are_argparse_errors_naming_the_argument(args, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["compare", "CartPole-v1", *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        # A trillion seeds would be planned one by one before the first run: the command hung.
        (["CartPole-v1", "--seeds", "1000000000000"], "--seeds must be at most 1,000, got 1,000,000,000,000"),
        (["CartPole-v1", "--seeds", "1001"], "--seeds must be at most 1,000"),
        # Every run would start, then fail: no algorithm of compare takes Box actions.
        (
            ["Pendulum-v1", "--algos", "tabular_q"],
            "--algos tabular_q: each needs a Discrete action space, and Pendulum-v1 has Box",
        ),
        (["Pendulum-v1"], "each needs a Discrete action space, and Pendulum-v1 has Box"),
    ],
)
def test_compare_refuses_before_any_run(args, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["compare", *args, "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("algos", ["dyna_q", "tabular_q,dyna_q"])
def test_compare_refuses_an_algorithm_that_refuses_the_env_before_any_run(algos, capsys, tmp_path):
    # MountainCar's preset tile-codes it, which Dyna-Q refuses: each of its runs would fail alike.
    out = tmp_path / "out"
    assert cli.main(["compare", "MountainCar-v0", "--algos", algos, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--algos dyna_q: it cannot learn MountainCar-v0 here:" in err
    assert "tile" in err
    assert not (out / "runs").exists()
    assert not (out / "summary.md").exists()


def test_an_unknown_env_id_is_refused_before_any_run(capsys, tmp_path):
    with pytest.raises(SystemExit):
        cli.main(["compare", "NoSuchEnv-v0", "--out", str(tmp_path)])
    assert "ENV_ID 'NoSuchEnv-v0'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("out", "message"),
    [
        ("", "--out must not be empty"),
        (" ", "--out must not be empty"),
        ("{file}", "is a file: give a folder"),
        ("{file}/below", "lies below {file}, which is a file"),
        pytest.param(
            "/proc/no-such-folder",
            "--out '/proc/no-such-folder': cannot write in /proc",
            marks=pytest.mark.skipif(not pathlib.Path("/proc").is_dir(), reason="Linux's /proc"),
        ),
    ],
)
def test_an_unusable_out_is_refused_in_one_line_before_any_run(tmp_path, capsys, out, message):
    file = tmp_path / "a-file"
    file.write_text("not a folder")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["compare", "CartPole-v1", "--quick", "--out", out.format(file=file)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message.format(file=file) in err[-1]
    assert "Traceback" not in "\n".join(err)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["a-file"]  # nothing left behind


def test_an_out_that_can_be_made_is_accepted_and_not_yet_made(tmp_path):
    config = config_of("CartPole-v1", "--out", str(tmp_path / "new" / "folder"))
    assert config.out == tmp_path / "new" / "folder"
    assert list(tmp_path.iterdir()) == []  # the probe left nothing


# ----------------------------------------------------------------------------- configuration


def test_defaults_are_the_zoo_budget_and_the_full_protocol():
    config = config_of("MountainCar-v0")
    assert config.algos == ("tabular_q", "dqn")
    assert config.timesteps == {"tabular_q": 120_000, "dqn": 120_000}
    assert (config.seeds, config.eval_freq, config.n_eval_episodes, config.final_eval_episodes) == (
        5,
        5000,
        20,
        100,
    )
    assert config.threshold == -110.0
    assert config.out == pathlib.Path("runs/compare/MountainCar-v0")
    assert config.jobs >= 1
    assert not config.quick
    assert (config.backend, config.address) == ("local", None)


def test_the_ray_backend_takes_the_cluster_address():
    config = config_of("CartPole-v1", "--backend", "ray", "--address", "head-node:6379", "--jobs", "8")
    assert (config.backend, config.address, config.jobs) == ("ray", "head-node:6379", 8)
    assert config_of("CartPole-v1", "--backend", "ray").address is None  # a local instance


def test_quick_sets_its_documented_budgets_and_given_options_win(capsys):
    config = config_of("MountainCar-v0", "--quick")
    assert config.quick
    assert config.seeds == QUICK["seeds"] == 2
    assert config.timesteps == {"tabular_q": 10_000, "dqn": 10_000}
    assert (config.eval_freq, config.n_eval_episodes, config.final_eval_episodes) == (2000, 5, 20)
    given = config_of("MountainCar-v0", "--quick", "--seeds", "3", "--timesteps", "dqn=4000")
    assert given.seeds == 3
    assert given.timesteps == {"tabular_q": 10_000, "dqn": 4_000}
    with pytest.raises(SystemExit):
        cli.main(["compare", "--help"])
    assert "2 seeds, 10000 steps" in " ".join(capsys.readouterr().out.split())  # as the help says


def test_timesteps_per_algorithm_fall_back_to_the_default():
    config = config_of("CartPole-v1", "--timesteps", "dqn=2000", "--eval-freq", "1000")
    assert config.timesteps == {"tabular_q": 50_000, "dqn": 2_000}
    assert config_of("CartPole-v1", "--timesteps", "7000").timesteps == {"tabular_q": 7_000, "dqn": 7_000}
    assert config_of("FrozenLake-v1").timesteps == {"tabular_q": 100_000, "dqn": 100_000}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("50000", {"*": 50_000}),
        ("1.2e5", {"*": 120_000}),
        ("120_000", {"*": 120_000}),
        ("tabular_q=300000,dqn=120000", {"tabular_q": 300_000, "dqn": 120_000}),
        ("dqn=2000", {"dqn": 2_000}),
    ],
)
def test_parse_timesteps(text, expected):
    assert parse_timesteps(text) == expected


def test_thresholds_are_gymnasiums_reward_thresholds():
    for env_id, threshold in SOLVED_THRESHOLDS.items():
        assert gym.spec(env_id).reward_threshold == threshold
    assert config_of("FrozenLake-v1").threshold is None
    assert config_of("FrozenLake-v1", "--threshold", "0.5").threshold_source == "--threshold"


def test_zoo_hyperparameters_are_rl_zoos():
    mountain_car = zoo_entry("MountainCar-v0")
    assert mountain_car["n_timesteps"] == 120_000
    assert mountain_car["hyperparameters"] == {
        "learning_rate": 4e-3,
        "batch_size": 128,
        "buffer_size": 10_000,
        "learning_starts": 1000,
        "gamma": 0.98,
        "target_update_interval": 600,
        "train_freq": 16,
        "gradient_steps": 8,
        "exploration_fraction": 0.2,
        "exploration_final_eps": 0.07,
        "policy_kwargs": {"net_arch": [256, 256]},
    }
    cartpole = zoo_entry("CartPole-v1")
    assert cartpole["n_timesteps"] == 50_000
    assert cartpole["hyperparameters"]["target_update_interval"] == 10
    assert cartpole["hyperparameters"]["gradient_steps"] == 128
    assert zoo_entry("FrozenLake-v1") is None
    assert "defaults" in dqn_settings("FrozenLake-v1")["source"]
    assert dqn_settings("FrozenLake-v1")["hyperparameters"] == {}


def test_the_run_key_covers_what_changes_a_result_and_not_the_folder():
    specs = config_of("CartPole-v1", "--seeds", "2", "--out", "a").run_specs()
    assert len({spec.key for spec in specs}) == 4
    spec = specs[-1]
    assert dataclasses.replace(spec, out="elsewhere").key == spec.key
    tuned = dict(spec.settings, hyperparameters={**spec.settings["hyperparameters"], "gamma": 0.9})
    for changed in (
        dataclasses.replace(spec, settings=tuned),
        dataclasses.replace(spec, timesteps=spec.timesteps + 1),
        dataclasses.replace(spec, n_eval_episodes=3),
        dataclasses.replace(spec, versions={**spec.versions, "stable_baselines3": "0"}),
    ):
        assert changed.key != spec.key
    assert spec.run_dir == pathlib.Path("a") / "runs" / f"dqn_seed1_{spec.key}"
    assert type(spec).from_json(spec.to_json()) == spec


def test_default_out_is_a_safe_folder_name():
    assert default_out("module:Env-v0") == pathlib.Path("runs/compare/module_Env-v0")


# --------------------------------------------------------------------------------- statistics


def test_iqm_cuts_a_quarter_at_each_end_from_four_seeds_on():
    assert stats.iqm([1.0, 2.0, 3.0, 4.0, 100.0]) == pytest.approx(3.0)
    assert stats.iqm([1.0, 2.0, 9.0]) == pytest.approx(4.0)  # 3 seeds: the plain mean
    summary = stats.iqm_summary([1.0, 2.0, 3.0, 4.0, 100.0])
    assert summary["ci_low"] <= summary["iqm"] <= summary["ci_high"]
    assert stats.iqm_summary([5.0])["ci_low"] is None  # no interval from one seed


def test_median_of_steps_counts_unreached_seeds_as_infinite():
    summary = stats.median_summary([3000.0, 5000.0, math.inf, 7000.0, math.inf])
    assert summary["median"] == 7000.0
    assert summary["reached"] == 3
    assert summary["ci_low"] <= 7000.0
    assert summary["ci_high"] == math.inf
    assert stats.median_summary([1000.0, math.inf])["median"] == math.inf


def test_first_reaching_is_the_callbacks_solved_at_rule():
    history = [
        {"timestep": 1000, "train_time": 1.0, "mean_reward": -150.0},
        {"timestep": 2000, "train_time": 2.0, "mean_reward": -110.0},
        {"timestep": 3000, "train_time": 3.0, "mean_reward": -100.0},
    ]
    assert stats.first_reaching(history, -110.0, "timestep") == 2000.0
    assert stats.first_reaching(history, -110.0, "train_time") == 2.0
    assert stats.first_reaching(history, -50.0, "timestep") == math.inf


def test_ratio_is_none_when_a_side_is_missing_or_infinite():
    assert stats.ratio(6.0, 3.0) == 2.0
    assert stats.ratio(math.inf, 3.0) is None
    assert stats.ratio(None, 3.0) is None
    assert stats.ratio(1.0, 0.0) is None


def test_mean_band_brackets_the_mean():
    values = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 5.0], [2.0, 2.0, 4.0]])
    mean, low, high = stats.mean_band(values)
    np.testing.assert_allclose(mean, [2.0, 2.0, 4.0])
    assert np.all(low <= mean)
    assert np.all(mean <= high)


# -------------------------------------------------------------------------------- the extra


def test_the_core_package_imports_neither_scipy_nor_matplotlib_nor_ray():
    script = (
        "import sys\n"
        # Any import of them fails.
        "sys.modules['scipy'] = None; sys.modules['matplotlib'] = None; sys.modules['ray'] = None\n"
        "import tabular_sb3, tabular_sb3.cli, tabular_sb3.common.callbacks, tabular_sb3.compare\n"
        "from tabular_sb3.compare import BACKENDS, MissingExtraError, extras\n"
        "assert sorted(BACKENDS) == ['local', 'ray']\n"
        "try:\n"
        "    extras.check_extra()\n"
        "except MissingExtraError as error:\n"
        "    print(error)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert 'pip install "tabular-sb3[compare]"' in result.stdout


def test_a_missing_extra_stops_the_command_before_training(monkeypatch, tmp_path, capsys):
    def missing(name, extra="compare"):
        raise MissingExtraError(f"tabular-sb3 compare needs {name}: {extras.INSTALL_HINT}")

    monkeypatch.setattr(extras, "require", missing)
    code = cli.main(["compare", "CartPole-v1", "--out", str(tmp_path / "out")])
    assert code == 2
    assert extras.INSTALL_HINT in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_ray_backend_without_ray_says_which_extra_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # any import of ray fails
    code = cli.main(["compare", "CartPole-v1", "--backend", "ray", "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err
    assert "needs ray (missing module: ray), from the 'ray' extra" in err
    assert 'pip install "tabular-sb3[ray]"' in err
    assert not (tmp_path / "out").exists()  # stopped before any training
