"""DynaQ: tabular Dyna-Q (Sutton & Barto, section 8.2), Q-learning plus planning from a learned model.

After each real step's Q-learning update, the model records the transition's outcome, and
``planning_steps`` simulated Q-learning updates follow, each from a pair drawn uniformly from the
pairs seen so far, with the outcome the model last recorded for it::

    Q(s, a) += lr * (r + gamma * max_a' Q(s', a') - Q(s, a))    # the real step, then n times:
    (s, a) ~ uniform over seen pairs;  r, s' = Model(s, a);  the same update

The model is deterministic (the last outcome of each pair), which is the book's tabular Dyna-Q;
with ``kappa > 0`` planning rewards get Dyna-Q+'s bonus ``kappa * sqrt(tau)`` (section 8.3),
``tau`` the real steps since the pair was last tried. Dyna-Q is Q-learning and something more,
so the class and its rule build on :class:`~tabular_sb3.TabularQ` and its ``QLearning`` rule (as
SB3's DDPG builds on TD3); ``docs/modules/dyna_q.md`` says why the pairs are drawn uniformly.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.checks import check_int, check_range, shown
from tabular_sb3.common.file_fields import exact_keys, file_finite, file_int, file_object
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy, EpsilonGreedy
from tabular_sb3.common.tabular.file_checks import Stored, rng_state_field
from tabular_sb3.common.tabular.model_file import Field
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule
from tabular_sb3.tabular_q.tabular_q import QLearning, TabularQ

__all__ = ["DynaModel", "DynaQ", "DynaQLearning", "planning_generator"]

#: The spawn key of the planning stream's seed sequence: the first child of the model's seed.
PLANNING_SPAWN_KEY = (0,)


def planning_generator(seed: int | None) -> np.random.Generator:
    """The planning updates' own generator: the first child of ``seed``'s ``SeedSequence``
    (independent of the model's generator, ``default_rng(seed)``, which the explorer draws from).

    :param seed: the model's seed (None: fresh entropy)
    """
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=PLANNING_SPAWN_KEY))


class DynaModel:
    """The learned model: the pairs seen, in the order first seen, each with the outcome of its
    last real step (reward, next row or None when it terminated) and when that step was taken.

    :param n_actions: the number of actions (a pair's index in the table is ``row * n_actions + action``)

    >>> model = DynaModel(4)
    >>> model.observe(2, 1, 0.5, 3)
    >>> model.observe(3, 0, 1.0, None)
    >>> model.to_json()["next_rows"], model.time
    ([3, None], 2)
    """

    def __init__(self, n_actions: int) -> None:
        self.n_actions = n_actions
        self.index: dict[int, int] = {}  # a pair's table entry -> its position in the lists
        self.rows: list[int] = []
        self.actions: list[int] = []
        self.rewards: list[float] = []
        #: Each pair's next state as the write takes it, ``[row]``, or None: it terminated.
        self.next_states: list[list[int] | None] = []
        self.last_seen: list[int] = []
        #: The real steps observed so far (Dyna-Q+'s clock).
        self.time = 0

    def __len__(self) -> int:
        return len(self.rows)

    def observe(self, row: int, action: int, reward: float, next_row: int | None) -> None:
        """Record a real step's outcome; a pair seen before keeps its place in the order."""
        self.time += 1
        following = None if next_row is None else [next_row]
        position = self.index.get(row * self.n_actions + action)
        if position is None:
            self.index[row * self.n_actions + action] = len(self.rows)
            self.rows.append(row)
            self.actions.append(action)
            self.rewards.append(reward)
            self.next_states.append(following)
            self.last_seen.append(self.time)
            return
        self.rewards[position] = reward
        self.next_states[position] = following
        self.last_seen[position] = self.time

    def to_json(self) -> dict[str, Any]:
        """The model as a model file stores it (JSON, no pickle)."""
        return {
            "rows": list(self.rows),
            "actions": list(self.actions),
            "rewards": list(self.rewards),
            "next_rows": [None if state is None else state[0] for state in self.next_states],
            "terminated": [state is None for state in self.next_states],
            "last_seen": list(self.last_seen),
            "time": self.time,
        }


_MODEL_KEYS = frozenset({"rows", "actions", "rewards", "next_rows", "terminated", "last_seen", "time"})


def _ints(name: str, values: list[Any], low: int, high: int) -> None:
    for i, value in enumerate(values):
        _int(f"{name}[{i}]", value, low, high)


def _int(name: str, value: Any, low: int, high: int) -> None:
    if type(value) is not int or not low <= value <= high:
        raise InvalidModelFile(f"{name} must be an int in [{low}, {high}], got {shown(value)}")


def dyna_model_field(name: str, value: Any, stored: Stored) -> DynaModel:
    """A stored :class:`DynaModel`, checked: equal lengths, rows and actions in the table's range,
    each pair once, finite rewards, next rows given exactly where not terminated, times in order."""
    fields = file_object(value, name)
    exact_keys(name, fields, _MODEL_KEYS)
    time = file_int(f"{name}.time", fields["time"], low=0)
    lists = {key: fields[key] for key in _MODEL_KEYS - {"time"}}
    for key, items in lists.items():
        if not isinstance(items, list):
            raise InvalidModelFile(f"{name}.{key} must be a list, got {type(items).__name__}")
    lengths = {key: len(items) for key, items in lists.items()}
    if len(set(lengths.values())) > 1 or lengths["rows"] > time:
        raise InvalidModelFile(f"{name}'s lists must have one entry per pair seen, got lengths {lengths}")
    _ints(f"{name}.rows", lists["rows"], 0, stored.rows - 1)
    _ints(f"{name}.actions", lists["actions"], 0, stored.n_actions - 1)
    _ints(f"{name}.last_seen", lists["last_seen"], 1, time)
    model = DynaModel(stored.n_actions)
    for i, (row, action) in enumerate(zip(lists["rows"], lists["actions"], strict=True)):
        if model.index.setdefault(row * stored.n_actions + action, i) != i:
            raise InvalidModelFile(f"{name} holds the pair (row {row}, action {action}) twice")
    rewards = [file_finite(f"{name}.rewards[{i}]", reward) for i, reward in enumerate(lists["rewards"])]
    for i, (following, ended) in enumerate(zip(lists["next_rows"], lists["terminated"], strict=True)):
        if not isinstance(ended, bool) or ended != (following is None):
            raise InvalidModelFile(
                f"{name}.next_rows[{i}] must be null exactly where {name}.terminated[{i}] is true, "
                f"got {shown(following)} and {shown(ended)}"
            )
        if following is not None:
            _int(f"{name}.next_rows[{i}]", following, 0, stored.rows - 1)
    model.rows, model.actions, model.rewards = list(lists["rows"]), list(lists["actions"]), rewards
    model.next_states = [None if row is None else [row] for row in lists["next_rows"]]
    model.last_seen, model.time = list(lists["last_seen"]), time
    return model


def _planning_rng_field(name: str, value: Any, stored: Stored) -> np.random.Generator:
    generator = np.random.default_rng()
    generator.bit_generator.state = rng_state_field(name, value, stored)
    return generator


def _planning_steps_field(name: str, value: Any, stored: Stored) -> int:
    return file_int(name, value, low=0)


def _kappa_field(name: str, value: Any, stored: Stored) -> float:
    number = file_finite(name, value)
    if number < 0:
        raise InvalidModelFile(f"{name} must be >= 0, got {number}")
    return number


class DynaQLearning(QLearning):
    """Dyna-Q's rule: Q-learning's update of the real step, the model's record of it, then
    ``planning_steps`` simulated updates through the same write (so they cost what it costs).

    Planning draws one uniform number per update from the model's planning generator, all of a
    step's in one ``random(n)`` call; the explorer's stream is left alone, so with
    ``planning_steps=0`` the tables are Q-learning's bit for bit. A pair's visit count counts its
    updates, real and simulated (a per-visit step size decays with both).
    """

    def __init__(self, model: DynaQ, explorer: EpsilonGreedy, write: ScalarWrite) -> None:
        super().__init__(model, explorer, write)
        self.dyna = model.dyna_model
        self.planning_steps = model.planning_steps
        self.kappa = model.kappa
        self.rng = model._planning_rng

    def learn(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int], lr: float
    ) -> None:
        super().learn(env, rows, action, reward, next_rows, lr)
        self.observe_and_plan(env, rows, action, reward, next_rows, lr)

    def learn_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        super().learn_final(env, rows, action, reward, next_rows, lr)
        self.observe_and_plan(env, rows, action, reward, next_rows, lr)

    def observe_and_plan(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        """After each real update: the model learns the transition, then ``planning_steps`` follow."""
        self.dyna.observe(rows[0], action, reward, None if next_rows is None else next_rows[0])
        if self.planning_steps:
            self.plan(env, lr)

    def plan(self, env: int, lr: float) -> None:
        """``planning_steps`` simulated Q-learning updates from the model."""
        dyna, kappa, target, write = self.dyna, self.kappa, self.target, self.table.write
        seen, states, actions, rewards, following = (
            len(dyna),
            dyna.rows,
            dyna.actions,
            dyna.rewards,
            dyna.next_states,
        )
        for k, draw in enumerate(self.rng.random(self.planning_steps).tolist()):
            pair = int(draw * seen)  # uniform in [0, 1) times the count floors to a uniform pair
            reward = rewards[pair]
            if kappa:
                reward += kappa * math.sqrt(dyna.time - dyna.last_seen[pair])
            next_rows = following[pair]
            value = reward if next_rows is None else target(reward, next_rows)
            try:
                write(env, [states[pair]], actions[pair], value, lr, next_rows)
            except FloatingPointError as error:  # the real update and the planned ones before stay
                raise FloatingPointError(
                    f"planning update {k + 1} of {self.planning_steps} (row {states[pair]}, action "
                    f"{actions[pair]}, planned reward {reward}): {error}"
                ) from None
        self.model._n_updates += self.planning_steps


class DynaQ(TabularQ):
    """Tabular Dyna-Q (Sutton & Barto, section 8.2): Q-learning plus ``planning_steps`` simulated
    updates per real step from a learned deterministic model, with TabularQ's interface.

    The model (each seen pair's last reward, next state and whether it terminated) and the
    planning generator are saved in the model file, so a resumed run equals an uninterrupted one.
    A time-limit truncation is modelled as a non-terminal step to the truncated state. It needs
    discrete states (observations or a grid): tile coding, eligibility traces and Gymnasium
    vector envs are refused.

    :param args: :class:`~tabular_sb3.TabularQ`'s positional arguments (``policy``, ``env``)
    :param planning_steps: ``n``, the simulated updates after each real step, an int >= 0 (0 is
        Q-learning: the same tables as TabularQ's, bit for bit)
    :param kappa: Dyna-Q+'s exploration bonus ``kappa * sqrt(tau)`` on planning rewards, ``tau``
        the real steps since the pair was last tried, a finite number >= 0 (0: Dyna-Q)
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments (``seed`` also seeds the
        planning generator, as the first child of its ``SeedSequence``)

    >>> from tabular_sb3 import DynaQ
    >>> model = DynaQ("tabular_sb3/DynaMaze-v0", planning_steps=5, seed=0).learn(1_000)
    >>> len(model.dyna_model) > 0
    True
    """

    algorithm_name: ClassVar[str] = "dyna_q"
    supports_traces: ClassVar[bool] = False
    batched_rule: ClassVar[bool] = False
    #: Not under action masks yet: the model keeps a next state's row, not its valid actions, so a
    #: planned bootstrap could not keep to them.
    supports_masks: ClassVar[bool] = False
    #: Its model records the next state of each (state, action) pair: one state per observation.
    supports_tile_coding: ClassVar[bool] = False
    extra_fields: ClassVar[dict[str, Field]] = {
        "planning_steps": Field("planning_steps", _planning_steps_field, int, "planning_steps"),
        "kappa": Field("kappa", _kappa_field, float, "kappa"),
        "dyna_model": Field("dyna_model", dyna_model_field, lambda model: model.to_json()),
        "planning_rng_state": Field(
            "_planning_rng", _planning_rng_field, lambda rng: rng.bit_generator.state
        ),
    }
    #: ``tabular-sb3 bench --algos dyna_q``'s rows: one per number of planning steps.
    bench_variants: ClassVar[tuple[dict[str, Any], ...]] = tuple({"planning_steps": n} for n in (0, 5, 50))
    dyna_model: DynaModel

    def __init__(self, *args: Any, planning_steps: int = 5, kappa: float = 0.0, **kwargs: Any) -> None:
        self.planning_steps = check_int("planning_steps", planning_steps, low=0)
        self.kappa = check_range("kappa", kappa, 0.0)
        super().__init__(*args, **kwargs)

    def _init_state(self, values: dict[str, Any], seed: int | None) -> None:
        super()._init_state(values, seed)
        self._planning_rng = planning_generator(seed)

    def set_random_seed(self, seed: int | None = None) -> None:
        """Seed SB3's generators, the model's own and the planning generator.

        :param seed: the seed; None leaves every generator as it is
        """
        super().set_random_seed(seed)
        if seed is not None:
            self._planning_rng = planning_generator(seed)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.dyna_model = DynaModel(self.policy.n_actions)

    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        return DynaQLearning(self, explorer, write)  # type: ignore[arg-type]
