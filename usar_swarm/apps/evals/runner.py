"""Run a launched world to its end while watching the agents' status (for evaluations)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh
from rich.console import Console

from usar_swarm.apps.launcher import StatsWatcher, launch, progress_bar, teardown
from usar_swarm.base import keys
from usar_swarm.base.codec import decode
from usar_swarm.base.config import Config
from usar_swarm.base.messages import Status


class StatusWatcher:
    """Latest status of every robot of a world."""

    def __init__(self, session: zenoh.Session, world: str) -> None:
        self.latest: dict[str, Status] = {}
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys.robot_any(world, "status"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Status)
        if msg is not None:
            with self._lock:
                self.latest[msg.robot] = msg

    def snapshot(self) -> dict[str, Status]:
        with self._lock:
            return dict(self.latest)

    def close(self) -> None:
        self._sub.undeclare()


def run_watched(
    config: Config,
    *,
    run_dir: Path,
    console: Console,
    finished: Callable[[dict[str, Status]], bool],
    describe: Callable[[dict[str, Status]], str] = lambda _: "",
    wall_limit_s: float = 3600.0,
) -> tuple[dict, dict[str, int | None]]:
    """Launch, show progress, stop when ``finished(statuses)`` or at the end; the summary."""
    handle = launch(config, run_dir=run_dir)
    stats = StatsWatcher(handle.endpoint, handle.world)
    statuses = StatusWatcher(stats.session, handle.world)
    stop_sent = False
    deadline = time.monotonic() + wall_limit_s
    try:
        with progress_bar(console) as progress:
            task = progress.add_task("starting", total=config.run.duration_s, info="")
            while handle.server.proc.poll() is None:
                snap = statuses.snapshot()
                if not stop_sent and snap and finished(snap):
                    stats.request_stop("evaluation complete")
                    stop_sent = True
                if not stop_sent and time.monotonic() > deadline:
                    stats.request_stop("wall-time limit")
                    stop_sent = True
                s = stats.latest
                if s is not None:
                    progress.update(
                        task,
                        completed=s.stamp,
                        description=s.state,
                        info=f"sim {s.stamp:6.1f}s rtf {s.rtf:4.2f} {describe(snap)}",
                    )
                time.sleep(0.25)
    finally:
        statuses.close()
        stats.close()
        codes = teardown(handle)
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return summary, codes
