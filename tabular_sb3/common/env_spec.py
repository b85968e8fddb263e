"""The env description a model file stores: the id, the wrappers around it, the success criterion.

An :class:`EnvSpec` is plain data that :meth:`EnvSpec.to_json` writes and :meth:`EnvSpec.from_json`
checks field by field, so a loaded model rebuilds the env it was trained on (a preset builds one,
see :mod:`tabular_sb3.common.presets`). Every wrapper it names comes from a closed table of this
package: a file can choose among them, never import a class.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from tabular_sb3.common.checks import shown
from tabular_sb3.common.tile_coding import TileCoder, TileCoding
from tabular_sb3.common.wrappers import OBSERVATION_WRAPPERS, DiscretizeObservation, EarlyTerminationPenalty

__all__ = ["EnvSpec", "SuccessCriterion"]

_SUCCESS_KINDS = ("terminated", "truncated", "return_at_least")


@dataclasses.dataclass(frozen=True)
class SuccessCriterion:
    """When an episode counts as a success.

    :param kind: ``"terminated"`` (the episode reached a terminal state, e.g. MountainCar's goal),
        ``"truncated"`` (it survived to the time limit, e.g. CartPole) or ``"return_at_least"``
    :param threshold: the return needed, for ``"return_at_least"``

    >>> SuccessCriterion("return_at_least", 1.0)(episode_return=1.0, terminated=True, truncated=False)
    True
    """

    kind: str
    threshold: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in _SUCCESS_KINDS:
            raise ValueError(f"success kind must be one of {_SUCCESS_KINDS}, got {self.kind!r}")
        needs_threshold = self.kind == "return_at_least"
        if needs_threshold != (self.threshold is not None):
            raise ValueError("a success threshold is required for 'return_at_least' and only for it")
        if self.threshold is not None and not math.isfinite(self.threshold):
            raise ValueError(f"success threshold must be finite, got {self.threshold}")

    def __call__(self, episode_return: float, terminated: bool, truncated: bool) -> bool:
        if self.kind == "terminated":
            return terminated
        if self.kind == "truncated":
            return truncated and not terminated
        return episode_return >= self.threshold  # type: ignore[operator]

    def to_json(self) -> dict[str, Any]:
        """The criterion as JSON data: ``{"kind": ..., "threshold": ...}``."""
        return {"kind": self.kind, "threshold": self.threshold}

    @classmethod
    def from_json(cls, data: Any) -> SuccessCriterion:
        """Rebuild a criterion from :meth:`to_json`'s output, checking every field (``ValueError``)."""
        if not isinstance(data, Mapping) or set(data) != {"kind", "threshold"}:
            raise ValueError(f"a success criterion must have the keys 'kind' and 'threshold', got {data!r}")
        threshold = data["threshold"]
        if threshold is not None and (isinstance(threshold, bool) or not isinstance(threshold, (int, float))):
            raise ValueError(f"success threshold must be a number or null, got {threshold!r}")
        return cls(data["kind"], None if threshold is None else float(threshold))


# The keys of every stored spec; "observation_wrapper" is written only when set, so that the specs
# of envs without one (every spec before it existed) keep their JSON, and their files and run keys.
_KEYS = frozenset(
    {
        "env_id",
        "discretizer",
        "tile_coding",
        "max_episode_steps",
        "early_termination_penalty",
        "success",
        "preset",
    }
)
_OPTIONAL_KEYS = frozenset({"observation_wrapper"})


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """Everything needed to rebuild a training env: the id and the wrappers around it.

    Stored in model files as plain JSON (``to_json``), so ``TabularQ.make_env`` can rebuild the env.

    :param env_id: the Gymnasium id
    :param discretizer: the :class:`~tabular_sb3.common.wrappers.DiscretizeObservation` config, or None
    :param tile_coding: the :class:`~tabular_sb3.common.tile_coding.TileCoding` config, or None
    :param max_episode_steps: a time limit replacing the env's own, or None
    :param early_termination_penalty: the reward of a terminating step, or None (no shaping)
    :param success: the success criterion, or None
    :param preset: the preset name the spec came from, or None
    :param observation_wrapper: the name of an observation wrapper of
        :data:`~tabular_sb3.common.wrappers.OBSERVATION_WRAPPERS` (e.g. ``"AcrobotAngles"``), put
        between the reward shaping and the discretizer or tile coder, or None

    >>> spec = EnvSpec("Acrobot-v1", observation_wrapper="AcrobotAngles")
    >>> spec.make_env().observation_space.shape
    (4,)
    >>> EnvSpec.from_json(spec.to_json()) == spec
    True
    """

    env_id: str
    discretizer: dict[str, Any] | None = None
    tile_coding: dict[str, Any] | None = None
    max_episode_steps: int | None = None
    early_termination_penalty: float | None = None
    success: SuccessCriterion | None = None
    preset: str | None = None
    observation_wrapper: str | None = None

    def __post_init__(self) -> None:
        _check_wrapper_name(self.observation_wrapper)

    def make_env(self, **make_kwargs: Any) -> gym.Env:
        """Build the env: ``gym.make`` with the time limit, then the reward shaping, the observation
        wrapper, and the discretizer or tile coder.

        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the wrapped env
        """
        if self.max_episode_steps is not None:
            make_kwargs.setdefault("max_episode_steps", self.max_episode_steps)
        env = gym.make(self.env_id, **make_kwargs)
        if self.early_termination_penalty is not None:
            env = EarlyTerminationPenalty(env, penalty=self.early_termination_penalty)
        if self.observation_wrapper is not None:
            env = OBSERVATION_WRAPPERS[self.observation_wrapper](env)
        if self.discretizer is not None:
            env = DiscretizeObservation.from_config(env, self.discretizer)
        if self.tile_coding is not None:
            env = TileCoding.from_config(env, self.tile_coding)
        return env

    def to_json(self) -> dict[str, Any]:
        """The spec as plain JSON data, as stored in model files."""
        data = {
            "env_id": self.env_id,
            "discretizer": self.discretizer,
            "tile_coding": self.tile_coding,
            "max_episode_steps": self.max_episode_steps,
            "early_termination_penalty": self.early_termination_penalty,
            "success": None if self.success is None else self.success.to_json(),
            "preset": self.preset,
        }
        if self.observation_wrapper is not None:
            data["observation_wrapper"] = self.observation_wrapper
        return data

    @classmethod
    def from_json(cls, data: Any) -> EnvSpec:
        """Rebuild a spec from :meth:`to_json`'s output, checking every field (``ValueError``).

        A spec without ``"observation_wrapper"`` (as every file before that key) has none.
        """
        if not isinstance(data, Mapping) or not _KEYS <= set(data) <= _KEYS | _OPTIONAL_KEYS:
            raise ValueError(
                f"an env spec must have the keys {sorted(_KEYS)}, and may have {sorted(_OPTIONAL_KEYS)}"
            )
        if not isinstance(data["env_id"], str):
            raise ValueError("env_spec.env_id must be a string")
        steps = data["max_episode_steps"]
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise ValueError("env_spec.max_episode_steps must be a positive int or null")
        penalty = data["early_termination_penalty"]
        if penalty is not None and (
            isinstance(penalty, bool) or not isinstance(penalty, (int, float)) or not math.isfinite(penalty)
        ):
            raise ValueError("env_spec.early_termination_penalty must be a finite number or null")
        if data["preset"] is not None and not isinstance(data["preset"], str):
            raise ValueError("env_spec.preset must be a string or null")
        _check_encoders(data["discretizer"], data["tile_coding"])
        return cls(
            env_id=data["env_id"],
            discretizer=data["discretizer"],
            tile_coding=data["tile_coding"],
            max_episode_steps=steps,
            early_termination_penalty=None if penalty is None else float(penalty),
            success=None if data["success"] is None else SuccessCriterion.from_json(data["success"]),
            preset=data["preset"],
            observation_wrapper=_check_wrapper_name(data.get("observation_wrapper")),
        )


def _check_encoders(discretizer: Any, tile_coding: Any) -> None:
    """Check a stored spec's grid and tile coder configs (``ValueError`` naming the field)."""
    if discretizer is not None:
        if not isinstance(discretizer, dict):
            raise ValueError("env_spec.discretizer must be an object or null")
        DiscretizeObservation.check_config(discretizer)
    if tile_coding is not None:
        if not isinstance(tile_coding, dict):
            raise ValueError("env_spec.tile_coding must be an object or null")
        TileCoder.from_config(tile_coding)


def _check_wrapper_name(name: Any) -> str | None:
    """``name`` if it is None or names a wrapper of ``OBSERVATION_WRAPPERS``, else a ``ValueError``."""
    if name is not None and (not isinstance(name, str) or name not in OBSERVATION_WRAPPERS):
        raise ValueError(
            f"env_spec.observation_wrapper must be null or one of {sorted(OBSERVATION_WRAPPERS)}, "
            f"got {shown(name)}"
        )
    return name
