"""TabularQ's presets against DQN on the three classic-control envs: one table, one protocol.

For each env this runs ``tabular-sb3 compare ENV_ID`` (the compare protocol: 5 seeds, 20-episode
greedy evaluations every 5,000 steps, a final 100-episode one, DQN with rl-zoo3's hyperparameters
and budget) into ``--out/ENV_ID``, then reads each ``summary.json`` and prints one Markdown table:
per env and algorithm the final return's IQM and 95% CI, the seeds reaching the solved threshold,
the median steps and training seconds to it, and the training steps per second.

    python benchmarks/classic_control.py                       # everything (hours on 2 slow cores)
    python benchmarks/classic_control.py --envs Acrobot-v1 --seeds 3
    python benchmarks/classic_control.py --table-only          # the table of runs already made

Finished runs are kept in ``--out`` (``compare`` skips them), so an interrupted benchmark goes on
where it stopped, and a DQN run made once serves every later TabularQ preset. CartPole-v1 gives
TabularQ 200,000 steps, its preset's own budget (it decays epsilon over half of it), and DQN its
zoo budget of 50,000: the steps to the threshold are the fair figure there.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import subprocess
import sys
from typing import Any

# (env id, compare's --timesteps, or None for DQN's zoo budget for both algorithms)
ENVS: dict[str, str | None] = {
    "MountainCar-v0": None,
    "CartPole-v1": "tabular_q=200000,dqn=50000",
    "Acrobot-v1": None,
}
_LABELS = {"tabular_q": "TabularQ (preset)", "dqn": "DQN (rl-zoo3)"}


def run_compare(env_id: str, out: pathlib.Path, seeds: int, jobs: int) -> None:
    """``tabular-sb3 compare ENV_ID`` with this benchmark's settings; raises if it fails."""
    command = [sys.executable, "-m", "tabular_sb3", "compare", env_id, "--out", str(out / env_id)]
    command += ["--seeds", str(seeds), "--jobs", str(jobs)]
    if ENVS[env_id] is not None:
        command += ["--timesteps", ENVS[env_id]]  # type: ignore[list-item]
    print("$", " ".join(command[1:]), flush=True)
    subprocess.run(command, check=True)


def _number(value: float | None, digits: int = 1) -> str:
    if value is None or not math.isfinite(value):
        return "not reached" if value is not None else "-"
    return f"{value:,.{digits}f}"


def _row(env_id: str, algo: str, entry: dict[str, Any]) -> str:
    final, steps = entry["final_return"], entry["steps_to_threshold"]
    seconds = entry["train_seconds_to_threshold"]
    interval = ""
    if final["ci_low"] is not None:  # no CI below compare's minimum number of seeds
        interval = f" [{_number(final['ci_low'])}, {_number(final['ci_high'])}]"
    reached = f"{steps['reached']} / {steps['n']}" if steps is not None else "-"
    label = _LABELS.get(algo, algo)
    return (
        f"| {env_id} | {label} | {entry['timesteps']:,} | {_number(final['iqm'])}{interval} "
        f"| {reached} | {_number(steps and steps['median'], 0)} | {_number(seconds and seconds['median'])} "
        f"| {_number(entry['steps_per_second']['iqm'], 0)} |"
    )


def table(out: pathlib.Path, env_ids: list[str]) -> str:
    """The Markdown table of the envs' ``summary.json`` files under ``out`` (missing ones skipped)."""
    lines = [
        "| env | algorithm | timesteps | final return, IQM [95% CI] | seeds reaching the threshold "
        "| steps to it, median | training s to it, median | training steps/s, IQM |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for env_id in env_ids:
        path = out / env_id / "summary.json"
        if not path.exists():
            print(f"(no {path}: {env_id} left out)", file=sys.stderr)
            continue
        summary = json.loads(path.read_text(encoding="utf-8"))
        lines += [_row(env_id, algo, entry) for algo, entry in summary["algorithms"].items()]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default=",".join(ENVS), help=f"comma-separated, from {', '.join(ENVS)}")
    parser.add_argument("--out", default="runs/classic_control", help="compare's output folders go below")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (default 2)")
    parser.add_argument("--table-only", action="store_true", help="print the table of the runs made")
    args = parser.parse_args()
    env_ids = [name.strip() for name in args.envs.split(",") if name.strip()]
    unknown = sorted(set(env_ids) - set(ENVS))
    if unknown:
        parser.error(f"--envs: unknown {', '.join(unknown)}; choose from {', '.join(ENVS)}")
    out = pathlib.Path(args.out)
    if not args.table_only:
        for env_id in env_ids:
            run_compare(env_id, out, args.seeds, args.jobs)
    print(table(out, env_ids))


if __name__ == "__main__":
    main()
