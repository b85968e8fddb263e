"""DynaQ: Q-learning plus planning from a learned model (Sutton & Barto 8.2), and Dyna-Q+ (8.3).

A planning update is checked by hand; ``planning_steps=0`` is TabularQ bit for bit; the model
and the planning generator round-trip through the file and resume exactly; bad arguments and
damaged files are refused naming the problem. The Dyna Maze and a hand implementation of
Dyna-Q on it are in ``test_dyna_maze.py``.
"""

from __future__ import annotations

import io
import json
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import TinyChain, model_members, rezip
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.env_util import make_vec_env

from tabular_sb3 import DynaQ, TabularQ
from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.optimum import value_iteration
from tabular_sb3.common.tile_coding import TileCoding
from tabular_sb3.dyna_q.dyna_q import planning_generator

LR, GAMMA = 0.5, 0.9
INITIAL = np.array([[0.2, 0.1], [0.0, 0.3], [0.0, 0.0]])
# No exploration draws: the chain's greedy actions are fixed by INITIAL.
GREEDY = {"learning_rate": LR, "gamma": GAMMA, "exploration_initial_eps": 0.0, "exploration_final_eps": 0.0}
CONSTANT = {"learning_rate": 0.3, "exploration_fraction": 0.0, "exploration_final_eps": 0.2}


def chain_model(planning_steps: int, env: gym.Env | None = None, **kwargs: Any) -> DynaQ:
    model = DynaQ(env or TinyChain(), planning_steps=planning_steps, seed=0, **GREEDY, **kwargs)
    model.set_parameters({"policy": {"q_table": INITIAL}}, exact_match=False)
    return model


# ------------------------------------------------------------------------ the update, by hand
def test_one_planning_update_by_hand():
    # The first step stays in 0 (Q(0, 0) = 0.2 is greedy) with reward -1: the real update, then one
    # planning update of the only pair seen, with the same outcome.
    model = chain_model(1).learn(1)
    q00 = 0.2 + LR * (-1 + GAMMA * 0.2 - 0.2)  # the real step
    q00 = q00 + LR * (-1 + GAMMA * max(q00, 0.1) - q00)  # the planned one, from the updated table
    assert model.q_table[0, 0] == q00
    assert model.policy.visits[0, 0] == 2  # a visit count counts updates, real and planned
    assert model._n_updates == 2
    assert model.dyna_model.to_json() == {
        "rows": [0],
        "actions": [0],
        "rewards": [-1.0],
        "next_rows": [0],
        "terminated": [False],
        "last_seen": [1],
        "time": 1,
    }


def test_planning_draws_pairs_uniformly_from_the_planning_stream():
    # Three real steps on the chain, then each planning update takes pair int(u * seen) of the
    # pairs in the order first seen, u from the planning generator (one random(n) call a step).
    model = chain_model(3, TimeLimit(TinyChain(), max_episode_steps=50)).learn(6)
    q = INITIAL.copy()
    stream, dyna = planning_generator(0), model.dyna_model
    seen: list[tuple[int, int]] = []
    model_of: dict[tuple[int, int], tuple[float, int | None]] = {}

    def update(state: int, action: int, reward: float, following: int | None) -> None:
        target = reward if following is None else reward + GAMMA * q[following].max()
        q[state, action] = q[state, action] + LR * (target - q[state, action])

    state = 0
    for _ in range(6):
        action = int(np.argmax(q[state]))  # no ties on this table, no exploration
        following = state if action == 0 else state + 1
        reward, ended = (-1.0, False) if action == 0 else (float(following == 2), following == 2)
        update(state, action, reward, None if ended else following)
        if (state, action) not in model_of:
            seen.append((state, action))
        model_of[(state, action)] = (reward, None if ended else following)
        for u in stream.random(3):
            pair = seen[int(u * len(seen))]
            update(*pair, *model_of[pair])
        state = 0 if ended else following
    np.testing.assert_array_equal(model.q_table, q)
    assert [(r, a) for r, a in zip(dyna.rows, dyna.actions, strict=True)] == seen
    assert model._planning_rng.bit_generator.state == stream.bit_generator.state


