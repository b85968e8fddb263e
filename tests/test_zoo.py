"""The rl-zoo3 launcher: train, enjoy, record_video and the zoo's plots on TabularQ run folders; the
yml against the presets; the conversions the launcher makes between rl-zoo3 and TabularQ.

The end-to-end tests run ``python -m tabular_sb3.zoo`` in subprocesses, as users do, on tiny
budgets. Needs the zoo extra (rl-zoo3, seaborn): these tests fail, not skip, without it.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import pathlib
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.utils import LinearSchedule

from tabular_sb3 import TabularQ, zoo
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.schedules import ExponentialSchedule, PerVisitStepSize
from tabular_sb3.common.tabular.arguments import DEFAULTS as _DEFAULTS
from tabular_sb3.common.tile_coding import find_tile_coder
from tabular_sb3.common.wrappers import find_discretizer

ROOT = pathlib.Path(__file__).resolve().parent.parent
YML_ENVS = (
    "MountainCar-v0",
    "CartPole-v1",
    "Acrobot-v1",
    "FrozenLake-v1",
    "Taxi-v4",
    "CliffWalking-v1",
    "Blackjack-v1",
)
# Keys rl-zoo3 takes out of an entry before the rest goes to the algorithm's constructor.
ZOO_KEYS = {"n_timesteps", "env_wrapper", "env_kwargs", "callback", "n_envs"}
# What rl-zoo3 2.9.2's enjoy and record_video pass to ALGOS[algo].load.
ZOO_CUSTOM_OBJECTS = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}


def launch(*args: str, cwd: pathlib.Path, module: str = "tabular_sb3.zoo") -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={**os.environ, "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy"},
    )
    assert result.returncode == 0, (
        f"{module} {' '.join(args)} failed:\n{result.stdout[-3000:]}\n{result.stderr}"
    )
    return result


def yml() -> dict:
    with zoo.hyperparams_path() as path:
        return yaml.safe_load(path.read_text())


def test_the_zoo_extra_is_installed():
    # CI installs the zoo extra; without it, fail here with the reason rather than skip.
    for module in ("rl_zoo3", "seaborn"):
        assert importlib.util.find_spec(module) is not None, f'{module} is missing: pip install ".[zoo]"'


# ------------------------------------------------------------------------------ end to end


@pytest.fixture(scope="module")
def lake_run(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A FrozenLake run of 2000 steps, evaluated every 1000, in a zoo log folder."""
    cwd = tmp_path_factory.mktemp("zoo")
    launch(
        "train",
        "--algo",
        "tabular_q",
        "--env",
        "FrozenLake-v1",
        "-n",
        "2000",
        "-f",
        "logs",
        "--eval-freq",
        "1000",
        "--eval-episodes",
        "5",
        "--seed",
        "0",
        "--log-interval",
        "-2",
        cwd=cwd,
    )
    return cwd


def test_train_saves_tabular_q_models_where_the_zoo_looks(lake_run):
    run = lake_run / "logs" / "tabular_q" / "FrozenLake-v1_1"
    assert (run / "FrozenLake-v1.zip").is_file()  # save(".../FrozenLake-v1") appended .zip
    assert (run / "best_model.zip").is_file()
    assert (run / "FrozenLake-v1" / "config.yml").is_file()
    for path in (run / "FrozenLake-v1.zip", run / "best_model.zip", run / "FrozenLake-v1"):
        model = TabularQ.load(path)  # a plain TabularQ file; the last one sits beside a folder of its name
        assert model.q_table.shape == (16, 4)
    model = TabularQ.load(run / "FrozenLake-v1.zip")
    assert model.num_timesteps == 2000
    assert model.seed == 0
    # The package's yml, not rl-zoo3's defaults.
    assert (model.learning_rate, model.gamma, model.exploration_fraction) == (0.1, 0.99, 0.3)
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [1000, 2000]


