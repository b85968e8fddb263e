"""The lab examples and the notebook: they run, print the lab's lines and write valid pictures.

The scripts run as subprocesses with tiny budgets, in both modes; the as-written wrappers are
checked in process against the lab's own expressions.
"""

from __future__ import annotations

import importlib
import os
import pathlib
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image
from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3 import EarlyTerminationPenalty, TabularQ
from tabular_sb3.common.presets import get_preset

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
LAB_LINE = re.compile(r"^Episode (\d+) Average Reward: (-?[\d.]+) Epsilon ([\d.]+)$", re.MULTILINE)
TEST_LINES = re.compile(
    r"^Testing at Episode (\d+):\n\t Successful Runs: (\d+)/(\d+)\n\t Average Steps: ([\d.]+)$", re.MULTILINE
)
SUMMARY = re.compile(
    r"^(Lab \(as (?:intended|written)\)|Preset 'default'), .*: greedy mean (-?[\d.]+) ", re.MULTILINE
)


def run_example(script: str, *args: str, out: pathlib.Path) -> str:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}
    # The examples import tabular_sb3 from this checkout, as the test process does.
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
        check=False,
    )
    assert result.returncode == 0, f"{script} failed:\n{result.stdout}\n{result.stderr}"
    return result.stdout


def check_png(path: pathlib.Path, min_size: tuple[int, int] = (300, 200)) -> None:
    with Image.open(path) as image:
        image.verify()  # a truncated or corrupt file raises here
    with Image.open(path) as image:
        assert image.format == "PNG"
        assert image.width >= min_size[0], image.size
        assert image.height >= min_size[1], image.size
        colours = image.convert("RGB").getcolors(maxcolors=1_000_000)
        assert colours is None or len(colours) > 10, f"{path.name} is nearly blank"


@pytest.fixture(scope="module")
def examples_path():
    sys.path.insert(0, str(EXAMPLES))
    yield
    sys.path.remove(str(EXAMPLES))


@pytest.fixture(scope="module")
def cartpole_lab(examples_path):
    return importlib.import_module("cartpole_lab")


@pytest.fixture(scope="module")
def lab_common(examples_path):
    return importlib.import_module("lab_common")


@pytest.fixture(scope="module")
def mountain_car_lab(examples_path):
    return importlib.import_module("mountain_car_lab")


# ------------------------------------------------------------------------------ MountainCar
@pytest.mark.parametrize("as_written", [False, True], ids=["as-intended", "as-written"])
def test_mountain_car_lab_runs_and_prints_the_lab_lines(tmp_path, as_written):
    args = ["--episodes", "20", "--print-every", "10", "--test-every", "10"]
    args += ["--test-episodes", "3", "--eval-episodes", "5"]
    out = run_example("mountain_car_lab.py", *args, *(["--as-written"] if as_written else []), out=tmp_path)

    assert ("as written" in out.splitlines()[0]) == as_written
    assert "Box([-1.2  -0.07], [0.6  0.07], (2,), float32)" in out
    assert "[19 15]" in out  # the lab's num_states
    lines = LAB_LINE.findall(out)
    # Two lines for the lab, then two for the preset; the lab's epsilon is 0.8 * (1 - n / 20).
    assert [(episode, epsilon) for episode, _, epsilon in lines] == [
        ("10", "0.4"),
        ("20", "0.0"),
        ("10", "0.0"),
        ("20", "0.0"),
    ]
    for _, reward, _ in lines:
        assert -200.0 <= float(reward) <= -100.0
    summaries = SUMMARY.findall(out)
    mode = "as written" if as_written else "as intended"
    assert [name for name, _ in summaries] == [f"Lab ({mode})", "Preset 'default'"]
    assert re.search(r"success \d+/5 \(\d+%\), returns min/Q1/median/Q3/max (-?[\d.]+/){4}-?[\d.]+;", out)

    for name in ("rewards", "tests", "value", "policy", "visits"):
        check_png(tmp_path / f"mountain_car_{name}.png")
    steps = int(re.search(r"Greedy episode of the lab's model: return -?\d+ in (\d+) steps", out).group(1))
    with Image.open(tmp_path / "mountain_car_greedy.gif") as gif:
        assert gif.format == "GIF"
        assert gif.size == (600, 400)
        assert gif.n_frames == steps + 1  # the reset frame, then one per step
        gif.seek(gif.n_frames - 1)
        assert len(gif.convert("RGB").getcolors(maxcolors=100_000)) > 2
        # The step counter in the corner changes from the first frame to the last.
        last = np.asarray(gif.convert("RGB"))[:30, :200]
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))[:30, :200]
        assert (first < 100).any()  # dark text
        assert (first != last).any()


