"""Fixtures for integration tests: real processes in their own groups, always torn down."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Generic, TypeVar

import pytest
import zenoh

from usar_swarm.base.codec import decode

REPO = Path(__file__).resolve().parents[2]


class Procs:
    """Processes started by a test; each in its own process group."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = (self.tmp / f"{name}.log").open("wb")
        proc = subprocess.Popen(
            [sys.executable, *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=REPO,
            start_new_session=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        log.close()
        self.procs.append((name, proc))
        return proc

    def log(self, name: str) -> str:
        path = self.tmp / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def wait_all(self, timeout_s: float) -> dict[str, int | None]:
        deadline = time.monotonic() + timeout_s
        for _, proc in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        return {name: proc.poll() for name, proc in self.procs}

    def teardown(self) -> None:
        for sig in (signal.SIGINT, signal.SIGKILL):
            for _, proc in self.procs:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(proc.pid, sig)
            for _, proc in self.procs:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=5)


M = TypeVar("M")


class Inbox(Generic[M]):
    """The messages of one type arriving on a key (a wildcard too), decoded and kept in order
    on the subscriber's thread; read them under ``lock`` or through ``snapshot``."""

    def __init__(self, session: zenoh.Session, key: str, cls: type[M]) -> None:
        self.cls = cls
        self.lock = threading.Lock()
        self.items: list[M] = []
        self._sub: Any = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), self.cls)
        if msg is not None:
            with self.lock:
                self.items.append(msg)

    def snapshot(self) -> list[M]:
        with self.lock:
            return list(self.items)

    def wait(self, proc: subprocess.Popen, timeout_s: float = 60.0) -> list[M]:
        """Wait until a message arrives, ``proc`` exits or the time is up; what arrived."""
        deadline = time.monotonic() + timeout_s
        while not self.items and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        return self.snapshot()

    def close(self) -> None:
        self._sub.undeclare()


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.teardown()
