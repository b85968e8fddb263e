"""Shared test helpers: a tiny hand-computable environment, and the tiny comparison."""

from __future__ import annotations

import io
import json
import os
import pathlib
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

# Ray reads these when it is imported (tests/test_compare_ray.py), and its processes inherit them: no
# usage statistics, and the loopback interface only (Ray binds to the machine's outward address
# unless told that it runs no multi-node cluster).
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


class TinyChain(gym.Env):
    """Three states in a row. Action 0 stays (reward -1); action 1 moves right (reward 0).

    Reaching state 2 gives +1 and terminates. Small enough to compute Q-learning by hand.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, start: int = 0) -> None:
        self.observation_space = spaces.Discrete(3, start=start)
        self.action_space = spaces.Discrete(2)
        self._start = start
        self._state = start

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self._state = self._start
        return self._state, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        if int(action) == 0:
            return self._state, -1.0, False, False, {}
        self._state += 1
        if self._state == self._start + 2:
            return self._state, 1.0, True, False, {}
        return self._state, 0.0, False, False, {}


class ThreeStepEpisodes(gym.Env):
    """Every episode lasts exactly three steps (a time limit) with reward 1 each: every evaluation
    returns 3, whatever the actions."""

    observation_space = spaces.Discrete(1)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.steps = 0
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        self.steps += 1
        return 0, 1.0, False, self.steps == 3, {}


@pytest.fixture
def tiny_chain() -> TinyChain:
    return TinyChain()


@pytest.fixture(scope="session")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """tests/test_compare.py's tiny comparison (both algorithms over 2 seeds) on the local backend,
    run once for the modules that read it (test_compare.py, test_compare_ray.py): copy it to change it."""
    from test_compare import TINY, compare  # tests/ is on sys.path, as for compare_envs

    out = tmp_path_factory.mktemp("compare") / "out"
    assert compare(out, *TINY) == 0
    return out


#: Set in the child process of :func:`run_under_python_O`, so that it does not start another.
UNDER_O = "TABULAR_SB3_TESTS_UNDER_O"


def run_under_python_O(test_file: str, timeout: float = 600) -> None:
    """Run a test file again under ``python -O`` (asserts stripped) and require it to pass.

    The package must refuse bad input with exceptions, never with asserts, which ``-O`` removes.
    """
    import subprocess
    import sys

    # No plugin autoload: the child needs only pytest itself, and starts faster.
    environment = {**os.environ, UNDER_O: "1", "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    result = subprocess.run(
        [sys.executable, "-O", "-m", "pytest", test_file, "-q", "-p", "no:cacheprovider", "-x"],
        cwd=pathlib.Path(__file__).parent.parent,
        env=environment,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert " passed" in result.stdout
    # pytest's own warning that assert statements are not executed: proof that -O took effect.
    assert "python -O" in result.stdout


def frozen_lake() -> gym.Env:
    return gym.make("FrozenLake-v1", is_slippery=False)


def greedy_return(model: Any, env: Any, episodes: int, seed: int = 0, **make_kwargs: Any) -> float:
    """Mean undiscounted return of the greedy policy on a fresh env (an id, or a function making one)."""
    env = gym.make(env, **make_kwargs) if isinstance(env, str) else env(**make_kwargs)
    total = 0.0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
    return total / episodes


__all__ = [
    "UNDER_O",
    "ThreeStepEpisodes",
    "TinyChain",
    "frozen_lake",
    "greedy_return",
    "np",
    "run_under_python_O",
]


def model_members(model: Any) -> dict[str, bytes]:
    """The members of the model file ``model.save`` writes, by name (to damage one and reload)."""
    buffer = io.BytesIO()
    model.save(buffer)
    with zipfile.ZipFile(io.BytesIO(buffer.getvalue())) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def rezip(stored: dict[str, bytes], data: dict[str, Any] | None = None) -> io.BytesIO:
    """A model file of ``stored``'s members, its ``data`` member replaced by ``data`` if given."""
    members = stored if data is None else {**stored, "data": json.dumps(data).encode()}
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    buffer.seek(0)
    return buffer