def test_enjoy_runs_the_saved_model(lake_run):
    args = ["--algo", "tabular_q", "--env", "FrozenLake-v1", "-f", "logs", "--no-render", "-n", "200"]
    result = launch("enjoy", *args, cwd=lake_run)
    assert "FrozenLake-v1_1/FrozenLake-v1.zip" in result.stdout
    assert "Mean reward" in result.stdout  # episodes of at most 100 steps ended within 200


# Both of rl-zoo3's plot scripts in one interpreter (they parse sys.argv), to start Python once.
PLOTS = """
import sys
from rl_zoo3.plots import all_plots, plot_train

run = ["-a", "tabular_q", "-e", "FrozenLake-v1", "-f", "logs"]
sys.argv = ["plot_train", *run, "-w", "10"]
plot_train()
sys.argv = ["all_plots", *run, "--no-display", "-o", "results"]
all_plots()
"""


def test_the_zoo_plots_read_the_run_folder(lake_run):
    result = subprocess.run(
        [sys.executable, "-c", PLOTS],
        cwd=lake_run,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert result.returncode == 0, result.stderr
    assert "|FrozenLake-v1|" in result.stdout.replace(" ", "")  # all_plots' table has a row for the env
    assert (lake_run / "results.pkl").is_file()


def test_mountain_car_trains_its_tile_coder_records_a_video_and_continues(tmp_path):
    common = ["--algo", "tabular_q", "--env", "MountainCar-v0", "-f", "logs"]
    launch(
        "train",
        *common,
        "-n",
        "2000",
        "--eval-freq",
        "-1",
        "--seed",
        "1",
        "--log-interval",
        "-2",
        cwd=tmp_path,
    )
    first = tmp_path / "logs" / "tabular_q" / "MountainCar-v0_1" / "MountainCar-v0.zip"
    model = TabularQ.load(first)
    preset = get_preset("MountainCar-v0")
    assert model.tile_coder.config() == preset.env_spec().tile_coding
    # From the yml's mapping:
    assert model.learning_rate == PerVisitStepSize(0.5, power=1.0, floor=0.05, offset=500)
    assert model.trace_lambda == 0.95

    launch("record_video", *common, "-n", "20", "-o", "videos", cwd=tmp_path)
    assert list((tmp_path / "videos").glob("*.mp4"))

    launch(
        "train",
        *common,
        "-n",
        "500",
        "-i",
        str(first),
        "--eval-freq",
        "-1",
        "--log-interval",
        "-2",
        cwd=tmp_path,
    )
    resumed = TabularQ.load(tmp_path / "logs" / "tabular_q" / "MountainCar-v0_2" / "MountainCar-v0.zip")
    # The table was loaded and learned on: 8 tilings x (2000 + 500) steps of visits.
    assert int(resumed.policy.visits.sum()) == 8 * 2500


# ------------------------------------------------------------------------------ the yml


def test_the_yml_covers_the_classic_control_and_toy_text_envs():
    assert set(yml()) == set(YML_ENVS)


@pytest.mark.parametrize("env_id", YML_ENVS)
def test_the_yml_mirrors_the_default_preset(env_id):
    from rl_zoo3.utils import get_callback_list, get_wrapper_class

    entry = yml()[env_id]
    preset = get_preset(env_id)
    spec = preset.env_spec()
    assert entry["policy"] == "TabularPolicy"
    assert isinstance(entry["n_timesteps"], int)
    # The hyperparameters TabularQ ends up with are the preset's.
    given = {key: value for key, value in entry.items() if key not in ZOO_KEYS | {"policy"}}
    given["learning_rate"] = zoo.learning_rate_from_yml(given["learning_rate"])
    assert {**_DEFAULTS, **given} == {**_DEFAULTS, **preset.hyperparameters}
    # rl-zoo3 builds the env from env_kwargs and env_wrapper: it is the preset's env.
    env = gym.make(env_id, **entry.get("env_kwargs", {}))
    wrap = get_wrapper_class(entry)
    env = wrap(env) if wrap is not None else env
    made = spec.make_env()
    assert env.observation_space == made.observation_space
    assert env.spec.max_episode_steps == made.spec.max_episode_steps
    assert find_discretizer(env) == find_discretizer(made)
    assert find_tile_coder(env) == find_tile_coder(made)
    assert (find_discretizer(env) is None) == (spec.discretizer is None)
    assert (find_tile_coder(env) is None) == (spec.tile_coding is None)
    # Everything else goes to the constructor, which accepts it; the callbacks can be built.
    TabularQ(env, **given)
    get_callback_list(entry)


# ------------------------------------------------------------------------------ conversions


def test_learning_rates_the_yml_can_write():
    assert zoo.learning_rate_from_yml(0.5) == 0.5
    assert zoo.learning_rate_from_yml(1) == 1.0
    linear = zoo.learning_rate_from_yml("lin_0.4")
    assert isinstance(linear, LinearSchedule)  # SB3's, which the model file stores
    # rl-zoo3's "lin_0.4" is progress_remaining * 0.4.
    assert [linear(p) for p in (1.0, 0.5, 0.0)] == pytest.approx([0.4, 0.2, 0.0])
    assert zoo.learning_rate_from_yml(
        {"ExponentialSchedule": {"start": 0.5, "end": 0.05}}
    ) == ExponentialSchedule(0.5, 0.05)
    assert zoo.learning_rate_from_yml({"PerVisitStepSize": {"initial": 0.5}}) == PerVisitStepSize(0.5)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("const_0.5", "is not 'lin_X'"),
        ("lin_fast", "is not 'lin_X'"),
        ("lin_-0.1", "is not 'lin_X'"),
        ({"os.system": {"command": "true"}}, "must be a number, 'lin_X' or a mapping"),  # never imported
        ({"PerVisitStepSize": {"initial": 2.0}}, r"PerVisitStepSize\(\{'initial': 2.0\}\) is invalid"),
        ({"PerVisitStepSize": {"speed": 1}}, "is invalid"),
        (
            {"LinearSchedule": {"start": 0.5, "end": 0.0, "end_fraction": 0.0}},
            "end_fraction must be positive",
        ),
        ({"PerVisitStepSize": {"initial": 0.5}, "ExponentialSchedule": {}}, "a mapping of one"),
        (True, "must be a number"),
    ],
)
def test_other_learning_rates_are_refused_naming_the_forms(value, message):
    with pytest.raises(ValueError, match=message):
        zoo.learning_rate_from_yml(value)