def test_a_labelled_frame_changes_only_its_corner(lab_common):
    frame = np.full((400, 600, 3), 200, dtype=np.uint8)
    one, two = (
        lab_common.label_frame(frame, "step 1  return -1"),
        lab_common.label_frame(frame, "step 2  return -2"),
    )
    assert one.shape == frame.shape
    assert one.dtype == np.uint8
    changed = np.argwhere((one != frame).any(axis=-1))
    assert changed[:, 0].max() < 40
    assert changed[:, 1].max() < 300
    assert (one != two).any()
    assert (frame == 200).all()  # the frame itself is left as it was


@pytest.mark.parametrize("script", ["mountain_car_lab", "cartpole_lab"])
def test_quick_sets_a_small_budget_and_explicit_options_win(examples_path, script):
    module = importlib.import_module(script)
    quick = vars(module.parse_args(["--quick"]))
    assert {name: quick[name] for name in module.QUICK} == module.QUICK
    full = vars(module.parse_args([]))
    assert {name: full[name] for name in module.FULL} == module.FULL
    assert module.QUICK["episodes"] < module.FULL["episodes"]
    mixed = module.parse_args(["--quick", "--episodes", "40"])
    assert mixed.episodes == 40
    assert mixed.test_every == module.QUICK["test_every"]
    with pytest.raises(SystemExit):
        module.parse_args(["--quick", "--test-every", "0"])


def test_mountain_car_quick_runs(tmp_path):
    out = run_example("mountain_car_lab.py", "--quick", out=tmp_path)
    assert "--quick: 300 episodes" in out
    assert [episode for episode, _, _ in LAB_LINE.findall(out)] == [
        "50",
        "100",
        "150",
        "200",
        "250",
        "300",
    ] * 2
    check_png(tmp_path / "mountain_car_value.png")


