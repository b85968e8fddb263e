"""The one explorer: ``learn`` and ``predict(deterministic=False)`` draw epsilon-greedy actions alike."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from tabular_sb3 import TabularQ
from tabular_sb3.common.tabular.explorer import DRAW_BLOCK, EpsilonGreedy


@pytest.mark.parametrize(
    ("env_id", "epsilon"), [("Taxi-v4", 0.3), ("MountainCar-v0", 0.5), ("FrozenLake-v1", 0.0)]
)
def test_predict_draws_what_the_learn_loop_explorer_draws(env_id, epsilon):
    model = TabularQ(env_id, seed=0).learn(1_500)
    model.exploration_rate = epsilon
    batch = np.repeat(model.get_env().reset(), 50, axis=0)
    rng, pending = copy.deepcopy(model._rng), list(model._pending_draws)
    explorer = EpsilonGreedy(model.policy.n_actions, rng, pending)
    rows, _ = model.policy.obs_to_index(batch)
    states = rows.reshape(len(rows), -1).tolist()
    expected = [explorer.choose(state, epsilon, model.policy.state_values) for state in states]

    actions, _ = model.predict(batch, deterministic=False)
    assert actions.tolist() == [action + model.policy.action_start for action in expected]
    assert model._pending_draws == explorer.pending()
    assert model._rng.bit_generator.state == rng.bit_generator.state


def test_greedy_ties_go_to_the_lowest_action_and_epsilon_greedy_ties_are_shared(tiny_chain):
    model = TabularQ(tiny_chain, seed=0, exploration_initial_eps=0.0, exploration_final_eps=0.0)
    states = np.zeros(400, dtype=np.int64)  # a zero table: both actions tie everywhere
    assert set(model.predict(states, deterministic=True)[0].tolist()) == {0}
    chosen = model.predict(states, deterministic=False)[0]
    assert 150 < np.count_nonzero(chosen) < 250  # ties broken at random, half each


def test_epsilon_greedy_predictions_are_part_of_the_saved_draw_stream(tmp_path):
    model = TabularQ("Taxi-v4", seed=0).learn(2_000)
    model.predict(np.arange(40), deterministic=False)
    model.save(tmp_path / "model")
    loaded = TabularQ.load(tmp_path / "model")
    assert loaded.predict(np.arange(40), deterministic=False)[0].tolist() == (
        model.predict(np.arange(40), deterministic=False)[0].tolist()
    )


@pytest.mark.parametrize("epsilon", [0.0, 0.3, 1.0])
def test_not_tracking_greedy_changes_no_choice_and_no_draw(epsilon):
    rng = np.random.default_rng(5)
    table = rng.integers(0, 3, size=(20, 4)).astype(float).tolist()  # many ties
    explorers = [EpsilonGreedy(4, np.random.default_rng(0), []) for _ in range(2)]
    explorers[1].track_greedy = False
    states = rng.integers(0, 20, size=3_000).tolist()
    for state in states:
        tracked, untracked = (e.choose([state], epsilon, lambda rows: table[rows[0]]) for e in explorers)
        assert tracked == untracked
        if explorers[0].was_greedy is False:
            assert table[state][tracked] < max(table[state])
    assert explorers[0].pending() == explorers[1].pending()


@pytest.mark.parametrize("pending", [[], [0.25], [0.5, 0.75, 0.125]])
def test_draws_and_choices_read_one_stream_across_blocks(pending):
    stream = pending + np.random.default_rng(3).random(4 * DRAW_BLOCK).tolist()
    explorer = EpsilonGreedy(4, np.random.default_rng(3), list(pending))
    position = 0
    for _ in range(DRAW_BLOCK):  # a random action (two draws), then Double Q's pick (one)
        assert explorer.choose([0], 1.0, lambda rows: [0.0] * 4) == int(stream[position + 1] * 4)
        assert explorer.draw() == stream[position + 2]
        position += 3
    rest = explorer.pending()  # what a saved model keeps: the stream's next draws
    assert rest == stream[position : position + len(rest)]
    assert explorer.draw() == stream[position]


@pytest.mark.parametrize("n_actions", [2, 3, 6])
def test_a_greedy_tie_takes_the_tied_action_its_draw_points_at(n_actions):
    rng = np.random.default_rng(n_actions)
    table = rng.integers(0, 2, size=(200, n_actions)).astype(float).tolist()  # ties of every size
    stream = rng.random(2 * DRAW_BLOCK).tolist()
    explorer = EpsilonGreedy(n_actions, np.random.default_rng(0), list(stream))
    position, sizes = 0, set()
    for state in rng.integers(0, 200, size=DRAW_BLOCK // 2).tolist():
        values = table[state]
        ties = [action for action, value in enumerate(values) if value == max(values)]
        chosen = explorer.choose([state], 0.0, lambda rows: table[rows[0]])
        if len(ties) == 1:
            assert chosen == ties[0]
            position += 1
        else:
            assert chosen == ties[int(stream[position + 1] * len(ties))]
            position += 2
        sizes.add(len(ties))
    assert explorer.pending()[:10] == stream[position : position + 10]
    assert sizes == set(range(1, n_actions + 1))  # every size of tie was met