def test_rl_zoo3s_own_schedule_is_one_tabular_q_cannot_save():
    # Why the launcher converts "lin_X" itself.
    from rl_zoo3.utils import SimpleLinearSchedule

    with pytest.raises(TypeError, match="learning_rate must be"):
        TabularQ("FrozenLake-v1", learning_rate=SimpleLinearSchedule(0.5))


def test_zoo_load_takes_what_rl_zoo3_passes(tmp_path):
    model = TabularQ("FrozenLake-v1", learning_rate=0.3, seed=0).learn(500)
    model.save(tmp_path / "model")
    # A step size of 0 is allowed (as a schedule may end there), so rl-zoo's 0.0 loads as SB3 does.
    assert TabularQ.load(tmp_path / "model", custom_objects=ZOO_CUSTOM_OBJECTS).learning_rate == 0.0
    with pytest.raises(TypeError, match="q_init"):
        TabularQ.load(tmp_path / "model", q_init=0.0)
    loaded = zoo.ZooTabularQ.load(
        tmp_path / "model", custom_objects=ZOO_CUSTOM_OBJECTS, device="auto", seed=0
    )
    assert loaded.learning_rate == 0.3  # the file's own
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    resumed = zoo.ZooTabularQ.load(tmp_path / "model", q_init=5.0, gamma=0.9)
    assert resumed.gamma == 0.9
    np.testing.assert_array_equal(resumed.q_table, model.q_table)  # q_init did not reset the table


