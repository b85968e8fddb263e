"""Logging: DQN's keys, DQN's split between TensorBoard and stdout, and SB3's run naming."""

from __future__ import annotations

import pathlib

import pytest
from conftest import TinyChain
from gymnasium.wrappers import TimeLimit
from stable_baselines3 import DQN
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from tabular_sb3 import TabularQ

TENSORBOARD_KEYS = {
    "rollout/ep_rew_mean",
    "rollout/ep_len_mean",
    "rollout/exploration_rate",
    "time/fps",
    "train/learning_rate",
    "train/loss",
}
STDOUT_ONLY_KEYS = {"time/episodes", "time/total_timesteps", "train/n_updates"}


def _scalar_tags(run_dir: pathlib.Path) -> set[str]:
    accumulator = EventAccumulator(str(run_dir))
    accumulator.Reload()
    return set(accumulator.Tags()["scalars"])


def _chain():
    return TimeLimit(TinyChain(), max_episode_steps=10)


@pytest.mark.parametrize(
    ("make_model", "run_name"),
    [
        (lambda log: TabularQ(_chain(), tensorboard_log=log, verbose=1, seed=0), "TabularQ_1"),
        (
            lambda log: DQN(
                "MlpPolicy", _chain(), learning_starts=20, tensorboard_log=log, verbose=1, seed=0
            ),
            "DQN_1",
        ),
    ],
    ids=["tabular_q", "dqn"],
)
def test_tensorboard_has_dqn_keys_and_stdout_has_the_rest(make_model, run_name, tmp_path, capsys):
    model = make_model(str(tmp_path))
    model.learn(400, log_interval=4)
    tags = _scalar_tags(tmp_path / run_name)
    assert tags >= TENSORBOARD_KEYS
    assert not (STDOUT_ONLY_KEYS & tags)
    printed = capsys.readouterr().out
    for key in STDOUT_ONLY_KEYS:
        assert key.split("/")[1] in printed


def test_tabular_extras_and_a_new_run_per_learn_call(tmp_path):
    model = TabularQ(_chain(), tensorboard_log=str(tmp_path), seed=0)
    model.learn(200)
    model.learn(200)
    assert (tmp_path / "TabularQ_1").is_dir()
    assert (tmp_path / "TabularQ_2").is_dir()
    assert "tabular/visited_fraction" in _scalar_tags(tmp_path / "TabularQ_1")
    model.learn(200, reset_num_timesteps=False)
    assert not (tmp_path / "TabularQ_3").exists()  # continuing keeps the same run, as in SB3
