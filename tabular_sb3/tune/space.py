"""The search space of an env id: the representation and the algorithm's hyperparameters."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from gymnasium import spaces

from tabular_sb3.algorithms import get_algorithm
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.env_spec import EnvSpec
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.table_spaces import check_spaces
from tabular_sb3.common.tile_coding import TileCoding
from tabular_sb3.common.wrappers import DiscretizeObservation
from tabular_sb3.tune.config import (
    FINAL_EPS_HIGH,
    GAMMAS,
    LEARNING_RATES,
    MAX_BINS,
    MAX_TILES,
    N_TILINGS,
    TABLE_ENTRIES_LIMIT,
    TRACE_LAMBDAS,
)

__all__ = ["Candidate", "SearchSpace", "supports_traces"]

_WRAPPER_PATHS = {
    "grid": "tabular_sb3.DiscretizeObservation",
    "tiles": "tabular_sb3.common.tile_coding.TileCoding",
}


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One point of the search space: a representation and the algorithm's hyperparameters.

    :param representation: ``"table"`` (the observations as they are), ``"grid"`` or ``"tiles"``
    :param wrapper: the keyword arguments of ``DiscretizeObservation`` (grid) or ``TileCoding``
        (tiles); None for a table
    :param hyperparameters: the algorithm's keyword arguments (TabularQ's constructor)
    """

    representation: str
    wrapper: dict[str, Any] | None
    hyperparameters: dict[str, Any]

    def make_env(self, base: EnvSpec) -> gym.Env:
        """The env of a trial: ``base`` (the preset's env, without its representation), then this one.

        :param base: the preset's env, without its representation
        """
        env = base.make_env()
        if self.representation == "grid":
            return DiscretizeObservation(env, **(self.wrapper or {}))
        if self.representation == "tiles":
            return TileCoding(env, **(self.wrapper or {}))
        return env

    def zoo_entry(self, base: EnvSpec, timesteps: int) -> dict[str, Any]:
        """This candidate as an entry of ``ALGO.yml``, for ``python -m tabular_sb3.zoo train --algo ALGO``.

        :param base: the preset's env, without its representation
        :param timesteps: the entry's ``n_timesteps``
        """
        wrappers: list[dict[str, Any]] = []
        if base.early_termination_penalty is not None:
            wrappers.append(
                {"tabular_sb3.EarlyTerminationPenalty": {"penalty": base.early_termination_penalty}}
            )
        if self.representation in _WRAPPER_PATHS:
            wrappers.append({_WRAPPER_PATHS[self.representation]: dict(self.wrapper or {})})
        entry: dict[str, Any] = {"policy": "TabularPolicy", "n_timesteps": timesteps}
        if wrappers:
            entry["env_wrapper"] = wrappers
        if base.max_episode_steps is not None:
            entry["env_kwargs"] = {"max_episode_steps": base.max_episode_steps}
        entry.update(self.hyperparameters)
        return entry


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """The search space of an env id (see the module docstring). Build it with :meth:`for_env`.

    :param env_id: the env id
    :param base: how the env is built before the representation: the default preset's time limit
        and reward shaping, or plain ``gym.make``
    :param representations: ``("grid", "tiles")`` for a ``Box`` observation, ``("table",)`` otherwise
    :param bounds: the ``low``/``high`` given to the representation (the preset's), or empty to use
        the box's own
    :param ignored: per dimension, whether the preset's grid gives it a single bin
    :param max_bins: the largest ``bins`` searched
    :param max_tiles: the largest ``tiles`` searched
    :param trace_lambdas: the ``trace_lambda`` values searched: :data:`TRACE_LAMBDAS`, or ``(0.0,)``
        for an algorithm without eligibility traces
    """

    env_id: str
    base: EnvSpec
    representations: tuple[str, ...]
    bounds: dict[str, list[float]]
    ignored: tuple[bool, ...]
    max_bins: int
    max_tiles: int
    trace_lambdas: tuple[float, ...] = TRACE_LAMBDAS

    @classmethod
    def for_env(cls, env_id: str, algo: str = "tabular_q") -> SearchSpace:
        """The search space of ``env_id`` for the registry algorithm ``algo``.

        :param env_id: a registered Gymnasium id
        :param algo: a registry name (:data:`~tabular_sb3.algorithms.TABULAR_ALGORITHMS`)
        :raises ValueError: for an unknown ``algo``, if a tabular algorithm cannot learn the env, or
            a ``Box`` observation has infinite bounds that no preset replaces
        """
        algorithm = get_algorithm(algo)
        lambdas = TRACE_LAMBDAS if supports_traces(algorithm) else (0.0,)
        preset = get_preset(env_id)
        base = EnvSpec(env_id=env_id)
        if preset is not None:
            # The search encodes the env's own observations: a preset's observation wrapper (Acrobot's
            # angles) is part of its representation, as its grid or tile coder is.
            base = dataclasses.replace(
                preset.env_spec(), discretizer=None, tile_coding=None, observation_wrapper=None
            )
        probe = base.make_env()
        try:
            observation_space, action_space = probe.observation_space, probe.action_space
        finally:
            probe.close()
        if not isinstance(observation_space, spaces.Box):
            try:
                check_spaces(observation_space, action_space)
            except TypeError as error:
                raise ValueError(f"{env_id}: {error}") from None
            return cls(env_id, base, ("table",), {}, (), 0, 0, lambdas)
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"{env_id}: a tabular algorithm needs Discrete actions, got {action_space}")
        n_actions, tiles = int(action_space.n), algorithm.supports_tile_coding
        return cls._of_box(env_id, base, preset, observation_space, n_actions, lambdas, tiles)

    @classmethod
    def _of_box(
        cls,
        env_id: str,
        base: EnvSpec,
        preset: Any,
        observation_space: spaces.Box,
        n_actions: int,
        lambdas: tuple[float, ...],
        tile_coding: bool,
    ) -> SearchSpace:
        """A ``Box`` observation's space: grid or tiles over the preset's bounds, capped in size
        (a grid only for an algorithm without tile coding: Dyna-Q)."""
        given = dict((preset.discretize or preset.tile_code or {}) if preset is not None else {})
        if preset is not None and preset.observation_wrapper is not None:
            given = {}  # its bounds are those of the wrapper's observations, not the env's
        bounds = {key: list(given[key]) for key in ("low", "high") if given.get(key) is not None}
        try:
            grid = Discretizer.from_box(observation_space, 1, **bounds)
        except ValueError as error:
            raise ValueError(f"{env_id} has no preset giving finite bounds to search over: {error}") from None
        n_dims = grid.n_dims
        preset_bins = given.get("bins")
        ignored = (
            tuple(int(b) == 1 for b in preset_bins)
            if isinstance(preset_bins, (list, tuple)) and len(preset_bins) == n_dims
            else (False,) * n_dims
        )
        max_bins = _largest(MAX_BINS, lambda b: b ** (n_dims - sum(ignored)) * n_actions)
        max_tiles = _largest(MAX_TILES, lambda t: (t + 1) ** n_dims * max(N_TILINGS) * n_actions)
        representations = tuple(
            name
            for name, largest in (("grid", max_bins), ("tiles", max_tiles if tile_coding else 0))
            if largest >= 2
        )
        if not representations:
            raise ValueError(
                f"{env_id}: even 2 bins per dimension exceed the table limit of {TABLE_ENTRIES_LIMIT} entries"
            )
        return cls(env_id, base, representations, bounds, ignored, max_bins, max_tiles, lambdas)

    def sample(self, trial: Any) -> Candidate:
        """Draw a candidate from an Optuna trial (``optuna.trial.FixedTrial`` replays one).

        :param trial: the trial
        :return: the candidate
        """
        representation = (
            trial.suggest_categorical("representation", list(self.representations))
            if len(self.representations) > 1
            else self.representations[0]
        )
        wrapper: dict[str, Any] | None = None
        if representation == "grid":
            bins = trial.suggest_int("bins", 2, self.max_bins)
            wrapper = {"bins": [1 if ignored else bins for ignored in self.ignored], **self.bounds}
        elif representation == "tiles":
            tiles = trial.suggest_int("tiles", 2, self.max_tiles)
            n_tilings = trial.suggest_categorical("n_tilings", list(N_TILINGS))
            wrapper = {"tiles": tiles, "n_tilings": n_tilings, **self.bounds}
        low, high = LEARNING_RATES
        hyperparameters = {
            "learning_rate": trial.suggest_float("learning_rate", low, high, log=True),
            "gamma": trial.suggest_categorical("gamma", list(GAMMAS)),
            "trace_lambda": trial.suggest_categorical("trace_lambda", list(self.trace_lambdas)),
            "exploration_initial_eps": trial.suggest_float("exploration_initial_eps", 0.0, 1.0),
            "exploration_final_eps": trial.suggest_float("exploration_final_eps", 0.0, FINAL_EPS_HIGH),
            "exploration_fraction": trial.suggest_float("exploration_fraction", 0.0, 1.0),
        }
        return Candidate(representation, wrapper, hyperparameters)


def supports_traces(algorithm: type) -> bool:
    """Whether an algorithm takes ``trace_lambda > 0`` (its ``supports_traces`` class attribute:
    TabularQ and TabularSARSA do, ExpectedSARSA and DoubleQ refuse it).

    :param algorithm: a registry class
    """
    return bool(getattr(algorithm, "supports_traces", True))


def _largest(cap: int, entries: Callable[[int], int]) -> int:
    """The largest size up to ``cap`` whose table fits :data:`TABLE_ENTRIES_LIMIT` (0 if even 2 does not)."""
    size = cap
    while size >= 2 and entries(size) > TABLE_ENTRIES_LIMIT:
        size -= 1
    return size if size >= 2 else 0
