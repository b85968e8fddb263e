"""EpsilonScheduleCallback and PeriodicEvalCallback, on TabularQ and on SB3's DQN alike."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from conftest import ThreeStepEpisodes
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import ConstantSchedule

from tabular_sb3 import TabularQ
from tabular_sb3.common.callbacks import EpsilonScheduleCallback
from tabular_sb3.common.eval_callback import PeriodicEvalCallback

ALGOS = ["tabular_q", "dqn"]


def build(algo: str, env, seed: int = 0):
    if algo == "tabular_q":
        return TabularQ(env, seed=seed)
    # A small DQN: the callbacks do not depend on how well it learns.
    return DQN("MlpPolicy", env, learning_starts=50, buffer_size=2_000, train_freq=16, seed=seed)


class EpsilonRecorder(BaseCallback):
    """Records, at each step, the epsilon the model used to choose this step's action."""

    def __init__(self) -> None:
        super().__init__()
        self.rates: list[float] = []
        self.episodes: list[int] = []

    def _on_step(self) -> bool:
        self.rates.append(float(self.model.exploration_rate))
        self.episodes.append(int(self.model._episode_num))
        return True


# ---------------------------------------------------------------- EpsilonScheduleCallback


@pytest.mark.parametrize("algo", ALGOS)
def test_epsilon_follows_a_timestep_schedule_and_ends_at_final(algo):
    model = build(algo, "CartPole-v1")
    recorder = EpsilonRecorder()  # listed first: it sees the epsilon the model recomputed last step
    model.learn(2_000, callback=[recorder, EpsilonScheduleCallback(0.8, 0.1, decay_timesteps=1_000)])
    expected = [0.8 + (0.1 - 0.8) * min((t - 1) / 1_000, 1.0) for t in range(1, 2_001)]
    expected = [0.1 if t - 1 >= 1_000 else value for t, value in zip(range(1, 2_001), expected, strict=True)]
    np.testing.assert_allclose(recorder.rates, expected, rtol=0, atol=1e-12)
    assert model.exploration_rate == 0.1
    assert isinstance(model.exploration_schedule, ConstantSchedule)
    assert model.exploration_schedule(0.5) == 0.1


@pytest.mark.parametrize("algo", ALGOS)
def test_epsilon_follows_an_episode_schedule(algo):
    model = build(algo, "MountainCar-v0")
    recorder = EpsilonRecorder()
    model.learn(5_000, callback=[recorder, EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10)])
    # MountainCar episodes last 200 steps before anything is learned: 25 episodes in 5,000 steps.
    for rate, episodes in zip(recorder.rates, recorder.episodes, strict=True):
        assert rate == pytest.approx(max(1.0 - episodes / 10, 0.0))
    assert model.exploration_rate == 0.0


def test_lab_schedule_starts_decaying_at_start_episode():
    model = TabularQ(ThreeStepEpisodes(), seed=0)
    recorder = EpsilonRecorder()
    callback = EpsilonScheduleCallback(1.0, 0.0, decay_episodes=4, start_episode=1)
    model.learn(30, callback=[recorder, callback])
    by_episode = dict(zip(recorder.episodes, recorder.rates, strict=True))
    assert by_episode == {0: 1.0, 1: 1.0, 2: 0.75, 3: 0.5, 4: 0.25, 5: 0.0, 6: 0.0, 7: 0.0, 8: 0.0, 9: 0.0}


