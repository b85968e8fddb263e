"""How a tabular model meets its envs: SB3's env wrapping, rebuilding the training env, the encoder
of raw observations, and the check that a new env discretizes as the model's did."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.env_ids import LoadedEnvSpec
from tabular_sb3.common.presets import SuccessCriterion
from tabular_sb3.common.tile_coding import TileCoder, find_tile_coder
from tabular_sb3.common.wrappers import describe_grid_difference, find_discretizer
from tabular_sb3.tabular_q.batched import vector_env_for_table

__all__ = ["EnvHandling"]


class EnvHandling:
    """The model's env methods (TabularQ inherits them)."""

    @staticmethod
    def _wrap_env(env: GymEnv | VectorEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        # SB3 would put a Gymnasium vector env in a Monitor and a DummyVecEnv, as if it were one env.
        return BaseAlgorithm._wrap_env(vector_env_for_table(env), verbose, monitor_wrapper)

    def make_env(self: Any, allow_import: bool = False, **make_kwargs: Any) -> gym.Env:
        """Build a new env like the one this model was trained on (preset, discretizer and all).

        For a loaded model the env id comes from the file, so it is made only if Gymnasium's
        registry has it and it names no module (``"module:Env"`` would import ``module``).

        :param allow_import: for a loaded model, make an id that names a module or is not
            registered (only for a file you trust)
        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the env (not vectorized)
        """
        if self.env_spec is None:
            raise ValueError(
                "this model was built from an env object, not an env id, so it cannot rebuild its env; "
                "build it yourself, with the same DiscretizeObservation"
            )
        if isinstance(self.env_spec, LoadedEnvSpec):
            return self.env_spec.make_env(allow_import=allow_import, **make_kwargs)
        return self.env_spec.make_env(**make_kwargs)

    @property
    def success_criterion(self: Any) -> SuccessCriterion | None:
        """The success criterion of the model's preset (None without a preset)."""
        return None if self.env_spec is None else self.env_spec.success

    def _check_same_discretizer(self: Any, env: GymEnv) -> None:
        """Refuse an env whose discretizer or tile coder differs from the model's, even when the
        spaces are equal."""
        if self.tile_coder is not None:
            coder = find_tile_coder(env)
            if coder != self.tile_coder:
                raise ValueError(
                    f"the env's TileCoding ({coder!r}) differs from the model's ({self.tile_coder!r})"
                )
        if self.discretizer is None:
            return
        found = find_discretizer(env)
        if found is None:
            raise ValueError(
                f"the model was trained through DiscretizeObservation ({self.discretizer!r}), "
                "but the env has no DiscretizeObservation"
            )
        if found != self.discretizer:
            difference = describe_grid_difference(self.discretizer.config(), found.config())
            raise ValueError(f"the env's DiscretizeObservation differs from the model's: {difference}")

    def _sync_encoder(self: Any) -> None:
        """Give the policy a copy of the model's tile coder or discretizer for raw observations.

        A copy, so that predicting never touches the training env's clip counts.
        """
        source: Discretizer | TileCoder | None = (
            self.tile_coder if self.tile_coder is not None else self.discretizer
        )
        encoder: Any = None
        self.policy.raw_width = None if source is None else source.n_dims
        if source is not None:
            copy = type(source).from_config(source.config())
            if isinstance(copy, TileCoder):
                encoder = copy.encode_batch
            elif isinstance(self.observation_space, spaces.MultiDiscrete):
                encoder = copy.indices_batch
            else:
                encoder = copy.index_batch
        self.policy.encoder = encoder
