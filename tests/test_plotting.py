"""tabular_sb3.plotting: the maps show the table over the real grid, curves, TensorBoard images."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from tabular_sb3 import DiscretizeObservation, TabularQ
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.plotting import (
    TabularFigureCallback,
    grid_q_values,
    plot_learning_curve,
    plot_policy_map,
    plot_success_rate,
    plot_value_map,
    plot_visit_map,
)


@pytest.fixture(scope="module")
def mountain_car() -> TabularQ:
    return TabularQ("MountainCar-v0", preset="lab", seed=0).learn(2_000)


def mesh_of(figure):
    return figure.axes[0].collections[0]


# ------------------------------------------------------------------------- the package boundary
def test_the_core_package_never_imports_plotting_and_plotting_names_its_extra():
    # One interpreter for both checks: starting one costs seconds (torch).
    code = (
        "import sys, pkgutil, importlib, tabular_sb3\n"
        # Not walk_packages: it imports every package it descends into, tabular_sb3.plotting too.
        "def walk(path, prefix):\n"
        "    for info in pkgutil.iter_modules(path, prefix):\n"
        "        if info.name != 'tabular_sb3.plotting':\n"
        "            module = importlib.import_module(info.name)\n"
        "            if info.ispkg:\n"
        "                walk(module.__path__, info.name + '.')\n"
        "walk(tabular_sb3.__path__, 'tabular_sb3.')\n"
        "tabular_sb3.TabularQ('MountainCar-v0').learn(300)\n"
        "print(sorted(m for m in sys.modules if m.startswith(('matplotlib', 'tabular_sb3.plotting'))))\n"
        "sys.modules['matplotlib'] = None  # as if it were not installed\n"
        "try:\n"
        "    import tabular_sb3.plotting\n"
        "except ImportError as error:\n"
        "    print(type(error).__name__, error)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    imported, error = result.stdout.strip().split("\n")
    assert imported == "[]"
    assert error.startswith("ModuleNotFoundError")
    assert 'pip install "tabular-sb3[plot]"' in error


# ------------------------------------------------------------------------------------ the grid
def test_grid_q_values_read_the_table_through_q_values(mountain_car):
    values = grid_q_values(mountain_car)
    np.testing.assert_array_equal(values, mountain_car.q_table.reshape(19, 15, 3))
    assert mountain_car.discretizer.clip_counts.tolist() == [0, 0]


def test_grid_q_values_of_a_multidiscrete_table():
    env = DiscretizeObservation(gym.make("MountainCar-v0"), bins=(4, 3), multidiscrete=True)
    model = TabularQ(env, q_init=(-1.0, 1.0), seed=0)
    np.testing.assert_array_equal(grid_q_values(model), model.q_table)


class CentreValues:
    """A model whose values are a function of the raw observation, as a tile-coded one would be."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float64)

    def __init__(self) -> None:
        self.seen: np.ndarray | None = None

    def q_values(self, observations):
        self.seen = np.asarray(observations)
        return np.stack([self.seen[:, 0], self.seen[:, 1]], axis=1)


def test_a_model_without_a_table_gets_the_real_cell_centres():
    grid = Discretizer([2, 4], [-1.0, 0.0], [1.0, 2.0])
    model = CentreValues()
    values = grid_q_values(model, discretizer=grid)
    assert values.shape == (2, 4, 2)
    np.testing.assert_allclose(values[:, 0, 0], [-0.5, 0.5])
    np.testing.assert_allclose(values[0, :, 1], [0.25, 0.75, 1.25, 1.75])
    figure = plot_value_map(model, discretizer=grid)
    np.testing.assert_allclose(mesh_of(figure).get_array().reshape(4, 2).T, values.max(axis=-1))
    assert figure.axes[0].get_xlabel() == "dimension 0"  # no env to name the axes after


def test_axis_names_come_from_the_env_of_a_model_built_from_an_env_object():
    model = TabularQ(DiscretizeObservation(gym.make("MountainCar-v0"), bins=(4, 3)))
    assert model.env_spec is None
    axes = plot_value_map(model).axes[0]
    assert (axes.get_xlabel(), axes.get_ylabel()) == ("position", "velocity")