def test_exponential_schedule_is_geometric_and_refuses_zero():
    model = TabularQ(ThreeStepEpisodes(), seed=0)
    recorder = EpsilonRecorder()
    callback = EpsilonScheduleCallback(0.8, 0.05, decay_episodes=4, schedule="exponential")
    model.learn(18, callback=[recorder, callback])
    by_episode = dict(zip(recorder.episodes, recorder.rates, strict=True))
    assert by_episode[2] == pytest.approx(0.8 * (0.05 / 0.8) ** 0.5)
    assert by_episode[5] == 0.05
    with pytest.raises(ValueError, match="exponential decay never reaches 0"):
        EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10, schedule="exponential")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"initial_eps": 1.0, "final_eps": 0.1}, "exactly one of decay_episodes and decay_timesteps"),
        (
            {"initial_eps": 1.0, "final_eps": 0.1, "decay_episodes": 5, "decay_timesteps": 5},
            "exactly one of decay_episodes and decay_timesteps",
        ),
        ({"initial_eps": 1.5, "final_eps": 0.1, "decay_episodes": 5}, r"initial_eps must lie in \[0, 1\]"),
        ({"initial_eps": 1.0, "final_eps": -0.1, "decay_episodes": 5}, r"final_eps must lie in \[0, 1\]"),
        ({"initial_eps": 1.0, "final_eps": 0.1, "decay_episodes": 0}, "duration must be >= 1"),
        ({"initial_eps": 1.0, "final_eps": 0.1, "decay_timesteps": 5, "start_episode": 2}, "start_episode"),
        ({"initial_eps": 1.0, "final_eps": 0.1, "decay_episodes": 5, "schedule": "cosine"}, "kind must be"),
    ],
)
def test_epsilon_callback_refuses_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EpsilonScheduleCallback(**kwargs)


def test_tabular_q_keeps_epsilon_through_save_and_load_and_continues(tmp_path):
    model = TabularQ(ThreeStepEpisodes(), seed=0)
    model.learn(15, callback=EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10))  # 5 episodes
    assert model.exploration_rate == pytest.approx(0.5)
    model.save(tmp_path / "model")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive:
        schedule = json.loads(archive.read("data"))["exploration_schedule"]
    assert schedule == {"type": "ConstantSchedule", "val": pytest.approx(0.5)}
    loaded = TabularQ.load(tmp_path / "model", env=ThreeStepEpisodes())
    assert loaded.exploration_rate == pytest.approx(0.5)
    recorder = EpsilonRecorder()
    loaded.learn(
        15,
        reset_num_timesteps=False,
        callback=[recorder, EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10)],
    )
    assert recorder.rates[0] == pytest.approx(0.5)  # continues from episode 5, not from 1.0
    assert loaded.exploration_rate == 0.0


def test_dqn_rebuilds_its_schedule_on_load_and_continues_only_with_the_callback(tmp_path):
    model = build("dqn", ThreeStepEpisodes())
    model.learn(15, callback=EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10))
    model.save(tmp_path / "dqn")
    loaded = DQN.load(tmp_path / "dqn", env=ThreeStepEpisodes())
    assert type(loaded.exploration_schedule).__name__ == "LinearSchedule"  # DQN._setup_model rebuilt it
    recorder = EpsilonRecorder()
    loaded.learn(
        15,
        reset_num_timesteps=False,
        callback=[recorder, EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10)],
    )
    assert recorder.rates[1] == pytest.approx(0.5)  # the callback picks up at the saved episode count


