"""Determinism and resuming, bit for bit with one env: split learn calls, save and load, interrupts."""

from __future__ import annotations

import random
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import LinearSchedule

from tabular_sb3 import NStepSARSA, TabularQ, TabularSARSA

# exploration_fraction=0 makes epsilon the constant final one; with a float learning rate, no
# hyperparameter depends on the progress of a learn call.
CONSTANT = {"learning_rate": 0.3, "exploration_fraction": 0.0, "exploration_final_eps": 0.2}
DECAYING = {"learning_rate": LinearSchedule(0.5, 0.05, 1.0), "exploration_fraction": 0.5}
STEPS = {"FrozenLake-v1": 2_000, "Taxi-v4": 4_000, "Blackjack-v1": 2_000}


def model_for(env_id: str, vectorized: bool = False, **kwargs: Any) -> TabularQ:
    env = make_vec_env(env_id, n_envs=1, seed=0) if vectorized else gym.make(env_id)
    return TabularQ(env, q_init=(-1.0, 1.0), seed=0, **kwargs)


def assert_same_state(a: TabularQ, b: TabularQ) -> None:
    np.testing.assert_array_equal(a.q_table, b.q_table)
    np.testing.assert_array_equal(a.policy.visits, b.policy.visits)
    for name in ("num_timesteps", "_episode_num", "_n_updates", "exploration_rate", "_pending_draws"):
        assert getattr(a, name) == getattr(b, name), name
    assert a._rng.bit_generator.state == b._rng.bit_generator.state
    np.testing.assert_array_equal(a._last_obs, b._last_obs)


class EpsilonRecorder(BaseCallback):
    """The exploration rate each step acted with."""

    def __init__(self) -> None:
        super().__init__()
        self.epsilons: list[float] = []

    def _on_step(self) -> bool:
        self.epsilons.append(self.model.exploration_rate)
        return True