def test_without_a_grid_the_error_says_what_to_pass():
    with pytest.raises(ValueError, match="pass the grid to draw over as discretizer="):
        plot_value_map(TabularQ("Blackjack-v1"))  # FrozenLake's is drawn on its map


# -------------------------------------------------------------------------------------- the maps
def test_value_map_spans_the_real_axis_values(mountain_car):
    figure = plot_value_map(mountain_car, mask_unvisited=False)
    mesh = mesh_of(figure)
    corners = mesh.get_coordinates()  # (rows + 1, columns + 1, 2): velocity edges by position edges
    assert corners.shape == (16, 20, 2)
    np.testing.assert_allclose(corners[0, 0], [-1.2, -0.07], atol=1e-6)
    np.testing.assert_allclose(corners[-1, -1], [0.6, 0.07], atol=1e-6)
    # The lab's rounding grid: the cell of position index 1 starts half a spacing above low.
    np.testing.assert_allclose(corners[0, 1, 0], -1.15, atol=1e-6)
    shown = mesh.get_array().reshape(15, 19).T
    np.testing.assert_allclose(shown, mountain_car.q_table.reshape(19, 15, 3).max(axis=-1))
    axes = figure.axes[0]
    assert (axes.get_xlabel(), axes.get_ylabel()) == ("position", "velocity")


@pytest.mark.parametrize("draw", [plot_value_map, plot_policy_map], ids=["value", "policy"])
@pytest.mark.parametrize("mask_unvisited", [None, True])
def test_maps_grey_out_unvisited_states_by_default(mountain_car, draw, mask_unvisited):
    visited = mountain_car.policy.visits.reshape(19, 15, 3).sum(axis=-1) > 0
    assert 0 < visited.sum() < visited.size
    figure = draw(mountain_car, mask_unvisited=mask_unvisited)
    shown = mesh_of(figure).get_array()
    mask = np.ma.getmaskarray(shown).reshape(15, 19).T
    np.testing.assert_array_equal(mask, ~visited)
    # The masked cells show the axes' grey background, and the colour bar says what grey means.
    assert figure.axes[0].get_facecolor()[:3] == pytest.approx((0.82, 0.82, 0.82))
    assert "grey: never visited" in figure.axes[1].get_ylabel()
    # The cells shown are the table's.
    table = mountain_car.q_table.reshape(19, 15, 3)
    expected = table.max(axis=-1) if draw is plot_value_map else table.argmax(axis=-1)
    np.testing.assert_allclose(np.ma.getdata(shown).reshape(15, 19).T[visited], expected[visited])


@pytest.mark.parametrize("draw", [plot_value_map, plot_policy_map], ids=["value", "policy"])
def test_maps_show_every_cell_when_asked_or_without_visit_counts(mountain_car, draw):
    figure = draw(mountain_car, mask_unvisited=False)
    assert not np.ma.getmaskarray(mesh_of(figure).get_array()).any()
    assert "grey" not in figure.axes[1].get_ylabel()
    grid = Discretizer([2, 4], [-1.0, 0.0], [1.0, 2.0])
    assert not np.ma.getmaskarray(mesh_of(draw(CentreValues(), discretizer=grid)).get_array()).any()
    with pytest.raises(ValueError, match="the model has no visit counts"):
        draw(CentreValues(), discretizer=grid, mask_unvisited=True)
    with pytest.raises(TypeError, match="mask_unvisited must be True, False or None"):
        draw(mountain_car, mask_unvisited="yes")


def test_a_fresh_model_is_all_grey_and_a_tile_coded_one_is_greyed_where_no_tile_was_visited():
    fresh = TabularQ("MountainCar-v0", preset="lab", seed=0)
    assert np.ma.getmaskarray(mesh_of(plot_value_map(fresh)).get_array()).all()
    tiles = TabularQ("MountainCar-v0", seed=0).learn(400)
    mask = np.ma.getmaskarray(mesh_of(plot_value_map(tiles)).get_array())
    assert 0 < mask.sum() < mask.size