def test_a_dqn_trained_with_the_callbacks_loads_without_tabular_sb3(tmp_path):
    model = build("dqn", "CartPole-v1")
    evaluation = PeriodicEvalCallback("CartPole-v1", eval_freq=100, n_eval_episodes=1, verbose=0)
    model.learn(200, callback=[EpsilonScheduleCallback(1.0, 0.1, decay_timesteps=100), evaluation])
    model.save(tmp_path / "dqn")
    with zipfile.ZipFile(tmp_path / "dqn.zip") as archive:
        assert b"tabular_sb3" not in archive.read("data")
    script = (
        "import sys; sys.modules['tabular_sb3'] = None\n"  # any import of tabular_sb3 now fails
        "from stable_baselines3 import DQN\n"
        f"model = DQN.load({str(tmp_path / 'dqn')!r})\n"
        "print(model.exploration_rate)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert float(result.stdout.strip()) == pytest.approx(0.1)


def test_tabular_q_checkpoint_taken_mid_decay_stores_the_countdown(tmp_path):
    model = TabularQ(ThreeStepEpisodes(), seed=0)

    class SaveMidway(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == 9:
                self.model.save(tmp_path / "midway")
            return True

    model.learn(30, callback=[EpsilonScheduleCallback(1.0, 0.0, decay_episodes=10), SaveMidway()])
    loaded = TabularQ.load(tmp_path / "midway")
    assert type(loaded.exploration_schedule).__name__ == "CountdownSchedule"
    assert loaded.exploration_rate == pytest.approx(0.7)  # 3 episodes of 10 finished at step 9


# ------------------------------------------------------------------ PeriodicEvalCallback


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("n_envs", [1, 3])
def test_history_and_solved_at_on_an_env_with_a_known_answer(algo, n_envs, tmp_path):
    env = make_vec_env(ThreeStepEpisodes, n_envs=n_envs, seed=0)
    evaluation = PeriodicEvalCallback(
        ThreeStepEpisodes(),
        eval_freq=30,
        n_eval_episodes=2,
        reward_threshold=3.0,
        log_path=str(tmp_path),
        verbose=0,
    )
    build(algo, env).learn(90, callback=evaluation)
    assert [record["timestep"] for record in evaluation.history] == [30, 60, 90]
    # Each env finishes an episode every 3 of its own steps.
    assert [record["episode"] for record in evaluation.history] == [
        n_envs * (t // n_envs // 3) for t in (30, 60, 90)
    ]
    for record in evaluation.history:
        assert record["mean_reward"] == 3.0
        assert (record["min_ep_length"], record["max_ep_length"], record["mean_ep_length"]) == (3, 3, 3.0)
        assert 0.0 <= record["train_time"] <= record["wall_time"]
    assert evaluation.solved_at is evaluation.history[0]
    with open(tmp_path / "evaluations.csv") as file:
        rows = list(csv.DictReader(file))
    assert [int(row["timestep"]) for row in rows] == [30, 60, 90]
    assert (tmp_path / "evaluations.npz").is_file()


@pytest.mark.parametrize("algo", ALGOS)
def test_solved_at_stays_none_below_the_threshold_and_stop_on_solve_stops(algo):
    never = PeriodicEvalCallback(
        ThreeStepEpisodes(), eval_freq=30, n_eval_episodes=1, reward_threshold=4.0, verbose=0
    )
    build(algo, ThreeStepEpisodes()).learn(60, callback=never)
    assert never.solved_at is None
    stopping = PeriodicEvalCallback(
        ThreeStepEpisodes(),
        eval_freq=30,
        n_eval_episodes=1,
        reward_threshold=3.0,
        stop_on_solve=True,
        verbose=0,
    )
    model = build(algo, ThreeStepEpisodes()).learn(300, callback=stopping)
    assert model.num_timesteps == 30
    assert len(stopping.history) == 1


@pytest.mark.parametrize("algo", ALGOS)
def test_cadence_in_training_episodes(algo):
    evaluation = PeriodicEvalCallback(
        ThreeStepEpisodes(), eval_every_episodes=5, n_eval_episodes=1, verbose=0
    )
    build(algo, ThreeStepEpisodes()).learn(45, callback=evaluation)
    assert [record["episode"] for record in evaluation.history] == [5, 10, 15]
    assert [record["timestep"] for record in evaluation.history] == [15, 30, 45]


@pytest.mark.parametrize("algo", ALGOS)
def test_cartpole_success_means_surviving_to_the_time_limit(algo):
    if algo == "tabular_q":
        model = TabularQ("CartPole-v1", seed=0)
        eval_env = model.make_env(max_episode_steps=40)
    else:
        model = build(algo, "CartPole-v1")
        eval_env = gym.make("CartPole-v1", max_episode_steps=40)
    evaluation = PeriodicEvalCallback(eval_env, eval_freq=5_000, n_eval_episodes=10, verbose=0)
    model.learn(10_000 if algo == "tabular_q" else 5_000, callback=evaluation)
    record = evaluation.history[-1]
    assert record["successes"] == [length == 40 for length in record["episode_lengths"]]
    assert record["success_rate"] == np.mean(record["successes"])


def _pump_energy_table(model: TabularQ) -> None:
    """Hand-set the 10x10 grid's greedy policy to push in the direction of the velocity."""
    table = np.zeros((10, 10, 3))
    table[:, :5, 0] = 1.0  # negative velocity bins: push left
    table[:, 5:, 2] = 1.0  # positive velocity bins: push right
    model.set_parameters({"policy": {"q_table": table.reshape(100, 3)}}, exact_match=False)


@pytest.mark.parametrize("algo", ALGOS)
def test_mountain_car_success_means_reaching_the_goal(algo):
    evaluation = PeriodicEvalCallback("MountainCar-v0", eval_freq=200, n_eval_episodes=5, verbose=0)
    if algo == "tabular_q":
        model = TabularQ("MountainCar-v0", preset="grid", learning_rate=1e-9, seed=0)
        _pump_energy_table(model)
    else:
        model = build(algo, "MountainCar-v0")
    model.learn(200, callback=evaluation)
    record = evaluation.history[-1]
    assert record["successes"] == [length < 200 for length in record["episode_lengths"]]
    if algo == "tabular_q":
        assert record["success_rate"] == 1.0


def test_explicit_success_arguments_win_over_the_preset():
    evaluation = PeriodicEvalCallback(
        ThreeStepEpisodes(), eval_freq=3, n_eval_episodes=2, success_threshold=3, verbose=0
    )
    TabularQ(ThreeStepEpisodes()).learn(3, callback=evaluation)
    assert evaluation.history[0]["success_rate"] == 1.0
    evaluation = PeriodicEvalCallback(
        ThreeStepEpisodes(), eval_freq=3, n_eval_episodes=2, success_fn=lambda r, n, te, tr: r > 5, verbose=0
    )
    TabularQ(ThreeStepEpisodes()).learn(3, callback=evaluation)
    assert evaluation.history[0]["success_rate"] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({}, ValueError, "exactly one of eval_freq"),
        ({"eval_freq": 10, "eval_every_episodes": 2}, ValueError, "exactly one of eval_freq"),
        ({"eval_freq": 0}, ValueError, "eval_freq must be a positive int"),
        ({"eval_every_episodes": -1}, ValueError, "eval_every_episodes must be a positive int"),
        ({"eval_freq": 10, "n_eval_episodes": 0}, ValueError, "n_eval_episodes"),
        ({"eval_freq": 10, "success_threshold": 3, "success_fn": len}, ValueError, "at most one"),
        ({"eval_freq": 10, "success_fn": 3}, TypeError, "success_fn must be callable"),
        ({"eval_freq": 10, "reward_threshold": float("nan")}, ValueError, "reward_threshold must be finite"),
    ],
)
def test_periodic_eval_refuses_bad_arguments(kwargs, error, message):
    with pytest.raises(error, match=message):
        PeriodicEvalCallback(ThreeStepEpisodes(), **kwargs)


@pytest.mark.parametrize("algo", ALGOS)
def test_evaluate_once_follows_the_periodic_rule_off_the_record(algo):
    evaluation = PeriodicEvalCallback(ThreeStepEpisodes(), eval_freq=30, n_eval_episodes=2, verbose=0)
    model = build(algo, ThreeStepEpisodes())
    with pytest.raises(RuntimeError, match="pass the callback to learn"):
        evaluation.evaluate_once()
    model.learn(60, callback=evaluation)
    history = list(evaluation.history)
    record = evaluation.evaluate_once(5)
    assert evaluation.history == history  # not added to the record of periodic evaluations
    assert record["episode_rewards"] == [3.0] * 5
    assert (record["mean_reward"], record["min_ep_length"], record["max_ep_length"]) == (3.0, 3, 3)
    assert record["timestep"] == model.num_timesteps
    assert evaluation.evaluate_once()["episode_lengths"] == [3, 3]  # default: n_eval_episodes
    with pytest.raises(ValueError, match="n_eval_episodes must be a positive int"):
        evaluation.evaluate_once(0)


def test_episode_cadence_carries_over_between_learn_calls():
    evaluation = PeriodicEvalCallback(
        ThreeStepEpisodes(), eval_every_episodes=4, n_eval_episodes=1, verbose=0
    )
    model = TabularQ(ThreeStepEpisodes(), seed=0).learn(15, callback=evaluation)  # 5 episodes
    model.learn(15, reset_num_timesteps=False, callback=evaluation)  # episodes 6 to 10
    assert [record["episode"] for record in evaluation.history] == [4, 8]