# ------------------------------------------------------------------ split learn calls
@pytest.mark.parametrize("env_id", list(STEPS))
def test_two_learn_calls_equal_one_with_constant_schedules(env_id):
    steps = STEPS[env_id]
    whole = model_for(env_id, **CONSTANT).learn(steps)
    halves = model_for(env_id, **CONSTANT).learn(steps // 2)
    halves.learn(steps // 2, reset_num_timesteps=False)
    assert_same_state(whole, halves)


def test_progress_schedules_follow_each_calls_total():
    # As in SB3: the first of two calls decays over its own total, so the halves differ from the
    # whole; the second call's total is the sum, so from there on the two agree again.
    steps = STEPS["FrozenLake-v1"]
    whole_epsilons, split_epsilons = EpsilonRecorder(), EpsilonRecorder()
    whole = model_for("FrozenLake-v1", **DECAYING).learn(steps, callback=whole_epsilons)
    split = model_for("FrozenLake-v1", **DECAYING).learn(steps // 2, callback=split_epsilons)
    assert split.exploration_rate == split.exploration_final_eps  # decayed within the first half
    split.learn(steps // 2, reset_num_timesteps=False, callback=split_epsilons)

    half = steps // 2
    assert whole_epsilons.epsilons[:half] != split_epsilons.epsilons[:half]
    assert whole_epsilons.epsilons[half:] == split_epsilons.epsilons[half:]
    assert not np.array_equal(whole.q_table, split.q_table)


# ------------------------------------------------------------------------ save and load
def resume_from_file(model: TabularQ, path: Any, steps: int) -> TabularQ:
    """Save ``model``, load it, and go on learning on the very env object it used."""
    model.save(path)
    loaded = TabularQ.load(path)
    loaded.set_env(model.get_env(), force_reset=False)
    return loaded.learn(steps, reset_num_timesteps=False)


@pytest.mark.parametrize(
    ("env_id", "vectorized"),
    [
        ("FrozenLake-v1", False),
        ("FrozenLake-v1", True),
        ("Taxi-v4", False),  # Taxi with make_vec_env is in test_save_load.py
        ("Blackjack-v1", False),
        ("Blackjack-v1", True),
    ],
    ids=["FrozenLake", "FrozenLake-make_vec_env", "Taxi", "Blackjack", "Blackjack-make_vec_env"],
)
def test_resuming_from_a_file_equals_uninterrupted_learning(env_id, vectorized, tmp_path):
    steps = STEPS[env_id]
    whole = model_for(env_id, vectorized, **CONSTANT).learn(steps)
    first_half = model_for(env_id, vectorized, **CONSTANT).learn(steps // 2)
    assert_same_state(whole, resume_from_file(first_half, tmp_path / "half", steps // 2))


@pytest.mark.parametrize("env_id", ["Taxi-v4", "Blackjack-v1"])
def test_resuming_from_a_file_equals_resuming_in_memory_with_decaying_schedules(env_id, tmp_path):
    steps = STEPS[env_id]
    in_memory = model_for(env_id, **DECAYING).learn(steps // 2)
    in_memory.learn(steps // 2, reset_num_timesteps=False)
    first_half = model_for(env_id, **DECAYING).learn(steps // 2)
    assert_same_state(in_memory, resume_from_file(first_half, tmp_path / "half", steps // 2))


# ---------------------------------------------------------------- global generators
def global_generators() -> tuple[Any, ...]:
    name, key, position, has_gauss, gauss = np.random.get_state()
    return (
        name,
        key.tobytes(),
        position,
        has_gauss,
        gauss,
        random.getstate(),
        torch.get_rng_state().numpy().tobytes(),
    )


@pytest.mark.parametrize(("env_id", "single"), [("FrozenLake-v1", 5), ("Blackjack-v1", (14, 10, 0))])
@pytest.mark.parametrize("deterministic", [True, False], ids=["greedy", "epsilon-greedy"])
def test_predict_leaves_the_global_generators_alone(env_id, single, deterministic):
    model = model_for(env_id, exploration_final_eps=0.5).learn(200)
    batch = model.get_env().reset()
    np.random.seed(1)
    random.seed(1)
    torch.manual_seed(1)
    before = global_generators()
    for _ in range(50):
        model.predict(single, deterministic=deterministic)
        model.predict(batch, deterministic=deterministic)
    assert global_generators() == before


# --------------------------------------------------------------------------- interrupts
class Interrupt(BaseCallback):
    """Raises KeyboardInterrupt from ``hook`` at its ``at``-th call, as Ctrl-C would."""

    def __init__(self, hook: str, at: int) -> None:
        super().__init__()
        self.hook = hook
        self.at = at
        self.calls = 0

    def _tick(self, hook: str) -> None:
        if hook == self.hook:
            self.calls += 1
            if self.calls == self.at:
                raise KeyboardInterrupt

    def _on_step(self) -> bool:
        self._tick("on_step")
        return True

    def _on_rollout_end(self) -> None:
        self._tick("on_rollout_end")


def interrupted(hook: str) -> TabularQ:
    model = model_for("Taxi-v4", **CONSTANT)
    with pytest.raises(KeyboardInterrupt):
        model.learn(4_000, callback=Interrupt(hook, at=7 if hook == "on_rollout_end" else 1_234))
    return model


@pytest.mark.parametrize("hook", ["on_step", "on_rollout_end"])
def test_a_model_interrupted_in_a_callback_can_be_saved_loaded_and_resumed(hook, tmp_path):
    model = interrupted(hook)
    assert model.q_table.flags.writeable
    model.q_table[0, 0] = model.q_table[0, 0]  # writable again, as outside learn()
    model.save(tmp_path / "interrupted")
    model.learn(1_000, reset_num_timesteps=False)

    # The same interrupted run again, so that its env is where the first one's was.
    twin = interrupted(hook)
    loaded = TabularQ.load(tmp_path / "interrupted")
    loaded.set_env(twin.get_env(), force_reset=False)
    loaded.learn(1_000, reset_num_timesteps=False)
    assert_same_state(model, loaded)


class StopOrRaise(BaseCallback):
    """Returns False, or raises KeyboardInterrupt, from its ``at``-th ``on_step``."""

    def __init__(self, at: int, raise_: bool) -> None:
        super().__init__()
        self.at, self.raise_, self.calls = at, raise_, 0

    def _on_step(self) -> bool:
        self.calls += 1
        if self.calls == self.at and self.raise_:
            raise KeyboardInterrupt
        return self.calls != self.at


def current_obs(env: Any) -> Any:
    """The observation a DummyVecEnv would act on next."""
    return env._obs_from_buf()


def test_loading_leaves_the_global_generators_alone(tmp_path):
    model_for("Taxi-v4", **CONSTANT).learn(500).save(tmp_path / "model")
    np.random.seed(1)
    random.seed(1)
    torch.manual_seed(1)
    before = global_generators()
    TabularQ.load(tmp_path / "model")
    assert global_generators() == before


@pytest.mark.parametrize("algo", [TabularSARSA, NStepSARSA])
def test_waiting_transitions_survive_a_save_on_another_number_of_envs(algo, tmp_path):
    # Loaded on three envs and saved before it learns, the model still holds the one env's waiting
    # transitions: the file must load, and the next learn learns them.
    algo("CliffWalking-v1", seed=0).learn(57).save(tmp_path / "one.zip")
    three = make_vec_env("CliffWalking-v1", n_envs=3, seed=0)
    algo.load(tmp_path / "one.zip", env=three).save(tmp_path / "three.zip")
    again = algo.load(tmp_path / "three.zip", env=make_vec_env("CliffWalking-v1", n_envs=3, seed=0))
    before = again.q_table.copy()
    again.learn(30)
    assert again.n_envs == 3
    assert not np.array_equal(again.q_table, before)
