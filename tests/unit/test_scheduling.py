"""The agents' batch scheduling: every thread of the process, and the mode that asks for it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from usar_swarm.base.config.profiles import load_config_with_profile

pytestmark = pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="Linux only")

CHILD = """
import os, threading
from robot_agent.scheduling import batch_scheduling
stop = threading.Event()
before = threading.Thread(target=stop.wait, args=(30,)); before.start()
n = batch_scheduling()
after = threading.Thread(target=stop.wait, args=(30,)); after.start()
policies = {os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")}
stop.set()
print(n, len(os.listdir("/proc/self/task")), sorted(policies) == [os.SCHED_BATCH])
"""


def test_every_thread_is_batch_scheduled_and_later_threads_inherit_it() -> None:
    # In a child: the policy must not leak into the test process
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60, check=True
    ).stdout.split()
    set_count, threads, all_batch = int(out[0]), int(out[1]), out[2] == "True"
    assert set_count >= 2  # the main thread and the one started before
    assert threads == set_count + 1  # and the one started after, which inherited it
    assert all_batch
    assert os.sched_getscheduler(0) != os.SCHED_BATCH


@pytest.mark.parametrize(
    ("mode", "setting", "batch"),
    [
        ("lockstep", "auto", True),
        ("fast", "auto", False),
        ("realtime", "auto", False),
        ("fast", "batch", True),
        ("lockstep", "normal", False),
    ],
)
def test_auto_is_batch_in_lockstep_only(mode: str, setting: str, batch: bool) -> None:
    cfg = load_config_with_profile(
        None, profile=None, overrides={"run.mode": mode, "run.agent_scheduling": setting}
    )
    assert cfg.run.agents_batch_scheduled is batch
