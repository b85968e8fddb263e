"""Env ids read from a file: made only from Gymnasium's registry, never importing what the id names."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym

from tabular_sb3.common.checks import check_str, shown
from tabular_sb3.common.env_spec import EnvSpec

__all__ = ["LoadedEnvSpec", "check_env_id"]


def check_env_id(env_id: Any, allow_import: bool = False) -> str:
    """Check that making ``env_id`` imports nothing that the id itself names.

    Gymnasium imports ``module`` for an id of the form ``"module:Env-v0"``, so an id read from a
    file could make ``gym.make`` run any installed module. Without ``allow_import``, only an id in
    Gymnasium's registry is accepted (made as the registry says; ``import tabular_sb3`` registers
    the package's own ids).

    :param env_id: the env id, for instance from a loaded model file
    :param allow_import: accept a ``module:`` prefix and ids not yet registered (for a trusted file)
    :return: ``env_id``
    :raises TypeError: if ``env_id`` is not a string
    :raises ValueError: if it names a module, or is not registered, and ``allow_import`` is False
    """
    check_str("env_id", env_id)
    if allow_import:
        return env_id
    if ":" in env_id:
        raise ValueError(
            f"env_id {shown(env_id)} names a module that Gymnasium would import to make it; an env id from "
            "a model file is made only from Gymnasium's registry. If you trust the file, pass "
            "allow_import=True (model.make_env(allow_import=True))"
        )
    if not _registered(env_id):
        raise ValueError(
            f"env_id {shown(env_id)} is not registered with Gymnasium: import the package that registers it "
            "first, or pass allow_import=True if you trust the file"
        )
    return env_id


def _registered(env_id: str) -> bool:
    if env_id in gym.registry:
        return True
    # gym.make takes an id without its version as the latest registered version.
    try:
        namespace, name, version = gym.envs.registration.parse_env_id(env_id)
    except gym.error.Error:
        return False
    return version is None and gym.envs.registration.find_highest_version(namespace, name) is not None


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedEnvSpec(EnvSpec):
    """An :class:`~tabular_sb3.common.env_spec.EnvSpec` read from a model file: it checks its env id
    with :func:`check_env_id` before making the env, so that a file cannot make it import a module.
    """

    def make_env(self, allow_import: bool = False, **make_kwargs: Any) -> gym.Env:
        """Build the env as :meth:`EnvSpec.make_env` does, once the id is checked.

        :param allow_import: make an id that names a module, or is not registered (a trusted file)
        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the wrapped env
        """
        check_env_id(self.env_id, allow_import)
        return super().make_env(**make_kwargs)

    def __eq__(self, other: object) -> bool:
        # Equal to the EnvSpec it was saved from: the check is about where it came from.
        return isinstance(other, EnvSpec) and other.to_json() == self.to_json()

    # The saved spec's hash, as equal objects must have.
    __hash__ = EnvSpec.__hash__