def test_policy_map_shows_the_greedy_action(mountain_car):
    figure = plot_policy_map(mountain_car, mask_unvisited=False)
    shown = mesh_of(figure).get_array().reshape(15, 19).T
    np.testing.assert_array_equal(shown, mountain_car.q_table.reshape(19, 15, 3).argmax(axis=-1))
    labels = [label.get_text() for label in figure.axes[1].get_yticklabels()]
    assert labels == ["push left", "no push", "push right"]
    custom = plot_policy_map(mountain_car, action_names=["L", "0", "R"], dim_names=["x", "v"])
    assert [label.get_text() for label in custom.axes[1].get_yticklabels()] == ["L", "0", "R"]
    assert custom.axes[0].get_xlabel() == "x"
    with pytest.raises(ValueError, match="action_names has 2 names but there are 3 actions"):
        plot_policy_map(mountain_car, action_names=["L", "R"])


def test_visit_map_sums_over_actions_and_other_dimensions():
    model = TabularQ("CartPole-v0", preset="lab", seed=0).learn(1_000)
    visits = model.policy.visits.reshape(20, 20, 20, 20, 2).sum(axis=(0, 1, 4))
    figure = plot_visit_map(model, dims=(2, 3), log_scale=False)
    shown = mesh_of(figure).get_array()
    np.testing.assert_array_equal(np.ma.filled(shown, 0).reshape(20, 20).T, visits)
    assert np.ma.getmaskarray(shown).reshape(20, 20).T.tolist() == (visits == 0).tolist()
    swapped = mesh_of(plot_visit_map(model, dims=(3, 2), log_scale=False)).get_array()
    np.testing.assert_array_equal(np.ma.filled(swapped, 0).reshape(20, 20), visits)
    assert figure.axes[0].get_xlabel() == "pole angle"
    assert int(visits.sum()) == model.num_timesteps


@pytest.mark.parametrize("log_scale", [True, False], ids=["log", "linear"])
def test_visit_maps_share_a_colour_scale_through_vmax(mountain_car, log_scale):
    top = float(mountain_car.policy.visits.sum(axis=-1).max())
    alone = mesh_of(plot_visit_map(mountain_car, log_scale=log_scale)).norm
    assert alone.vmax == top
    shared = mesh_of(plot_visit_map(mountain_car, log_scale=log_scale, vmax=10 * top)).norm
    assert shared.vmax == 10 * top
    assert shared.vmin == alone.vmin


@pytest.mark.parametrize("vmax", [0, -1.0, float("nan"), True, "10"])
def test_visit_map_refuses_a_bad_vmax(mountain_car, vmax):
    with pytest.raises(ValueError, match="vmax must be a positive number"):
        plot_visit_map(mountain_car, vmax=vmax)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda m: plot_value_map(m), "a value map needs a 2-D grid"),
        (lambda m: plot_visit_map(m), "choose two with dims"),
        (lambda m: plot_visit_map(m, dims=(1, 1)), "two different dimensions"),
        (lambda m: plot_visit_map(m, dims=(0, 4)), "two different dimensions"),
    ],
)
def test_maps_refuse_what_they_cannot_draw(call, message):
    with pytest.raises(ValueError, match=message):
        call(TabularQ("CartPole-v0", preset="lab"))


def test_maps_draw_into_given_axes(mountain_car):
    from matplotlib.figure import Figure

    figure = Figure()
    left, right = figure.subplots(1, 2)
    assert plot_value_map(mountain_car, ax=left) is figure
    assert plot_visit_map(mountain_car, ax=right, title=None) is figure
    assert right.get_title() == ""


# ------------------------------------------------------------------------------ learning curves
def record(episode: int, returns: list[float], success_rate: float | None) -> dict:
    return {
        "episode": episode,
        "timestep": episode * 200,
        "mean_reward": float(np.mean(returns)),
        "episode_rewards": returns,
        "success_rate": success_rate,
    }


