"""Logging: DQN's keys, DQN's split between TensorBoard and stdout, and SB3's run naming."""

from __future__ import annotations

import pathlib
from collections import deque

import numpy as np
import pytest
from conftest import TinyChain
from gymnasium.wrappers import TimeLimit
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import safe_mean
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from tabular_sb3 import DoubleQ, DynaQ, TabularQ, TabularSARSA
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tabular.logs import buffer_mean
from tabular_sb3.common.tabular.td_write import LOSS_BLOCK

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


class _RolloutRates(BaseCallback):
    """The ``train/learning_rate`` recorded at each rollout end (DQN's timing)."""

    def __init__(self) -> None:
        super().__init__()
        self.rates: list[float] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.rates.append(self.model.logger.name_to_value["train/learning_rate"])


@pytest.mark.parametrize("algo", [TabularQ, TabularSARSA, DoubleQ])
def test_per_visit_learning_rate_logs_the_mean_step_size_applied(algo):
    step_size = PerVisitStepSize(0.5, power=1.0)
    model = algo(TinyChain(), learning_rate=step_size, exploration_initial_eps=0.0, exploration_final_eps=0.0)
    model.set_parameters(
        {"policy": {"q_table": np.array([[0.2, 0.1], [0.0, 0.3], [0.0, 0.0]])}}, exact_match=False
    )
    if isinstance(model, DoubleQ):
        model.q_table_a[...] = model.q_table_b[...] = model.q_table
    rates = _RolloutRates()
    model.learn(200, callback=rates, log_interval=None)
    assert len(rates.rates) > 3
    # Recomputed from the visit counts: an episode of n greedy steps applies at(count) at each step.
    visits = model.policy.visits
    assert rates.rates[-1] < rates.rates[0] <= step_size.at(1)
    assert rates.rates[-1] >= step_size.at(int(visits.max()))
    if algo is TabularQ:  # by hand: three first visits, then two second visits (see test_tabular_q)
        assert rates.rates[:2] == [step_size.at(1), step_size.at(2)]


class _WaitingErrors(BaseCallback):
    """The most TD errors seen waiting for the loss log, at any step."""

    def __init__(self) -> None:
        super().__init__()
        self.most = 0

    def _on_step(self) -> bool:
        self.most = max(self.most, len(self.model._td_stats.pending))
        return True


@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("algo", [TabularQ, TabularSARSA, DoubleQ, DynaQ])
def test_the_td_errors_wait_a_block_at_most_and_each_counts_once(algo, n_envs):
    """The SB3 path sums the errors' losses a block at a time: the waiting list stays bounded, and
    every TD error of a (real or planned) update is counted once in train/loss."""
    kwargs = {"planning_steps": 2} if algo is DynaQ else {}
    env = make_vec_env(lambda: TimeLimit(TinyChain(), max_episode_steps=50_000), n_envs=n_envs)
    model, waiting = algo(env, seed=0, **kwargs), _WaitingErrors()
    model.learn(3 * LOSS_BLOCK, callback=waiting, log_interval=None)
    assert LOSS_BLOCK // 2 <= waiting.most < LOSS_BLOCK + n_envs * (1 + kwargs.get("planning_steps", 0))
    stats = model._td_stats
    waiting_for_sarsa = sum(t is not None for t in model._pending_updates or [])
    assert stats.count + len(stats.pending) + waiting_for_sarsa == model._n_updates


def test_a_constant_learning_rate_is_logged_as_it_is():
    model = TabularQ(TinyChain(), learning_rate=0.3).learn(50, log_interval=None)
    assert model.logger.name_to_value["train/learning_rate"] == 0.3


@pytest.mark.parametrize("length", [1, 2, 7, 8, 9, 64, 100])
@pytest.mark.parametrize("key", ["r", "l"])
def test_the_logged_episode_means_are_sb3_safe_means_bit_for_bit(length, key):
    rng = np.random.default_rng(length)
    rewards = np.round(rng.normal(-50.0, 30.0, length) * rng.choice([1e-3, 1.0, 1e5], length), 6)
    lengths = rng.integers(1, 500, length)
    buffer = deque({"r": float(r), "l": int(n), "t": 0.0} for r, n in zip(rewards, lengths, strict=True))
    assert buffer_mean(buffer, key) == safe_mean([info[key] for info in buffer])


def test_dump_logs_records_the_episode_buffer_means(monkeypatch):
    model = TabularQ("CliffWalking-v1", seed=0).learn(3_000, log_interval=None)
    recorded: dict = {}
    record = lambda key, value, exclude=None: recorded.update({key: value})  # noqa: E731
    monkeypatch.setattr(model.logger, "record", record)
    monkeypatch.setattr(model.logger, "dump", lambda step=0: None)
    model.dump_logs()
    infos = list(model.ep_info_buffer)
    assert len(infos) > 10
    assert recorded["rollout/ep_rew_mean"] == safe_mean([info["r"] for info in infos])
    assert recorded["rollout/ep_len_mean"] == safe_mean([info["l"] for info in infos])
