"""FrozenLake, CliffWalking and Taxi drawn on their own maps: the layouts, the maps, the policy beside
the optimal one, and their TensorBoard images (TabularFigureCallback, compare's EvalFigures)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from matplotlib.quiver import Quiver

from tabular_sb3 import TabularQ
from tabular_sb3.common.optimum import value_iteration
from tabular_sb3.common.toy_text import toy_text_layout
from tabular_sb3.compare.tb_logging import table_maps
from tabular_sb3.plotting import TabularFigureCallback, plot_policy_map, plot_value_map, plot_visit_map
from tabular_sb3.plotting.toy_text_maps import model_layout, plot_policy_comparison

ENVS = ["FrozenLake-v1", "FrozenLake8x8-v1", "CliffWalking-v1", "Taxi-v4"]


@pytest.mark.parametrize("env_id", ENVS)
def test_every_state_has_its_own_cell(env_id):
    layout = toy_text_layout(env_id)
    n = int(gym.make(env_id).observation_space.n)
    assert layout is not None
    assert layout.n_states == n
    grids = layout.grids(np.arange(n))
    assert sorted(grids[np.isfinite(grids)].astype(int).tolist()) == list(range(n))


@pytest.mark.parametrize(
    ("env_id", "shape", "panels", "blocked"),
    [
        ("FrozenLake-v1", (4, 4), (1, 1), {5, 7, 11, 12, 15}),  # the holes and the goal
        ("CliffWalking-v1", (4, 12), (1, 1), {*range(37, 47), 47}),  # the cliff and the goal
        ("Taxi-v4", (5, 5), (5, 4), set()),
    ],
)
def test_the_layouts_place_the_maps(env_id, shape, panels, blocked):
    layout = toy_text_layout(env_id)
    assert (layout.shape, layout.panel_grid) == (shape, panels)
    per_state = layout.blocked[layout.panel, layout.row, layout.col]
    assert set(np.nonzero(per_state)[0].tolist()) == blocked


def test_taxis_walls_and_states_are_read_from_its_map():
    layout = toy_text_layout("Taxi-v4")
    assert set(layout.walls) == {(0, 1), (1, 1), (3, 0), (3, 2), (4, 0), (4, 2)}
    env = gym.make("Taxi-v4").unwrapped
    state = env.encode(3, 1, 2, 0)
    assert layout.describe(state) == "taxi at row 3, column 1, passenger at Y, destination R"
    # Passenger at its destination: the panels no episode visits.
    assert layout.unused.reshape(5, 4).diagonal().all()
    assert int(layout.unused.sum()) == 4
    with pytest.raises(ValueError, match=r"state must lie in 0\.\.499"):
        layout.describe(500)


def test_other_envs_have_no_layout():
    assert toy_text_layout("MountainCar-v0") is None
    assert model_layout(TabularQ("MountainCar-v0", preset="lab")) is None


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "CliffWalking-v1", "Taxi-v4"])
def test_the_policy_map_draws_one_arrow_per_state_an_episode_stands_on(env_id):
    model = TabularQ(env_id, seed=0)
    layout = model_layout(model)
    figure = plot_policy_map(model, mask_unvisited=False)
    arrows = sum(item.N for item in figure.axes[0].collections if isinstance(item, Quiver))
    used = ~layout.unused[layout.panel] & ~layout.blocked[layout.panel, layout.row, layout.col]
    moves = np.array([move is not None for move in layout.moves])
    greedy = np.asarray(model.q_values(np.arange(layout.n_states))).argmax(axis=1)
    assert arrows == int((used & moves[greedy]).sum())


@pytest.mark.parametrize("draw", [plot_value_map, plot_visit_map])
def test_the_value_and_visit_maps_of_a_trained_table(draw):
    model = TabularQ("FrozenLake-v1", seed=0).learn(500)
    figure = draw(model, title="x")
    assert figure.axes[0].get_title() == "x"
    assert len(figure.axes) == 2  # the map and its colour bar


def test_the_comparison_outlines_the_states_not_optimal():
    env = gym.make("Taxi-v4")
    optimum = value_iteration(env, gamma=0.99)
    model = TabularQ("Taxi-v4", seed=0)
    table = optimum.q.copy()
    wrong = [s for s in np.nonzero(optimum.decision_states())[0][:7]]
    for s in wrong:  # the worst action where it was the best
        table[s] = -optimum.q[s]
    model.policy.set_q_table(table)
    figure = plot_policy_comparison(model, optimum, title="student")
    differs = optimum.suboptimal_states(table.argmax(axis=1))
    assert figure.axes[0].get_title() == f"Greedy policy: {int(differs.sum())} states not optimal (outlined)"
    assert set(np.nonzero(differs)[0].tolist()) <= set(wrong)
    assert differs.any()


def test_the_comparison_refuses_a_model_without_a_map():
    optimum = value_iteration(gym.make("FrozenLake-v1"), gamma=0.99)
    with pytest.raises(ValueError, match="needs a table of a FrozenLake, CliffWalking or Taxi env"):
        plot_policy_comparison(TabularQ("MountainCar-v0", preset="lab"), optimum)


def test_tensorboard_images_of_a_frozen_lake_table(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = TabularQ("FrozenLake-v1", seed=0, tensorboard_log=str(tmp_path))
    callback = TabularFigureCallback(every_dumps=1)
    model.learn(300, callback=callback, log_interval=20)
    events = EventAccumulator(str(tmp_path / "TabularQ_1"), size_guidance={"images": 0})
    events.Reload()
    assert callback.n_logged > 0
    assert sorted(events.Tags()["images"]) == ["tabular/policy", "tabular/value", "tabular/visits"]
    assert [name for name, _, _ in table_maps(model)] == ["value", "policy", "visits"]
