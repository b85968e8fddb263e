"""SB3's callback protocol, and SB3's own callbacks, on TabularQ (and DQN where both apply)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import ThreeStepEpisodes, TinyChain, frozen_lake
from gymnasium.wrappers import TimeLimit
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor

from tabular_sb3 import TabularQ


class Recorder(BaseCallback):
    """Records every hook in order, and what the step locals held."""

    def __init__(self, stop_after: int | None = None) -> None:
        super().__init__()
        self.events: list[str] = []
        self.stop_after = stop_after
        self.seen_locals: set[str] = set()
        self.tables: list[np.ndarray] = []

    def _on_training_start(self) -> None:
        self.events.append("training_start")
        self.total_timesteps = self.locals["total_timesteps"]

    def _on_rollout_start(self) -> None:
        self.events.append("rollout_start")

    def _on_step(self) -> bool:
        self.events.append("step")
        self.seen_locals |= set(self.locals)
        self.tables.append(self.model.q_table.copy())
        return self.stop_after is None or self.n_calls < self.stop_after

    def _on_rollout_end(self) -> None:
        self.events.append("rollout_end")

    def _on_training_end(self) -> None:
        self.events.append("training_end")


def test_every_hook_fires_in_sb3_order():
    recorder = Recorder()
    TabularQ(ThreeStepEpisodes(), seed=0).learn(6, callback=recorder)
    rollout = ["rollout_start", "step", "step", "step", "rollout_end"]
    assert recorder.events == ["training_start", *rollout, *rollout, "training_end"]
    assert recorder.total_timesteps == 6
    assert {"actions", "new_obs", "rewards", "dones", "infos"} <= recorder.seen_locals


def test_a_stopped_rollout_still_ends():
    recorder = Recorder(stop_after=4)
    TabularQ(ThreeStepEpisodes(), seed=0).learn(100, callback=recorder)
    assert recorder.events[-3:] == ["step", "rollout_end", "training_end"]
    assert recorder.events.count("rollout_start") == recorder.events.count("rollout_end") == 2


def test_on_step_returning_false_stops_training():
    recorder = Recorder(stop_after=7)
    model = TabularQ(frozen_lake(), seed=0).learn(1_000, callback=recorder)
    assert recorder.events.count("step") == 7
    assert model.num_timesteps == 7
    assert recorder.events[-1] == "training_end"


@pytest.mark.parametrize("algorithm", [DQN, TabularQ])
def test_a_callback_function_sees_each_step_and_can_stop_training(algorithm):
    seen: list[set[str]] = []

    def callback(locals_: dict, globals_: dict) -> bool:
        seen.append(set(locals_))
        return len(seen) < 7

    policy, kwargs = ("MlpPolicy", {"learning_starts": 0}) if algorithm is DQN else ("TabularPolicy", {})
    model = algorithm(policy, frozen_lake(), seed=0, **kwargs).learn(1_000, callback=callback)
    assert model.num_timesteps == len(seen) == 7
    assert all({"actions", "new_obs", "rewards", "dones", "infos"} <= keys for keys in seen)


@pytest.mark.parametrize("callback", [None, []])
def test_learning_without_a_callback_learns_what_an_empty_callback_list_does(callback):
    # No callback: the loop skips SB3's empty per-step calls; the table must not notice.
    tables = [TabularQ("Taxi-v4", seed=3).learn(3_000, callback=c).q_table for c in (None, callback)]
    np.testing.assert_array_equal(tables[0], tables[1])


def test_q_table_seen_in_callbacks_is_the_real_table_and_read_only():
    class Mutator(BaseCallback):
        def _on_step(self) -> bool:
            self.model.q_table[0, 0] = 123.0
            return True

    model = TabularQ(frozen_lake(), seed=0)
    with pytest.raises(ValueError, match="read-only"):
        model.learn(10, callback=Mutator())
    recorder = Recorder()
    model = TabularQ(TimeLimit(TinyChain(), max_episode_steps=5), seed=0).learn(50, callback=recorder)
    # Each step's callback sees the table as updated by all previous steps.
    assert any(not np.array_equal(a, b) for a, b in zip(recorder.tables, recorder.tables[1:], strict=False))
    model.q_table[0, 0] = 1.0  # writable again once learn returned


@pytest.mark.parametrize("algo", ["tabular_q", "dqn"])
def test_eval_checkpoint_and_reward_threshold_callbacks(algo, tmp_path):
    def make():
        return Monitor(gym.make("FrozenLake-v1", is_slippery=False))

    if algo == "tabular_q":
        model = TabularQ(make(), seed=0)
    else:
        model = DQN("MlpPolicy", make(), learning_starts=10, buffer_size=500, seed=0)
    stop = StopTrainingOnRewardThreshold(reward_threshold=1.0, verbose=0)
    evaluation = EvalCallback(
        make(),
        callback_on_new_best=stop,
        eval_freq=200,
        n_eval_episodes=2,
        best_model_save_path=str(tmp_path / "best"),
        log_path=str(tmp_path / "eval"),
        verbose=0,
    )
    checkpoint = CheckpointCallback(
        save_freq=250, save_path=str(tmp_path / "checkpoints"), name_prefix="model"
    )
    model.learn(1_000 if algo == "dqn" else 20_000, callback=[evaluation, checkpoint])
    assert (tmp_path / "best" / "best_model.zip").is_file()
    assert (tmp_path / "eval" / "evaluations.npz").is_file()
    first_checkpoint = tmp_path / "checkpoints" / "model_250_steps.zip"
    assert first_checkpoint.is_file()
    assert type(model).load(first_checkpoint).num_timesteps == 250
    if algo == "tabular_q":
        assert evaluation.best_mean_reward == 1.0
        assert model.num_timesteps < 20_000  # the threshold stopped training
        best = TabularQ.load(tmp_path / "best" / "best_model")
        assert best.predict(0, deterministic=True)[0].shape == ()


def test_stop_training_on_max_episodes_counts_dones():
    callback = StopTrainingOnMaxEpisodes(max_episodes=5)
    model = TabularQ(frozen_lake(), seed=0).learn(100_000, callback=callback)
    assert callback.n_episodes == 5
    # Unlike DQN, the step that stopped it is learned, so its episode is counted by the model too.
    assert model._episode_num == 5
    assert model.policy.visits.sum() == model.num_timesteps


def test_progress_bar_runs(capsys):
    env = make_vec_env("FrozenLake-v1", n_envs=2, seed=0, env_kwargs={"is_slippery": False})
    model = TabularQ(env, seed=0).learn(400, progress_bar=True)
    assert model.num_timesteps == 400


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [("MountainCar-v0", {}), ("MountainCar-v0", {"preset": "grid"}), ("CartPole-v1", {})],
)
def test_eval_callback_on_the_raw_env_encodes_its_observations(env_id, kwargs, tmp_path):
    """SB3's ``EvalCallback(gym.make(env_id))``, as a DQN script has it, evaluates a preset model."""
    model = TabularQ(env_id, seed=0, **kwargs)
    evaluation = EvalCallback(
        Monitor(gym.make(env_id)), eval_freq=500, n_eval_episodes=2, log_path=str(tmp_path), verbose=0
    )
    model.learn(1_000, callback=evaluation)
    assert len(np.load(tmp_path / "evaluations.npz")["results"]) == 2
    assert np.isfinite(evaluation.last_mean_reward)
    encoded_env = model.make_env()
    encoded, _ = encoded_env.reset(seed=3)
    raw = encoded_env.unwrapped.state.astype(np.float32)
    assert model.q_values(raw) == pytest.approx(model.q_values(encoded))
    batch = np.stack([raw, raw])
    np.testing.assert_array_equal(
        model.predict(batch, deterministic=True)[0], [model.predict(encoded)[0]] * 2
    )
    saved = tmp_path / "model.zip"
    model.save(saved)
    assert (
        TabularQ.load(saved).predict(raw, deterministic=True)[0]
        == model.predict(encoded, deterministic=True)[0]
    )


def test_predicting_raw_observations_leaves_the_training_envs_clip_counts_alone():
    model = TabularQ("MountainCar-v0", preset="grid", seed=0)
    before = model.discretizer.clip_counts.copy()
    model.predict(np.array([-5.0, 1.0], dtype=np.float32))  # far outside the grid: clipped
    np.testing.assert_array_equal(model.discretizer.clip_counts, before)


def test_float_observations_for_a_model_without_an_encoder_are_refused():
    model = TabularQ("FrozenLake-v1", seed=0)
    with pytest.raises(TypeError, match="must hold integers"):
        model.predict(np.array(3.0))