def test_learning_curve_blocks_and_tests():
    history = [record(100, [-200.0, -180.0, -160.0, -140.0, -120.0], 0.8), record(200, [-150.0] * 5, 1.0)]
    returns = [-200.0] * 100 + [-100.0] * 100 + [-50.0] * 10
    figure = plot_learning_curve(history, returns, window=100, label="lab")
    axes = figure.axes[0]
    blocks, tests = axes.lines
    assert blocks.get_xydata().tolist() == [[100.0, -200.0], [200.0, -100.0], [210.0, -50.0]]
    assert tests.get_xydata().tolist() == [[100.0, -160.0], [200.0, -150.0]]
    band = axes.collections[0].get_paths()[0].vertices
    assert band[:, 1].min() == -180.0  # the 25th percentile of the first test
    assert band[:, 1].max() == -140.0  # its 75th percentile
    assert all(text.get_text().startswith("lab: ") for text in axes.get_legend().get_texts())
    by_step = plot_learning_curve(history, x="timestep")
    assert by_step.axes[0].lines[0].get_xdata().tolist() == [20_000.0, 40_000.0]
    assert by_step.axes[0].get_xlabel() == "training steps"


def test_learning_curve_checks_its_arguments():
    with pytest.raises(ValueError, match="give history, episode_returns or both"):
        plot_learning_curve()
    with pytest.raises(ValueError, match="window must be a positive int"):
        plot_learning_curve(episode_returns=[1.0], window=0)
    with pytest.raises(ValueError, match="x must be 'episode'"):
        plot_learning_curve([record(1, [1.0], None)], [1.0], x="timestep")


def test_success_rate_skips_unknown_rates():
    history = [record(100, [0.0], 0.25), record(200, [0.0], None), record(300, [0.0], 1.0)]
    line = plot_success_rate(history).axes[0].lines[0]
    assert line.get_xydata().tolist() == [[100.0, 25.0], [300.0, 100.0]]


# ---------------------------------------------------------------------------------- TensorBoard
def images_in(run_dir) -> dict[str, list[int]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir), size_guidance={"images": 0})
    events.Reload()
    return {tag: [event.step for event in events.Images(tag)] for tag in events.Tags()["images"]}


def test_figure_callback_logs_images_every_n_dumps(tmp_path):
    model = TabularQ("MountainCar-v0", preset="lab", seed=0, tensorboard_log=str(tmp_path))
    callback = TabularFigureCallback(every_dumps=2)
    model.learn(1_000, callback=callback, log_interval=1)  # 5 episodes of 200 steps: 5 dumps
    assert (callback.n_dumps, callback.n_logged) == (5, 2)
    logged = images_in(tmp_path / "TabularQ_1")
    # Dumps 2 and 4, after episodes of 200 steps; their steps are those of the scalars.
    assert logged == {f"tabular/{name}": [400, 800] for name in ("value", "policy", "visits")}
    assert "dump" not in vars(model.logger)  # the logger is left as it was


def test_figure_callback_on_a_4d_grid_logs_visits_and_skips_without_tensorboard(tmp_path):
    model = TabularQ("CartPole-v0", preset="lab", seed=0, tensorboard_log=str(tmp_path))
    callback = TabularFigureCallback(every_dumps=1, plot_kwargs={"visits": {"dims": (2, 3)}})
    model.learn(300, callback=callback, log_interval=2)
    logged = images_in(tmp_path / "TabularQ_1")
    assert list(logged) == ["tabular/visits"]
    assert len(logged["tabular/visits"]) == callback.n_dumps > 0

    quiet = TabularFigureCallback(every_dumps=1)
    TabularQ("MountainCar-v0", preset="lab", seed=0).learn(400, callback=quiet, log_interval=1)
    assert quiet.n_dumps == 2
    assert quiet.n_logged == 0  # no TensorBoard output: nothing drawn


def test_figure_callback_checks_its_arguments():
    with pytest.raises(ValueError, match="every_dumps must be a positive int"):
        TabularFigureCallback(every_dumps=0)
    with pytest.raises(ValueError, match=r"unknown plots \['values'\]"):
        TabularFigureCallback(plots=["values"])
