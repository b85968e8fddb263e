"""Checks of ``tabular-sb3 compare``'s options, made before any run starts."""

from __future__ import annotations

import importlib
import math
import os
import pathlib
import re
import tempfile

import gymnasium as gym

from tabular_sb3.compare.settings import known_algorithms

__all__ = [
    "MAX_SEEDS",
    "check_actions",
    "check_env_id",
    "check_out",
    "default_out",
    "parse_algos",
    "parse_timesteps",
]

MAX_SEEDS = 1_000
"""The most seeds of one comparison: far more than a report needs, few enough to plan at once."""


def parse_algos(text: str) -> tuple[str, ...]:
    """``"tabular_q,dqn"`` to ``("tabular_q", "dqn")``, refusing unknown and repeated names.

    :param text: comma-separated algorithm names: the registry's (``tabular_q``, ...) and ``dqn``
    :raises ValueError: naming ``--algos``
    """
    known = known_algorithms()
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    if not names:
        raise ValueError(f"--algos needs at least one of {', '.join(known)}")
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"--algos: unknown {', '.join(unknown)}; choose from {', '.join(known)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--algos names an algorithm twice: {text}")
    return names


def _positive_int(text: str, name: str) -> int:
    cleaned = text.strip().replace("_", "")
    try:
        value = float(cleaned) if re.fullmatch(r"[0-9.]+e[0-9]+", cleaned, re.IGNORECASE) else int(cleaned)
    except ValueError:
        raise ValueError(f"{name} must be a positive integer, got {text!r}") from None
    if not math.isfinite(value) or value != int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {text!r}")
    return int(value)


def parse_timesteps(text: str) -> dict[str, int]:
    """``"50000"`` (every algorithm) or ``"tabular_q=300000,dqn=120000"`` (per algorithm).

    :param text: the ``--timesteps`` value; ``1.2e5`` and ``120_000`` are accepted
    :return: ``{"*": n}`` for one number, else ``{algo: n}``
    :raises ValueError: naming ``--timesteps``
    """
    if "=" not in text:
        return {"*": _positive_int(text, "--timesteps")}
    known = known_algorithms()
    budgets: dict[str, int] = {}
    for part in text.split(","):
        algo, sep, value = part.partition("=")
        algo = algo.strip()
        if not sep or algo not in known:
            raise ValueError(
                f"--timesteps: {part.strip()!r} is not ALGO=N with ALGO one of {', '.join(known)}"
            )
        if algo in budgets:
            raise ValueError(f"--timesteps gives {algo} twice")
        budgets[algo] = _positive_int(value, f"--timesteps {algo}")
    return budgets


def check_env_id(env_id: str) -> None:
    """Refuse an env id Gymnasium does not know, before any run starts.

    ``module:EnvId`` imports ``module`` first, as ``gym.make`` does.

    :param env_id: the ``ENV_ID`` argument
    :raises ValueError: naming ``ENV_ID``
    """
    module, _, name = env_id.rpartition(":")
    try:
        if module:
            importlib.import_module(module)
        gym.spec(name)
    except (gym.error.Error, ImportError) as error:
        raise ValueError(f"ENV_ID {env_id!r}: {error}") from None


def check_actions(env_id: str, algos: tuple[str, ...]) -> None:
    """Refuse an env whose actions no algorithm of compare can take (the tabular ones and DQN all
    need a ``Discrete`` action space), before any run starts, rather than fail every run.

    :param env_id: the ``ENV_ID`` argument, known to Gymnasium (:func:`check_env_id`)
    :param algos: the ``--algos``
    :raises ValueError: naming ``--algos`` and the env's action space
    """
    env = gym.make(env_id)
    try:
        space = env.action_space
    finally:
        env.close()
    if not isinstance(space, gym.spaces.Discrete):
        raise ValueError(
            f"--algos {','.join(algos)}: each needs a Discrete action space, and {env_id} has {space}"
        )


def check_out(out: str | os.PathLike[str]) -> pathlib.Path:
    """Refuse an output folder that cannot be one, before any run starts: an empty path, a file
    (or a path below one), or a place where this process cannot create and write files.

    Nothing is left behind: writing is tried with a temporary folder, removed at once.

    :param out: the ``--out`` value
    :return: it as a path
    :raises ValueError: naming ``--out`` and the reason
    """
    if not str(out).strip():
        raise ValueError("--out must not be empty (give . for the current folder)")
    path = pathlib.Path(out)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        where = "is a file" if existing == path else f"lies below {existing}, which is a file"
        raise ValueError(f"--out {str(out)!r} {where}: give a folder")
    try:
        tempfile.TemporaryDirectory(dir=existing, prefix=".tabular-sb3-probe-").cleanup()
    except OSError as error:
        raise ValueError(
            f"--out {str(out)!r}: cannot write in {existing} ({error.strerror or error})"
        ) from None
    return path


def default_out(env_id: str) -> pathlib.Path:
    """``runs/compare/ENV_ID``, with characters unsafe in a folder name replaced.

    :param env_id: the ``ENV_ID`` argument
    """
    return pathlib.Path("runs") / "compare" / re.sub(r"[^A-Za-z0-9._-]", "_", env_id)