def test_a_terminal_step_is_planned_without_bootstrap_and_a_truncated_one_with():
    terminal = chain_model(0).learn(3)  # 0 -> 0, 0 -> 1, then 1 -> 2 terminates
    assert terminal.dyna_model.to_json()["terminated"][-1] is True
    assert terminal.dyna_model.next_states[-1] is None
    truncated = chain_model(0, TimeLimit(TinyChain(), max_episode_steps=1)).learn(1)
    stored = truncated.dyna_model.to_json()
    # The truncated step is modelled as a non-terminal one to the truncated state.
    assert (stored["next_rows"], stored["terminated"]) == ([0], [False])


def test_dyna_q_plus_adds_kappa_sqrt_tau_to_planned_rewards():
    # Two pairs, then one planning update: its reward gets kappa * sqrt(time - last_seen).
    kappa = 0.25
    plain, bonus = chain_model(1).learn(2), chain_model(1, kappa=kappa).learn(2)
    # Both drew the same pairs (same planning stream); the bonus changes only what was planned.
    assert plain.dyna_model.to_json() == bonus.dyna_model.to_json()
    u = planning_generator(0).random(2)[1]  # step 2's draw (step 1 planned its only pair, tau 0)
    pair = int(u * 2)
    assert pair == 0  # seed 0 plans the first pair again, seen one step before: tau = 1
    tau = plain.dyna_model.time - plain.dyna_model.last_seen[pair]
    assert tau == 1
    assert bonus.q_table.sum() - plain.q_table.sum() == pytest.approx(LR * kappa * math.sqrt(tau), abs=1e-12)


def test_a_non_finite_planning_update_is_refused_naming_it():
    model = chain_model(1, kappa=1.5e308)  # finite, but not times sqrt(2)
    with pytest.raises(
        ValueError, match=r"non-finite TD update .*planning update 1 of 1 \(row \d, action \d"
    ):
        model.learn(10)
    assert np.isfinite(model.q_table).all()


# ---------------------------------------------------------------------- n = 0 is Q-learning
NO_PLANNING_CASES = {
    "FrozenLake": lambda cls, **kw: cls("FrozenLake-v1", seed=1, **kw).learn(5_000),
    "Taxi": lambda cls, **kw: cls("Taxi-v4", seed=2, **kw).learn(8_000),
    "CliffWalking": lambda cls, **kw: cls("CliffWalking-v1", seed=3, **kw).learn(5_000),
    "Blackjack-grid": lambda cls, **kw: cls("Blackjack-v1", seed=4, **kw).learn(5_000),
    "CartPole-grid": lambda cls, **kw: cls("CartPole-v1", seed=5, **kw).learn(3_000),
    "FrozenLake-3envs": lambda cls, **kw: cls(
        make_vec_env("FrozenLake-v1", n_envs=3, seed=0), seed=6, **kw
    ).learn(6_000),
    "float32": lambda cls, **kw: cls("FrozenLake-v1", seed=7, policy_kwargs={"dtype": "float32"}, **kw).learn(
        3_000
    ),
}


@pytest.mark.parametrize("case", list(NO_PLANNING_CASES))
def test_no_planning_is_tabular_q_bit_for_bit(case):
    run = NO_PLANNING_CASES[case]
    dyna, q_learning = run(DynaQ, planning_steps=0), run(TabularQ)
    np.testing.assert_array_equal(dyna.q_table, q_learning.q_table)
    np.testing.assert_array_equal(dyna.policy.visits, q_learning.policy.visits)
    assert dyna._rng.bit_generator.state == q_learning._rng.bit_generator.state
    assert (dyna.num_timesteps, dyna._n_updates) == (q_learning.num_timesteps, q_learning._n_updates)
    assert len(dyna.dyna_model) == np.count_nonzero(q_learning.policy.visits)  # the model still learns


