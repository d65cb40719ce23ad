"""``usar-swarm run --record``: a Zenoh client that writes every message of a world to MCAP.

It subscribes to ``usar/<w>/**`` (the radio's peer traffic included: peers learn the
recorder's subscription from the router like any other), hands each sample to one writer
thread through an unbounded queue (the Zenoh threads never wait on the disk, so a reliable
sender is never held up), and asks the world for its config after subscribing: the answer
comes through the router after the subscription did, so from then on the world's
publications reach the recorder. Nothing is dropped; what it wrote is counted by type.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from pathlib import Path

import zenoh

from usar_swarm.apps.record.mcapfile import RecordWriter
from usar_swarm.base import atomic, keys
from usar_swarm.base.codec import SCHEMA_VERSION, DropCounter, decode
from usar_swarm.base.credentials import Login
from usar_swarm.base.messages import Clock
from usar_swarm.base.transport import connect_to, guard


class Recorder:
    """Records world ``world`` on ``session`` into ``path`` until :meth:`close`."""

    def __init__(self, session: zenoh.Session, world: str, path: Path) -> None:
        self.session = session
        self.world = world
        self.path = Path(path)
        self.received = 0
        self.drops = DropCounter(label="recorder")
        self._sim_ns = 0
        self._queue: queue.SimpleQueue[tuple[str, bytes, int, int] | None] = queue.SimpleQueue()
        self._config: str | None = None
        self._sub = session.declare_subscriber(
            f"{keys.world(world)}/**", guard("record", self._on_sample, self.drops)
        )
        # Written beside the target, moved into place when finished (atomic.replacing)
        self._files = contextlib.ExitStack()
        self._fh = self._files.enter_context(atomic.replacing(self.path)).open("wb")
        self._writer: RecordWriter | None = None
        self._thread = threading.Thread(target=self._write_loop, name="recorder", daemon=True)
        self._started_ns = time.time_ns()

    def wait_ready(self, timeout_s: float) -> bool:
        """Ask the world for its config (after the subscription, through the router); True
        once it answered, and the writer starts with that config in the file's metadata."""
        self._config = self._ask_config(timeout_s=timeout_s) or self._config
        meta = {
            "world": self.world,
            "schema_version": str(SCHEMA_VERSION),
            "started_wall_ns": str(self._started_ns),
            "config": self._config or "",
        }
        self._writer = RecordWriter(self._fh, meta=meta)
        self._thread.start()
        return bool(self._config)

    def _ask_config(self, *, timeout_s: float) -> str | None:
        if timeout_s <= 0:
            return None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for reply in self.session.get(keys.config(self.world), timeout=1.0):
                if reply.ok is not None:
                    return reply.ok.payload.to_bytes().decode("utf-8", errors="replace")
            time.sleep(0.1)
        return None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        wall_ns = time.time_ns()
        if key.endswith("/clock"):
            clock = decode(payload, Clock, self.drops, key=key)
            if clock is not None:
                self._sim_ns = round(clock.stamp * 1e9)
        self.received += 1
        self._queue.put((key, payload, self._sim_ns, wall_ns))

    def _write_loop(self) -> None:
        assert self._writer is not None
        while True:
            item = self._queue.get()
            if item is None:  # close() asked to stop
                return
            key, payload, sim_ns, wall_ns = item
            self._writer.write(key, payload, sim_ns=sim_ns, wall_ns=wall_ns)

    @property
    def written(self) -> dict[str, int]:
        return dict(self._writer.written) if self._writer is not None else {}

    def close(self, *, drain_s: float = 1.0) -> dict[str, int]:
        """Stop subscribing (after ``drain_s`` more seconds of listening), write what is
        queued, finish the file and move it into place; the counts written by type."""
        time.sleep(drain_s)
        with contextlib.suppress(Exception):
            self._sub.undeclare()
        if self._writer is None:
            self.wait_ready(timeout_s=0.0)
        assert self._writer is not None
        self._queue.put(None)
        self._thread.join()
        stats = {
            "received": str(self.received),
            "written": str(sum(self._writer.written.values())),
            "by_type": ",".join(f"{k}={v}" for k, v in sorted(self._writer.written.items())),
        }
        self._writer.finish(stats)
        self._fh.close()
        self._files.close()
        return self.written


def open_recorder(
    endpoint: str, world: str, path: Path, *, login: Login | None = None
) -> tuple[zenoh.Session, Recorder]:
    """A session joined to ``endpoint`` (logged in as ``login``, the run's control identity,
    where the run takes logins) with a recorder on it (the caller closes both)."""
    session = connect_to(endpoint, login)
    return session, Recorder(session, world, path)
