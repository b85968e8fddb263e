"""What the two lab examples share: an episode budget, greedy tests and their summary, GIFs.

Not part of the package: ``mountain_car_lab.py`` and ``cartpole_lab.py`` import it from this folder.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

# The labs render to arrays only (the GIFs), so SDL needs no display: without this, pygame warns
# "XDG_RUNTIME_DIR is invalid or not set" in a notebook or over ssh. A driver the user set wins.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

# Seeds of the final greedy evaluation's env: apart from the training seeds, the same for every run.
EVAL_SEED = 10_000
TEST_SEED = 20_000


def check_picture_modules(render: bool) -> None:
    """Stop before any training if the pictures made at the end could not be: a lab that trains
    for a minute and then fails on a missing module has wasted that minute.

    :param render: whether the run renders the env (a GIF), which needs pygame
    :raises SystemExit: naming the missing modules and the extra that installs them
    """
    needed = {"matplotlib": "matplotlib", "PIL": "pillow"}
    if render:
        needed["pygame"] = "pygame"  # Gymnasium renders classic control with it
    missing = [package for module, package in needed.items() if importlib.util.find_spec(module) is None]
    if missing:
        raise SystemExit(
            f"the pictures need {', '.join(missing)}, which the plot extra installs: "
            'pip install ".[plot]" (nothing was trained)'
        )


class StopAfterEpisodes(BaseCallback):
    """Stop training once ``episodes`` training episodes have been learned, as the lab's loop does.

    The lab counts episodes, SB3 counts env steps, so ``learn`` gets a step budget no run can reach
    and this callback ends it at the last episode's final step, as SB3's ``StopTrainingOnMaxEpisodes``
    does; TabularQ still learns that step before ``learn`` returns.

    :param episodes: the number of training episodes
    """

    def __init__(self, episodes: int) -> None:
        super().__init__()
        if episodes < 1:
            raise ValueError(f"episodes must be positive, got {episodes}")
        self.episodes = episodes
        self.finished = 0

    def _on_step(self) -> bool:
        self.finished += int(np.sum(self.locals["dones"]))
        return self.finished < self.episodes


@dataclasses.dataclass
class Evaluation:
    """The greedy policy's test episodes: returns, lengths and successes, one per episode."""

    returns: np.ndarray
    lengths: np.ndarray
    successes: np.ndarray

    @property
    def mean(self) -> float:
        return float(self.returns.mean())

    @property
    def success_rate(self) -> float:
        return float(self.successes.mean())

    def quartiles(self) -> list[float]:
        """Minimum, first quartile, median, third quartile and maximum of the returns."""
        return [float(q) for q in np.percentile(self.returns, [0, 25, 50, 75, 100])]

    def describe(self) -> str:
        low, q1, median, q3, high = self.quartiles()
        return (
            f"greedy mean {self.mean:.2f} over {len(self.returns)} episodes, "
            f"success {int(self.successes.sum())}/{len(self.successes)} ({100 * self.success_rate:.0f}%), "
            f"returns min/Q1/median/Q3/max {low:g}/{q1:g}/{median:g}/{q3:g}/{high:g}"
        )


def seeded_vec_env(env: gym.Env, seed: int) -> VecEnv:
    """A one-env ``DummyVecEnv`` of ``Monitor(env)`` whose first reset uses ``seed``.

    :param env: the env
    :param seed: the seed of the first reset; later resets continue its generator
    """
    vec_env = DummyVecEnv([lambda: Monitor(env)])
    vec_env.seed(seed)
    return vec_env


def greedy_evaluation(
    model: Any, env: gym.Env, n_episodes: int, success: Callable[[float, int, bool], bool]
) -> Evaluation:
    """Run ``n_episodes`` greedy episodes on ``env`` (seeded with ``EVAL_SEED``).

    :param model: the model
    :param env: an env like the training env, without reward shaping
    :param n_episodes: the number of episodes
    :param success: ``success(episode_return, length, terminated)``
    """
    outcomes: list[bool] = []

    def note(locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        if locals_["done"]:
            info = locals_["info"]
            terminated = not info.get("TimeLimit.truncated", False)
            index = locals_["i"]
            outcomes.append(
                success(
                    float(locals_["current_rewards"][index]),
                    int(locals_["current_lengths"][index]),
                    terminated,
                )
            )

    returns, lengths = evaluate_policy(
        model,
        seeded_vec_env(env, EVAL_SEED),
        n_eval_episodes=n_episodes,
        deterministic=True,
        return_episode_rewards=True,
        callback=note,
    )
    return Evaluation(
        np.asarray(returns, dtype=np.float64), np.asarray(lengths), np.asarray(outcomes, dtype=bool)
    )


def first_all_successful(history: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The first greedy test in which every episode succeeded, or None."""
    for record in history:
        if record["success_rate"] == 1.0:
            return record
    return None


def describe_solved(history: Sequence[dict[str, Any]], budget: str) -> str:
    """Where training first solved the task: the first test in which every episode succeeded."""
    record = first_all_successful(history)
    if record is None:
        return f"not solved in {budget} (no test with all episodes successful)"
    where = f"episode {record['episode']} ({record['timestep']:,} steps)"
    return f"solved (all test episodes successful) at {where}"


def save_gif(frames: Sequence[np.ndarray], path: pathlib.Path, fps: int = 30) -> pathlib.Path:
    """Write RGB frames to an animated GIF with Pillow.

    :param frames: ``(height, width, 3)`` uint8 arrays, as ``env.render()`` returns them
    :param path: the file to write
    :param fps: frames per second
    """
    from PIL import Image  # Pillow comes with matplotlib, the plot extra

    images = [Image.fromarray(frame) for frame in frames]
    # One palette for the whole clip: the scenes share their few colours, and it is quick.
    palette = images[0].quantize(colors=64)
    converted = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    converted[0].save(
        path, save_all=True, append_images=converted[1:], duration=round(1000 / fps), loop=0, optimize=False
    )
    return path


def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """A copy of an RGB frame with ``text`` written in its top-left corner, on a white box.

    :param frame: a ``(height, width, 3)`` uint8 array
    :param text: one line, e.g. ``"step 12  return -12"``
    """
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=max(12, image.height // 22))
    left, top, right, bottom = draw.textbbox((8, 6), text, font=font)
    draw.rectangle((left - 4, top - 3, right + 4, bottom + 3), fill=(255, 255, 255))
    draw.text((8, 6), text, fill=(0, 0, 0), font=font)
    return np.asarray(image)


def greedy_frames(model: Any, env: gym.Env, seed: int) -> tuple[list[np.ndarray], float]:
    """Render one greedy episode: the frames (the start and after each step) and its return.

    Each frame shows its step and the return so far, so the GIF can be read like the lab's printout.

    :param model: the model
    :param env: an env made with ``render_mode="rgb_array"``
    :param seed: the reset seed
    """
    obs, _ = env.reset(seed=seed)
    frames = [label_frame(env.render(), "step 0  return 0")]  # type: ignore[arg-type]
    total, done, step = 0.0, False, 0
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(int(action))
        total += float(reward)
        step += 1
        frames.append(label_frame(env.render(), f"step {step}  return {total:g}"))  # type: ignore[arg-type]
        done = terminated or truncated
    env.close()
    return frames, total