def test_register_puts_tabular_q_in_the_table_every_zoo_script_reads(monkeypatch):
    import rl_zoo3
    import rl_zoo3.utils

    monkeypatch.delitem(rl_zoo3.utils.ALGOS, zoo.ALGO, raising=False)
    zoo.register()
    assert rl_zoo3.ALGOS is rl_zoo3.utils.ALGOS
    assert rl_zoo3.ALGOS[zoo.ALGO] is zoo.ZooTabularQ
    assert issubclass(zoo.ZooTabularQ, TabularQ)
    monkeypatch.delitem(rl_zoo3.utils.ALGOS, zoo.ALGO)


def test_the_launchers_manager_converts_the_yml_and_gives_the_eval_env_its_time_limit(tmp_path):
    manager_class = zoo._experiment_manager_class()
    managers = {}
    with zoo.hyperparams_path() as path:
        for env_id in ("CliffWalking-v1", "MountainCar-v0"):
            manager = manager_class(argparse.Namespace(), zoo.ALGO, env_id, str(tmp_path), config=str(path))
            hyperparams, _ = manager.read_hyperparameters()
            processed, *_ = manager._preprocess_hyperparams(hyperparams)
            assert processed["learning_rate"] == get_preset(env_id).hyperparameters["learning_rate"]
            managers[env_id] = manager
    cliff = managers["CliffWalking-v1"]
    assert cliff.eval_env_kwargs == cliff.env_kwargs == {"max_episode_steps": 200}
    # Without it, a greedy evaluation on CliffWalking could loop forever.
    assert cliff.create_envs(1, eval_env=True).get_attr("spec")[0].max_episode_steps == 200


# ------------------------------------------------------------------------------ the command


def test_optimize_is_refused_naming_tune(capsys, monkeypatch):
    import rl_zoo3.utils

    monkeypatch.delitem(rl_zoo3.utils.ALGOS, zoo.ALGO, raising=False)
    assert zoo.main(["train", "--algo", "tabular_q", "--env", "FrozenLake-v1", "-optimize"]) == 2
    assert "tabular-sb3 tune" in capsys.readouterr().err
    monkeypatch.delitem(rl_zoo3.utils.ALGOS, zoo.ALGO)


def test_without_rl_zoo3_the_error_names_the_extra(monkeypatch, capsys):
    for name in [name for name in sys.modules if name == "rl_zoo3" or name.startswith("rl_zoo3.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rl_zoo3", None)  # import rl_zoo3 now raises ImportError
    assert zoo.main(["enjoy", "--algo", "tabular_q", "--env", "FrozenLake-v1"]) == 2
    err = capsys.readouterr().err
    assert "'zoo' extra" in err
    assert 'pip install "tabular-sb3[zoo]"' in err


def test_usage_and_unknown_scripts(capsys):
    assert zoo.main([]) == 2
    assert zoo.main(["--help"]) == 0
    assert "train,enjoy,record_video" in capsys.readouterr().out
    assert zoo.main(["optimize"]) == 2
    assert "unknown script 'optimize'" in capsys.readouterr().err


def test_pyproject_declares_the_extras_and_ships_the_yml():
    text = (ROOT / "pyproject.toml").read_text()
    zoo_extra = re.search(r"^zoo = \[(.*?)\]", text, re.MULTILINE | re.DOTALL)
    tune_extra = re.search(r"^tune = \[(.*?)\]", text, re.MULTILINE | re.DOTALL)
    assert zoo_extra is not None
    assert tune_extra is not None
    assert '"rl_zoo3' in zoo_extra.group(1)
    assert '"seaborn' in zoo_extra.group(1)  # rl-zoo3's plots import it
    assert '"requests' in zoo_extra.group(1)  # rl-zoo3's enjoy imports it (load_from_hub), undeclared
    assert '"optuna' in tune_extra.group(1)
    assert '"hyperparams/*.yml"' in text
    readme = (ROOT / "README.md").read_text()
    # The test command (.ci/run) installs them.
    test_extras = re.search(r'pip install "\.\[([a-z,]+)\]" && ruff', readme)
    assert test_extras is not None
    assert {"test", "zoo", "tune"} <= set(test_extras.group(1).split(","))
