"""When the compare driver dies, even by SIGKILL, its worker processes (and the forkserver and
resource tracker with them) exit rather than train on for nobody. Linux: it reads /proc."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.skipif(not pathlib.Path("/proc/self/stat").exists(), reason="reads /proc")

# Bounds, not timings: how long to wait for the runs to start, and for the processes to go.
START_BOUND_SECONDS = 300
EXIT_BOUND_SECONDS = 120


def _stat(pid: int) -> list[str] | None:
    try:
        text = pathlib.Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces


def descendants(root: int) -> list[int]:
    """Every process below ``root``, from each process's parent in /proc."""
    children: dict[int, list[int]] = {}
    for path in pathlib.Path("/proc").glob("[0-9]*"):
        fields = _stat(int(path.name))
        if fields is not None:
            children.setdefault(int(fields[1]), []).append(int(path.name))
    found, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def running(pid: int) -> bool:
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"  # a zombie has exited; its parent is gone


def test_the_workers_exit_when_the_driver_is_killed(tmp_path):
    out = tmp_path / "out"
    # Long runs (DQN, 50,000 steps), so that they are still training when the driver dies.
    command = [sys.executable, "-m", "tabular_sb3", "compare", "CartPole-v1", "--algos", "dqn"]
    command += ["--seeds", "2", "--timesteps", "50000", "--jobs", "2", "--out", str(out)]
    driver = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + START_BOUND_SECONDS
        while len(list(out.glob("runs/*/run.log"))) < 2:  # each worker has started its run
            assert driver.poll() is None, "the driver ended before its runs started"
            assert time.monotonic() < deadline, "the runs did not start"
            time.sleep(0.2)
        processes = descendants(driver.pid)
        assert len(processes) >= 2  # the workers, and the forkserver where there is one
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    deadline = time.monotonic() + EXIT_BOUND_SECONDS
    while any(running(pid) for pid in processes) and time.monotonic() < deadline:
        time.sleep(0.5)
    left = [pid for pid in processes if running(pid)]
    for pid in left:  # this test's own processes: do not leave them to train on
        os.kill(pid, signal.SIGKILL)
    assert left == []
    assert list(out.glob("runs/*/result.json")) == []  # nothing half-done was stored
