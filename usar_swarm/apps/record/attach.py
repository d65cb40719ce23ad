"""What ``usar-swarm run --record/--view`` attaches to a launched world: a recorder in this
process and a viewer process, both ordinary Zenoh clients of the run's router."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console

from usar_swarm.apps.launcher import RunHandle
from usar_swarm.apps.record.check import RecordingCheck, check_records
from usar_swarm.apps.record.mcapfile import read_records

READY_TIMEOUT_S = 60.0  # the world answers its config within its start-up


@dataclass
class Attached:
    record_path: Path | None = None
    written: dict[str, int] = field(default_factory=dict)
    check: RecordingCheck | None = None


@contextlib.contextmanager
def attach(handle: RunHandle, *, record: bool, view: bool, console: Console) -> Iterator[Attached]:
    """Record ``handle``'s world into its ``record.mcap`` and/or start a viewer on it while the
    block runs; the recording is finished and checked against the senders' counters when it
    ends."""
    endpoint, world, run_dir = handle.endpoint, handle.world, handle.run_dir
    out = Attached()
    viewer = _start_viewer(endpoint, world, run_dir) if view else None
    session = recorder = None
    if record:
        from usar_swarm.apps.record.recorder import open_recorder

        out.record_path = run_dir / "record.mcap"
        session, recorder = open_recorder(endpoint, world, out.record_path)
        if not recorder.wait_ready(READY_TIMEOUT_S):
            console.print(f"[yellow]recorder: world {world!r} gave no config[/yellow]")
    try:
        yield out
    finally:
        if recorder is not None and session is not None:
            out.written = recorder.close()
            session.close()
        if viewer is not None:
            _stop(viewer)
    if out.record_path is not None:
        out.check = check_records(read_records(out.record_path))
        c = out.check
        console.print(
            f"recorded {c.messages} messages to {out.record_path}; senders' counted streams: "
            f"{c.recorded} of {c.sent} recorded, {c.missing} missing"
        )


def _start_viewer(endpoint: str, world: str, run_dir: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "view", "--connect", endpoint]
    argv += ["--world", world]
    log = (run_dir / "logs" / "viewer.log").open("wb")
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    log.close()
    return proc


def _stop(proc: subprocess.Popen) -> None:
    for sig, wait_s in ((signal.SIGINT, 5.0), (signal.SIGKILL, 3.0)):
        if proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=wait_s)
