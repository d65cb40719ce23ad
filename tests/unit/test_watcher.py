"""The run watcher over real child processes in their own process groups (no world, no Zenoh):
a run ends when its world server exits, a child that dies is named, a wait with a timeout is
bounded, and close leaves no process of any group behind."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from tests.integration.conftest import group_alive
from usar_swarm.apps.launcher import RunHandle, _spawn
from usar_swarm.apps.watcher import ChildExited, RunWatcher


def _groups_gone(handle: RunHandle, timeout_s: float = 5.0) -> bool:
    """Every child's process group is empty (a killed grandchild stays a zombie until init
    reaps it, so this waits a little)."""
    deadline = time.monotonic() + timeout_s
    while any(group_alive(c.proc.pid) for c in handle.children):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def _run(tmp: Path, **code: str) -> RunHandle:
    """A run whose children execute the given Python code; the first one is the world."""
    (tmp / "logs").mkdir(exist_ok=True)
    handle = RunHandle(run_dir=tmp, world="w0", endpoint="tcp/127.0.0.1:0")
    for name, src in code.items():
        log = tmp / "logs" / f"{name}.log"
        handle.children.append(_spawn(name, [sys.executable, "-c", src], log))
    return handle


SLEEP = "import time; time.sleep(60)"


def test_a_wait_ends_when_the_world_server_exits(tmp_path: Path) -> None:
    handle = _run(tmp_path, world="import time; time.sleep(0.5)", r1=SLEEP)
    polls: list[list[str]] = []

    def look(w: RunWatcher) -> None:
        polls.append(list(w.run.dead))

    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        t0 = time.monotonic()
        outcome = watch.wait(timeout_s=30, on_poll=look)
        assert time.monotonic() - t0 < 10
        assert not outcome.interrupted and not outcome.timed_out
        assert polls and all(dead == [] for dead in polls)
    assert watch.codes is not None and watch.codes["world"] == 0
    assert _groups_gone(handle)


def test_a_dead_agent_is_named_and_its_crash_stops_the_run(tmp_path: Path) -> None:
    handle = _run(tmp_path, world=SLEEP, r1=SLEEP, r2="raise SystemExit(3)")
    with RunWatcher(handle, stats=False, stop_on_crash=True, crash_grace_s=0.3) as watch:
        outcome = watch.wait(timeout_s=30)
        run = watch.run
        assert not outcome.timed_out
        assert run.dead == ["r2"] and run.dead_agents == ["r2"]
        assert run.stop_reason == "agent r2 exited"
        with pytest.raises(ChildExited, match=r"^agent r2 exited \(3\); see .*/logs$"):
            watch.check()
    assert watch.codes == {"world": -2, "r1": -2, "r2": 3}  # the rest stopped with SIGINT


def test_check_names_a_world_server_that_exited(tmp_path: Path) -> None:
    handle = _run(tmp_path, world="raise SystemExit(1)", r1=SLEEP)
    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        watch.wait(timeout_s=30)
        with pytest.raises(ChildExited, match=r"^the world server exited \(1\); see "):
            watch.check()
        assert watch.run.dead == ["world"] and watch.run.dead_agents == []


def test_a_wait_with_a_timeout_asks_a_stop_and_returns_after_the_grace(tmp_path: Path) -> None:
    handle = _run(tmp_path, world=SLEEP)
    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        t0 = time.monotonic()
        outcome = watch.wait(timeout_s=0.3, stop_grace_s=0.3)
        assert 0.5 < time.monotonic() - t0 < 5
        assert outcome.timed_out and not outcome.interrupted
        assert watch.run.stop_reason == "wall-time limit"
        assert watch.run.handle.server.proc.poll() is None  # the caller's close stops it


def test_close_leaves_no_process_of_any_group_and_is_idempotent(tmp_path: Path) -> None:
    # The world ignores SIGINT and starts a grandchild in its group: SIGTERM must reach both
    stubborn = (
        "import signal, subprocess, sys, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
        "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); time.sleep(60)"
    )
    handle = _run(tmp_path, world=stubborn, r1=SLEEP)
    time.sleep(0.5)  # let the grandchild start
    watch = RunWatcher(handle, stats=False)
    t0 = time.monotonic()
    codes = watch.close(grace_s=0.5)
    assert time.monotonic() - t0 < 8
    assert codes == {"world": -15, "r1": -2}
    assert _groups_gone(handle)
    assert watch.close() is codes


def test_an_interrupt_asks_a_stop_and_returns_flagged(tmp_path: Path) -> None:
    handle = _run(tmp_path, world="import time; time.sleep(1.0)")
    said = []

    def interrupt(w: RunWatcher) -> None:
        raise KeyboardInterrupt

    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        outcome = watch.wait(on_poll=interrupt, on_interrupt=lambda: said.append("stopping"))
        assert outcome.interrupted and said == ["stopping"]
        assert watch.run.stop_reason == "ctrl-c"
        assert watch.run.server_exited  # it was given the grace to end on its own
    assert watch.codes == {"world": 0}


def _wait_dead(watch: RunWatcher, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not watch.run.dead and time.monotonic() < deadline:
        watch.poll()
        time.sleep(0.05)


def test_a_dead_agent_is_restarted_up_to_the_limit_then_named(tmp_path: Path) -> None:
    handle = _run(tmp_path, world=SLEEP, r1=SLEEP, r2="raise SystemExit(3)")
    handle.restart_max = 2
    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        _wait_dead(watch)
        run = watch.run
        assert run.restarts == [("r2", 3), ("r2", 3)]
        assert run.dead == ["r2"]
        assert [c.name for c in handle.retired] == ["r2", "r2"]
        assert [c.restarts for c in handle.children] == [0, 0, 2]
    log = (tmp_path / "logs" / "r2.log").read_text()
    assert log.count("--- restarted after exit 3 ---") == 2
    assert watch.codes == {"world": -2, "r1": -2, "r2": 3}


def test_no_agent_is_restarted_once_a_stop_was_asked(tmp_path: Path) -> None:
    handle = _run(tmp_path, world=SLEEP, r1="import time; time.sleep(0.3); raise SystemExit(1)")
    handle.restart_max = 2
    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        watch.run.request_stop("done")
        _wait_dead(watch)
        assert watch.run.restarts == [] and watch.run.dead == ["r1"]


def test_a_ctrl_c_during_the_launch_stops_the_run_as_one_under_way(tmp_path: Path) -> None:
    handle = _run(tmp_path, world="import time; time.sleep(1.0)")
    handle.interrupted = True  # what launch() notes when a Ctrl-C came between two starts
    with RunWatcher(handle, stats=False, poll_s=0.05) as watch:
        outcome = watch.wait()
        assert outcome.interrupted and watch.run.stop_reason == "ctrl-c"
        assert watch.run.server_exited
    assert watch.codes == {"world": 0}