def test_planning_leaves_the_explorers_stream_alone():
    planned = DynaQ("CliffWalking-v1", planning_steps=5, seed=0).learn(300)
    again = DynaQ("CliffWalking-v1", planning_steps=5, seed=0).learn(300)
    other_seed = DynaQ("CliffWalking-v1", planning_steps=5, seed=1).learn(300)
    np.testing.assert_array_equal(planned.q_table, again.q_table)
    assert not np.array_equal(planned.q_table, other_seed.q_table)
    assert planned._n_updates == 300 * 6
    fresh = planning_generator(0)
    assert planned._planning_rng.bit_generator.state != fresh.bit_generator.state
    assert planned._rng.bit_generator.state != planned._planning_rng.bit_generator.state


@pytest.mark.parametrize(
    ("env_id", "kwargs", "steps"),
    [("CliffWalking-v1", {}, 20_000), ("FrozenLake-v1", {"is_slippery": False}, 10_000)],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_greedy_actions_are_optimal_on_deterministic_envs(env_id, kwargs, steps, seed):
    # The oracle: Q* by value iteration. Exact ties count as optimal. (On the slippery lake the
    # last-outcome model replays single samples, and some greedy actions miss: docs/modules/dyna_q.md.)
    env = gym.make(env_id, **kwargs)
    model = DynaQ(
        env,
        planning_steps=10,
        learning_rate=0.5,
        gamma=0.99,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.1,
        exploration_fraction=0.5,
        seed=seed,
    ).learn(steps)
    optimum = value_iteration(env, gamma=0.99)
    states = np.arange(env.observation_space.n)
    visited = (model.policy.visits > 0).any(axis=1) & ~optimum.terminal
    greedy, _ = model.predict(states, deterministic=True)
    assert np.count_nonzero(visited) > 10
    assert optimum.optimal[states, greedy][visited].all()


# ------------------------------------------------------------------------------ resume
RESUME_CASES = {
    "Taxi-n5": ("Taxi-v4", {"planning_steps": 5}, 3_000),
    "FrozenLake-kappa": ("FrozenLake-v1", {"planning_steps": 3, "kappa": 0.01}, 3_000),
    "DynaMaze-n20": ("tabular_sb3/DynaMaze-v0", {"planning_steps": 20}, 1_500),
}


def model_for(case: str) -> tuple[DynaQ, int]:
    env_id, kwargs, steps = RESUME_CASES[case]
    return DynaQ(gym.make(env_id), q_init=(-1.0, 1.0), seed=0, **CONSTANT, **kwargs), steps


def assert_same_state(a: DynaQ, b: DynaQ) -> None:
    np.testing.assert_array_equal(a.q_table, b.q_table)
    np.testing.assert_array_equal(a.policy.visits, b.policy.visits)
    assert a.dyna_model.to_json() == b.dyna_model.to_json()
    assert a._planning_rng.bit_generator.state == b._planning_rng.bit_generator.state
    assert a._rng.bit_generator.state == b._rng.bit_generator.state
    for name in ("num_timesteps", "_episode_num", "_n_updates", "_pending_draws", "planning_steps", "kappa"):
        assert getattr(a, name) == getattr(b, name), name


@pytest.mark.parametrize("case", list(RESUME_CASES))
def test_two_learn_calls_equal_one(case):
    whole, steps = model_for(case)
    halves, _ = model_for(case)
    whole.learn(steps)
    halves.learn(steps // 3)
    halves.learn(steps - steps // 3, reset_num_timesteps=False)
    assert_same_state(whole, halves)


@pytest.mark.parametrize("case", list(RESUME_CASES))
def test_save_load_and_resume_equals_uninterrupted_learning(case, tmp_path):
    whole, steps = model_for(case)
    first, _ = model_for(case)
    whole.learn(steps)
    first.learn(steps // 2)
    first.save(tmp_path / "half.zip")
    loaded = DynaQ.load(tmp_path / "half.zip")
    assert (loaded.planning_steps, loaded.kappa) == (first.planning_steps, first.kappa)
    loaded.set_env(first.get_env(), force_reset=False)
    loaded.learn(steps - steps // 2, reset_num_timesteps=False)
    assert_same_state(whole, loaded)


def test_a_new_learn_call_keeps_the_model():
    model = DynaQ("FrozenLake-v1", planning_steps=2, seed=0).learn(500)
    seen = len(model.dyna_model)
    model.learn(500)  # reset_num_timesteps=True restarts the counters, not the table or the model
    assert len(model.dyna_model) >= seen
    assert model.dyna_model.time == 1_000


# ------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"planning_steps": -1}, ValueError, "planning_steps must be >= 0, got -1"),
        ({"planning_steps": 1.5}, TypeError, "planning_steps must be an int, got float 1.5"),
        ({"planning_steps": "5"}, TypeError, "planning_steps must be an int, got str"),
        ({"planning_steps": True}, TypeError, "planning_steps must be an int, got bool"),
        ({"kappa": -0.1}, ValueError, r"kappa must lie in \[0.0, inf\), got -0.1"),
        ({"kappa": math.inf}, ValueError, "kappa must be finite, got inf"),
        ({"kappa": math.nan}, ValueError, "kappa must be finite, got nan"),
        ({"kappa": "0.1"}, TypeError, "kappa must be a number, got str"),
        ({"trace_lambda": 0.5}, ValueError, "DynaQ has no eligibility traces"),
    ],
)
def test_bad_arguments_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        DynaQ("FrozenLake-v1", **kwargs)


@pytest.mark.parametrize("budget", [0, -3, 2**62 + 1, 1.5])
def test_a_refused_step_budget_leaves_the_model_and_its_stream(budget):
    model = DynaQ("FrozenLake-v1", planning_steps=3, seed=0).learn(200)
    before = (model.dyna_model.to_json(), model._planning_rng.bit_generator.state, model.q_table.copy())
    with pytest.raises((TypeError, ValueError), match="total_timesteps"):
        model.learn(budget, reset_num_timesteps=False)
    assert model.dyna_model.to_json() == before[0]
    assert model._planning_rng.bit_generator.state == before[1]
    np.testing.assert_array_equal(model.q_table, before[2])


@pytest.mark.parametrize(
    "make", [lambda: "MountainCar-v0", lambda: TileCoding(gym.make("MountainCar-v0"), tiles=4, n_tilings=4)]
)
def test_tile_coding_is_refused_saying_why(make):
    with pytest.raises(
        ValueError, match=r"DynaQ needs discrete states .*a tile-coded observation is several"
    ):
        DynaQ(make())


def test_a_preset_with_traces_runs_without_them():
    assert DynaQ("CliffWalking-v1").trace_lambda == 0.0


# ------------------------------------------------------------------------------ the file
def test_the_file_holds_the_model_as_json():
    model = DynaQ("FrozenLake-v1", planning_steps=2, kappa=0.5, seed=0).learn(300)
    data = json.loads(model_members(model)["data"])
    assert data["algorithm"] == "dyna_q"
    assert (data["planning_steps"], data["kappa"]) == (2, 0.5)
    assert data["dyna_model"] == model.dyna_model.to_json()
    assert data["planning_rng_state"] == model._planning_rng.bit_generator.state


def _model_edit(key: str, value: Any) -> Any:
    return lambda data: data["dyna_model"].__setitem__(key, value)


FILE_DEFECTS = {
    "row out of range": (
        lambda d: d["dyna_model"]["rows"].__setitem__(0, 16),
        r"dyna_model.rows\[0\] must be an int in \[0, 15\]",
    ),
    "action out of range": (
        lambda d: d["dyna_model"]["actions"].__setitem__(0, 4),
        r"dyna_model.actions\[0\] must be an int in \[0, 3\]",
    ),
    "next row out of range": (
        lambda d: d["dyna_model"]["next_rows"].__setitem__(d["dyna_model"]["terminated"].index(False), -1),
        r"dyna_model.next_rows\[\d+\] must be an int in \[0, 15\]",
    ),
    "lengths differ": (
        lambda d: d["dyna_model"]["rewards"].pop(),
        "dyna_model's lists must have one entry per pair seen",
    ),
    "reward not finite": (
        lambda d: d["dyna_model"]["rewards"].__setitem__(0, "inf"),
        r"dyna_model.rewards\[0\] must be a finite number",
    ),
    "next row of a terminal pair": (
        lambda d: d["dyna_model"]["next_rows"].__setitem__(d["dyna_model"]["terminated"].index(True), 3),
        r"must be null exactly where dyna_model.terminated\[\d+\] is true",
    ),
    "a pair twice": (
        lambda d: [d["dyna_model"][k].__setitem__(1, d["dyna_model"][k][0]) for k in ("rows", "actions")],
        r"dyna_model holds the pair \(row \d+, action \d+\) twice",
    ),
    "seen in the future": (_model_edit("time", 1), "dyna_model's lists must have one entry per pair seen"),
    "a key missing": (lambda d: d["dyna_model"].pop("last_seen"), "dyna_model must have the keys"),
    "not an object": (lambda d: d.__setitem__("dyna_model", [1, 2]), "dyna_model must be a JSON object"),
    "negative planning steps": (lambda d: d.__setitem__("planning_steps", -2), "planning_steps must be >= 0"),
    "negative kappa": (lambda d: d.__setitem__("kappa", -1.0), "kappa must be >= 0"),
    "bad planning generator": (
        lambda d: d["planning_rng_state"].__setitem__("bit_generator", "MT19937"),
        "planning_rng_state.bit_generator must be 'PCG64'",
    ),
    "no model": (lambda d: d.pop("dyna_model"), r"lacks the fields \['dyna_model'\]"),
}


@pytest.mark.parametrize("defect", list(FILE_DEFECTS))
def test_a_damaged_model_field_is_refused_naming_it(defect):
    edit, match = FILE_DEFECTS[defect]
    model = DynaQ(gym.make("FrozenLake-v1", is_slippery=False), planning_steps=2, seed=0).learn(400)
    assert True in model.dyna_model.to_json()["terminated"]  # the holes and the goal end episodes
    stored = model_members(model)
    data = json.loads(stored["data"])
    edit(data)
    stored["data"] = json.dumps(data).encode()
    with pytest.raises(InvalidModelFile, match=match):
        DynaQ.load(rezip(stored))


def test_custom_objects_reach_the_planning_steps_checked():
    buffer = io.BytesIO()
    DynaQ("FrozenLake-v1", planning_steps=2, seed=0).learn(100).save(buffer)
    assert DynaQ.load(io.BytesIO(buffer.getvalue()), custom_objects={"planning_steps": 7}).planning_steps == 7
    with pytest.raises(ValueError, match=r"custom_objects\['planning_steps'\] must be >= 0"):
        DynaQ.load(io.BytesIO(buffer.getvalue()), custom_objects={"planning_steps": -1})


# ------------------------------------------------------------------------------ the bench
def test_the_bench_gives_a_row_per_planning_steps(monkeypatch):
    from tabular_sb3.bench import bench_rows, format_report

    assert [variant["planning_steps"] for variant in DynaQ.bench_variants] == [0, 5, 50]

    monkeypatch.setattr(DynaQ, "bench_variants", ({"planning_steps": 0}, {"planning_steps": 2}))
    rows = bench_rows("CliffWalking-v1", steps=400, repeats=1, algorithms=("tabular_q", "dyna_q"))
    assert [(row["algorithm"], row.get("arguments")) for row in rows] == [
        ("tabular_q", None),
        ("dyna_q", {"planning_steps": 0}),
        ("dyna_q", {"planning_steps": 2}),
    ]
    report = {"date": "now", "machine": {"platform": "test", "cpus": 2}, "envs": rows, "vector": []}
    text = format_report(report)
    assert "| CliffWalking-v1, dyna_q planning_steps=2 |" in text
    assert "| CliffWalking-v1 | dyna_q planning_steps=0 |" in text