# ------------------------------------------------------------------------------ CartPole
def check_cartpole_output(out: str, env_id: str, episodes: int, test_every: int, runs: int, as_written: bool):
    assert ("as written" in out.splitlines()[0]) == as_written
    assert "pole angular velocity: +-4" in out
    assert "cart position: +-4.8" in out
    limit = 200 if env_id == "CartPole-v0" else 500
    assert f"a successful run lasts {limit} steps" in out
    tests = TEST_LINES.findall(out)
    lab_tests = [episode for episode, *_ in tests][: episodes // test_every]
    assert lab_tests == [str(n) for n in range(test_every, episodes + 1, test_every)]
    for _, successes, n_runs, steps in tests:
        assert int(n_runs) == runs
        assert 0 <= int(successes) <= runs
        assert 8 <= float(steps) <= limit
    mode = "as written" if as_written else "as intended"
    assert [name for name, _ in SUMMARY.findall(out)] == [f"Lab ({mode})", "Preset 'default'"]


@pytest.mark.parametrize("as_written", [False, True], ids=["as-intended", "as-written"])
def test_cartpole_lab_runs_and_prints_the_lab_tests(tmp_path, as_written):
    args = ["--episodes", "300", "--test-every", "100", "--test-runs", "5", "--eval-episodes", "5"]
    out = run_example("cartpole_lab.py", *args, *(["--as-written"] if as_written else []), out=tmp_path)
    check_cartpole_output(out, "CartPole-v0", 300, 100, 5, as_written)
    for name in ("tests", "visits"):
        check_png(tmp_path / f"cartpole_{name}.png")


@pytest.mark.parametrize("as_written", [False, True], ids=["as-intended", "as-written"])
def test_cartpole_lab_on_v1_succeeds_at_500_steps(cartpole_lab, tmp_path, capsys, as_written):
    # In process, to spare a second interpreter start; the v0 runs above are the subprocess ones.
    args = ["--env", "CartPole-v1", "--episodes", "40", "--test-every", "20", "--test-runs", "2"]
    args += ["--eval-episodes", "2", "--out", str(tmp_path), *(["--as-written"] if as_written else [])]
    runs = cartpole_lab.main(args)
    check_cartpole_output(capsys.readouterr().out, "CartPole-v1", 40, 20, 2, as_written)
    for run in runs.values():
        assert run.model.get_env().get_attr("spec")[0].max_episode_steps == 500
        successes = run.evaluation.successes
        assert successes.tolist() == (run.evaluation.lengths >= 500).tolist()
    check_cartpole_figures(cartpole_lab, runs["lab"], runs["preset"])


def check_cartpole_figures(cartpole_lab, lab, preset):
    # Matched on env steps, the lab and the preset are drawn against env steps.
    tests = cartpole_lab.tests_figure((lab, preset), x="timestep")
    for ax in tests.axes:
        assert ax.get_xlabel() == "training steps"
    assert tests.axes[1].lines[0].get_xdata().tolist() == [r["timestep"] for r in lab.tests.history]
    # The visit maps: one range of the two dimensions, one colour scale.
    visits = cartpole_lab.visits_figure((lab, preset))
    maps = [ax for ax in visits.axes if ax.get_label() != "<colorbar>"]
    assert len(maps) == 2
    assert maps[0].get_xlim() == maps[1].get_xlim() == (-0.418, 0.418 + 0.836 / 19)
    assert maps[0].get_ylim() == maps[1].get_ylim()
    norms = [ax.collections[0].norm for ax in maps]
    assert norms[0].vmax == norms[1].vmax
    counts = [
        run.model.policy.visits.sum(axis=-1).reshape(run.model.discretizer.bins) for run in (lab, preset)
    ]
    assert norms[0].vmax == max(float(c.sum(axis=(0, 1)).max()) for c in counts)


def test_cartpole_help_says_the_full_budget_takes_minutes(cartpole_lab, capsys):
    with pytest.raises(SystemExit):
        cartpole_lab.parse_args(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "this takes minutes" in help_text
    assert "--episodes EPISODES" in help_text
    assert "{CartPole-v0,CartPole-v1}" in help_text


# --------------------------------------------------------------------- the as-written wrappers
def test_wrap_around_reproduces_digitize_minus_one(cartpole_lab):
    rng = np.random.default_rng(0)
    bounds = np.array([4.8, 4.0, 0.418, 4.0])
    observations = (rng.uniform(-1.6, 1.6, size=(2000, 4)) * bounds).astype(np.float32)
    env = cartpole_lab.make_test_env("CartPole-v0", as_written=True)
    wrap, discretize = env.env, env  # DiscretizeObservation(DigitizeWrapAround(...))
    assert type(wrap).__name__ == "DigitizeWrapAround"
    bins = [np.linspace(-b, b, 20) for b in bounds]
    wrapped_any = False
    for obs in observations:
        lab = tuple(int(np.digitize(obs[i], bins[i]) - 1) for i in range(4))
        # The lab indexes Q with -1: the last of 20 bins.
        expected = tuple(k % 20 for k in lab)
        assert discretize.discretizer.indices(wrap.observation(obs)) == expected
        wrapped_any |= -1 in lab
    assert wrapped_any


def test_as_intended_env_is_the_lab_preset(cartpole_lab):
    preset_model = TabularQ("CartPole-v0", preset="lab")
    built = cartpole_lab.make_lab_model("CartPole-v0", as_written=False, seed=0)
    assert built.env_spec.preset == "lab"
    assert cartpole_lab.make_lab_model("CartPole-v1", as_written=False, seed=0).discretizer == (
        preset_model.discretizer
    )
    as_written = cartpole_lab.make_lab_model("CartPole-v0", as_written=True, seed=0)
    assert as_written.discretizer == preset_model.discretizer
    assert as_written.exploration_rate == 1.0
    assert as_written.exploration_schedule(0.0) == 1.0  # random to the end, as the printed code
    lab = get_preset("CartPole-v0", "lab").hyperparameters
    assert (as_written.learning_rate, as_written.gamma) == (lab["learning_rate"], lab["gamma"])


class Floating(gym.Env):
    """Never terminates: episodes end at the time limit only."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 1.0, False, False, {}


def rewards_of_one_episode(env: gym.Env, seed: int) -> list[float]:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    rewards, done = [], False
    while not done:
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        rewards.append(float(reward))
        done = terminated or truncated
    return rewards


def test_steps_below_penalty_is_the_lab_line(cartpole_lab):
    # On CartPole-v0 it is the package's EarlyTerminationPenalty with penalize_truncation=True ...
    for seed in range(20):
        verbatim = cartpole_lab.StepsBelowPenalty(gym.make("CartPole-v0"))
        package = EarlyTerminationPenalty(gym.make("CartPole-v0"), -375.0, penalize_truncation=True)
        assert rewards_of_one_episode(verbatim, seed) == rewards_of_one_episode(package, seed)
    # ... including at the 200-step time limit, which `steps < 200` (199 before it) penalises;
    short = cartpole_lab.StepsBelowPenalty(gym.wrappers.TimeLimit(Floating(), 200))
    assert rewards_of_one_episode(short, 0)[-1] == -375.0
    # but a 500-step limit (CartPole-v1) comes after 499 steps, which the lab does not penalise.
    long = cartpole_lab.StepsBelowPenalty(gym.wrappers.TimeLimit(Floating(), 500))
    assert rewards_of_one_episode(long, 0) == [1.0] * 500


class Transitions(BaseCallback):
    """Records every (row, action, reward, next row) that TabularQ is about to learn."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[int, int, float, int]] = []

    def _on_training_start(self) -> None:
        self.last = int(self.model._last_obs[0])

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        new = int(self.locals["new_obs"][0])
        following = int(info["terminal_observation"]) if self.locals["dones"][0] else new
        self.rows.append(
            (self.last, int(self.locals["actions"][0]), float(self.locals["rewards"][0]), following)
        )
        self.last = new
        return True


def lab_update_replay(q_init: np.ndarray, transitions, lr: float, gamma: float) -> np.ndarray:
    """The lab's printed update, with no terminal check, replayed on recorded transitions."""
    q = q_init.reshape(-1, q_init.shape[-1]).copy()
    for row, action, reward, following in transitions:
        q[row, action] = (1 - lr) * q[row, action] + lr * (reward + gamma * np.max(q[following]))
    return q.reshape(q_init.shape)


@pytest.mark.parametrize("as_written", [True, False])
def test_as_written_learns_the_printed_update(cartpole_lab, as_written):
    model = cartpole_lab.make_lab_model("CartPole-v0", as_written=as_written, seed=0)
    q_init = model.q_table.copy()
    transitions = Transitions()
    model.learn(3_000, callback=transitions)
    falls = sum(reward == -375.0 for _, _, reward, _ in transitions.rows)
    assert falls > 20
    replay = lab_update_replay(q_init, transitions.rows, model.learning_rate, model.gamma)
    if as_written:
        # Bootstrapping through falls, as printed: the same table, up to float rounding.
        np.testing.assert_allclose(model.q_table, replay, rtol=0, atol=1e-9)
    else:
        # As intended a fall is terminal; the printed update differs there.
        assert np.abs(model.q_table - replay).max() > 1e-3


def test_stop_after_episodes_learns_every_step_of_the_last_episode(lab_common):
    model = TabularQ("CartPole-v1", seed=0)
    model.learn(10**6, callback=lab_common.StopAfterEpisodes(7))
    lengths = [info["l"] for info in model.ep_info_buffer]
    assert len(lengths) == 7 == model._episode_num
    assert model._n_updates == sum(lengths) == int(model.policy.visits.sum())
    assert model.num_timesteps == sum(lengths) + 1  # the step that stopped it is not learned


# ------------------------------------------------------------------------------ the notebook
def test_notebook_runs_headless_with_tiny_budgets(tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("LABS_BUDGET", "tiny")
    monkeypatch.setenv("LABS_OUT", str(tmp_path))
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    notebook = nbformat.read(EXAMPLES / "labs.ipynb", as_version=4)
    assert all(not cell.get("outputs") for cell in notebook.cells if cell.cell_type == "code"), (
        "commit the notebook without outputs"
    )
    client = NotebookClient(
        notebook, timeout=240, kernel_name="python3", resources={"metadata": {"path": str(EXAMPLES)}}
    )
    client.execute()

    text = "".join(
        output.get("text", "")
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "stream" and output.name == "stdout"
    )
    assert LAB_LINE.search(text)
    assert TEST_LINES.search(text)
    names = [name for name, _ in SUMMARY.findall(text)]
    # MountainCar's preset, then CartPole's lab in both modes and its preset.
    assert names == ["Preset 'default'", "Lab (as intended)", "Lab (as written)", "Preset 'default'"]
    outputs = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]
    shown = [
        kind
        for output in outputs
        if output.output_type == "display_data"
        for kind in output.get("data", {})
        if kind.startswith("image/")
    ]
    # Five MountainCar figures and its GIF; CartPole's two of both modes, the full budget's, the preset's two.
    assert sorted(shown) == ["image/gif"] + ["image/png"] * 10
    check_png(tmp_path / "mountain_car_value.png")
    with Image.open(tmp_path / "mountain_car_greedy.gif") as gif:
        assert gif.n_frames > 1
    for name in ("modes_tests", "modes_visits", "tests", "visits"):
        check_png(tmp_path / f"cartpole_{name}.png")
    # Nothing but what the cells print and show: no stray value, no warning on stderr.
    assert [output.output_type for output in outputs if output.output_type == "execute_result"] == []
    errors = [output.text for output in outputs if output.output_type == "stream" and output.name == "stderr"]
    assert errors == []
