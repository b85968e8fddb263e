"""Make the TensorBoard figure of docs/guide/tensorboard.md from a real training run.

Trains TabularQ on Taxi-v4 with TensorBoard logging, reads the run's event file back with
TensorBoard's EventAccumulator, and plots two scalars the way TensorBoard's scalar cards show them
(the raw points, faint, and TensorBoard's debiased exponential smoothing on top).

Run from the repository root, with the package importable:

    PYTHONPATH=. python docs/_scripts/tensorboard_figure.py

It prints the run folder, the scalar tags found and the last values, and writes
docs/_static/tensorboard_taxi.png.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from tabular_sb3 import TabularQ

DOCS = pathlib.Path(__file__).resolve().parent.parent
TAGS = ("rollout/ep_rew_mean", "train/loss")
SMOOTHING = 0.6  # TensorBoard's default smoothing weight
COLOR = "#e8710a"  # the orange TensorBoard gives a first run


def smooth(values: list[float], weight: float) -> list[float]:
    """TensorBoard's smoothing: an exponential moving average, debiased for the first points."""
    smoothed, last, debias = [], 0.0, 0.0
    for value in values:
        last = last * weight + (1.0 - weight) * value
        debias = debias * weight + (1.0 - weight)
        smoothed.append(last / debias)
    return smoothed


def train(logdir: pathlib.Path, timesteps: int, seed: int) -> pathlib.Path:
    model = TabularQ("Taxi-v4", learning_rate=0.5, seed=seed, tensorboard_log=str(logdir))
    model.learn(total_timesteps=timesteps, log_interval=4)
    return logdir / "TabularQ_1"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=80_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=pathlib.Path, default=DOCS / "_static" / "tensorboard_taxi.png")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        run = train(pathlib.Path(tmp), args.timesteps, args.seed)
        accumulator = EventAccumulator(str(run))
        accumulator.Reload()
        tags = sorted(accumulator.Tags()["scalars"])
        print(f"run folder: {run.name}")
        print(f"scalar tags: {', '.join(tags)}")
        series = {tag: accumulator.Scalars(tag) for tag in TAGS}

    figure, axes = plt.subplots(1, len(TAGS), figsize=(10, 3.4), layout="constrained")
    for axis, tag in zip(axes, TAGS, strict=True):
        steps = [event.step for event in series[tag]]
        values = [event.value for event in series[tag]]
        print(f"{tag}: {len(values)} points, last {values[-1]:.3f} at step {steps[-1]}")
        axis.plot(steps, values, color=COLOR, alpha=0.25, linewidth=1)
        axis.plot(steps, smooth(values, SMOOTHING), color=COLOR, linewidth=1.5)
        axis.set_title(tag, loc="left", fontsize=10)
        axis.set_xlabel("step")
        axis.grid(color="#e0e0e0", linewidth=0.6)
        for side in ("top", "right"):
            axis.spines[side].set_visible(False)
    figure.suptitle(f"TabularQ on Taxi-v4 (learning_rate=0.5, seed={args.seed}), run {run.name}", fontsize=10)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
