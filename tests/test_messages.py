"""Messages name the class in use, and an SB3 user's CartPole is pointed to the preset's env."""

from __future__ import annotations

import pytest
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import TabularQ
from tabular_sb3.algorithms import TABULAR_ALGORITHMS

ALGORITHMS = list(TABULAR_ALGORITHMS.values())  # every registered algorithm


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_a_network_policy_is_refused_naming_the_class_in_use(algo):
    with pytest.raises(
        TypeError, match=rf"{algo.__name__}'s policy is 'TabularPolicy'.*{algo.__name__}\(env\)"
    ):
        algo("MlpPolicy", "FrozenLake-v1")


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_dqn_arguments_are_refused_naming_the_class_in_use(algo):
    with pytest.raises(TypeError, match=rf"^{algo.__name__} has no replay buffer or network.*buffer_size"):
        algo("FrozenLake-v1", buffer_size=1000)


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_an_env_id_without_an_env_is_refused_naming_the_class_in_use(algo):
    with pytest.raises(TypeError, match=rf"{algo.__name__} needs an env.*{algo.__name__}\.load\(path\)"):
        algo()


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_sb3s_cartpole_vec_env_points_to_the_presets_env(algo):
    with pytest.raises(
        TypeError, match=rf"make_vec_env\({algo.__name__}\('CartPole-v1'\)\.make_env, n_envs=4\)"
    ):
        algo(make_vec_env("CartPole-v1", n_envs=4))


def test_the_form_the_message_shows_works_and_loads_onto_sb3s_vec_env(tmp_path):
    model = TabularQ(make_vec_env(TabularQ("CartPole-v1").make_env, n_envs=4), seed=0).learn(400)
    model.save(tmp_path / "cartpole.zip")
    with pytest.raises(ValueError, match=r"make_vec_env\(TabularQ\('CartPole-v1'\)\.make_env, n_envs=4\)"):
        TabularQ.load(tmp_path / "cartpole.zip", env=make_vec_env("CartPole-v1", n_envs=4))
    loaded = TabularQ.load(
        tmp_path / "cartpole.zip", env=make_vec_env(TabularQ("CartPole-v1").make_env, n_envs=4)
    )
    assert loaded.n_envs == 4
