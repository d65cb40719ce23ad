"""The Ray runner's parts that run without Ray: CPU reservations, the packed trial folder,
and the reaper that takes a trial's process groups down with a worker that dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from usar_swarm.apps.experiment.ray_runner import _pack, _unpack, trial_cpus
from usar_swarm.apps.experiment.trials import Trial
from usar_swarm.apps.ray_cluster import RAY_ENV, apply_env, world_cpus


def _trial(robots: int, profile: str) -> Trial:
    return Trial(0, "12", robots, "bottom_left", profile, 1, 25.0, Path("w.yaml"))


def test_cpus_follow_team_size_and_profile() -> None:
    assert trial_cpus(_trial(2, "training")) == 1.5
    assert trial_cpus(_trial(3, "training")) == 2.0
    assert trial_cpus(_trial(3, "full")) == 4.0
    assert world_cpus(2, "training") == 1.5 and world_cpus(2, None) == 3.0


def test_ray_settings_keep_what_the_user_set() -> None:
    env = apply_env({"RAY_worker_niceness": "5"})
    assert env["RAY_worker_niceness"] == "5"
    assert {k: env[k] for k in RAY_ENV if k != "RAY_worker_niceness"} == {
        k: v for k, v in RAY_ENV.items() if k != "RAY_worker_niceness"
    }
    assert all(k.startswith("RAY_") and v.isdigit() for k, v in RAY_ENV.items())


def test_trial_folder_round_trips(tmp_path: Path) -> None:
    src = tmp_path / "src"
    (src / "logs").mkdir(parents=True)
    (src / "summary.json").write_text('{"coverage": 0.97}')
    (src / "logs" / "world.log").write_bytes(b"\x00\x01log")
    dst = tmp_path / "dst"
    dst.mkdir()
    _unpack(_pack(src), dst)
    assert (dst / "summary.json").read_text() == '{"coverage": 0.97}'
    assert (dst / "logs" / "world.log").read_bytes() == b"\x00\x01log"


# A stand-in for a task's worker: starts a process group, guards it, waits to be killed
_TASK = """
import subprocess, sys, time
from usar_swarm.apps.experiment.ray_runner import guard_groups, release
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"],
                         start_new_session=True)
reaper = guard_groups([child.pid])
print(child.pid, flush=True)
if sys.argv[1] == "release":
    release(reaper)
    print("released", flush=True)
time.sleep(120)
"""


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _start(mode: str) -> tuple[subprocess.Popen, int]:
    task = subprocess.Popen(
        [sys.executable, "-c", _TASK, mode], stdout=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    assert task.stdout is not None
    child = int(task.stdout.readline())
    if mode == "release":
        assert task.stdout.readline().strip() == "released"
    return task, child


def _wait_gone(pgid: int, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and _group_alive(pgid):
        time.sleep(0.1)
    return not _group_alive(pgid)


def test_the_reaper_kills_the_groups_of_a_worker_that_died() -> None:
    task, child = _start("guard")
    try:
        assert _group_alive(child)
        os.killpg(task.pid, signal.SIGKILL)  # the worker dies without tearing down
        task.wait(timeout=10)
        assert _wait_gone(child)
    finally:
        for pg in (task.pid, child):
            if _group_alive(pg):
                os.killpg(pg, signal.SIGKILL)


def test_a_released_reaper_kills_nothing() -> None:
    task, child = _start("release")
    try:
        os.killpg(task.pid, signal.SIGKILL)
        task.wait(timeout=10)
        time.sleep(1.0)
        assert _group_alive(child)  # torn down by its owner, not by the reaper
    finally:
        for pg in (task.pid, child):
            if _group_alive(pg):
                os.killpg(pg, signal.SIGKILL)
