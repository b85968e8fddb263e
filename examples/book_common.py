"""What the two Sutton & Barto examples share: the algorithms, constant-parameter models,
per-episode recording and the book's smoothing."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, StopTrainingOnMaxEpisodes

from tabular_sb3.algorithms import TABULAR_ALGORITHMS, get_algorithm

# A budget no run reaches: the runs stop by episodes, as the book's do.
NO_STEP_LIMIT = 10**9


def algorithm_names(requested: Sequence[str] | None = None) -> list[str]:
    """The registered algorithms to run: ``requested`` (checked), or all of them."""
    if not requested:
        return list(TABULAR_ALGORITHMS)
    for name in requested:
        get_algorithm(name)
    return list(requested)


def constant_model(name: str, env: gym.Env, epsilon: float, step_size: float, seed: int) -> Any:
    """A model with the book's constants: epsilon and the step size held fixed, gamma 1, Q = 0.

    The env is an object, not an id, so no preset applies (no time limit, no schedule).
    """
    return get_algorithm(name)(
        env,
        learning_rate=step_size,
        gamma=1.0,
        exploration_initial_eps=epsilon,
        exploration_final_eps=epsilon,
        q_init=0.0,
        seed=seed,
    )


class EpisodeRecorder(BaseCallback):
    """Append ``value_of(info)`` for each info it returns something for (not None)."""

    def __init__(self, value_of: Callable[[dict[str, Any]], float | None]) -> None:
        super().__init__()
        self.value_of = value_of
        self.values: list[float] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            value = self.value_of(info)
            if value is not None:
                self.values.append(float(value))
        return True


def learn_episodes(
    model: Any, episodes: int, value_of: Callable[[dict[str, Any]], float | None]
) -> np.ndarray:
    """Learn for ``episodes`` episodes (SB3's ``StopTrainingOnMaxEpisodes``), recording per step."""
    recorder = EpisodeRecorder(value_of)
    model.learn(NO_STEP_LIMIT, callback=CallbackList([recorder, StopTrainingOnMaxEpisodes(episodes)]))
    return np.asarray(recorder.values)


def smooth(curve: np.ndarray, window: int) -> np.ndarray:
    """The trailing mean over ``window`` episodes (fewer at the start)."""
    sums = np.cumsum(np.insert(np.asarray(curve, dtype=np.float64), 0, 0.0))
    index = np.arange(1, len(curve) + 1)
    start = np.maximum(index - window, 0)
    return (sums[index] - sums[start]) / (index - start)


def spread(values: np.ndarray) -> dict[str, float]:
    """Mean, standard deviation and standard error over runs."""
    values = np.asarray(values, dtype=np.float64)
    std = float(values.std(ddof=1)) if values.size > 1 else 0.0
    return {"mean": float(values.mean()), "std": std, "sem": float(std / np.sqrt(max(1, values.size)))}


def write_json(path: pathlib.Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")
