"""Run a launched world to its end while watching the agents' status (for evaluations)."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path

import zenoh
from rich.console import Console

from usar_swarm.apps.launcher import launch, progress_bar
from usar_swarm.apps.watcher import RunWatcher
from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode
from usar_swarm.base.config import Config
from usar_swarm.base.messages import Status
from usar_swarm.base.transport import guard


class StatusWatcher:
    """Latest status of every robot of a world."""

    def __init__(self, session: zenoh.Session, world: str) -> None:
        self.latest: dict[str, Status] = {}
        self._lock = threading.Lock()
        self.drops = DropCounter(label="status watcher")
        self._sub = session.declare_subscriber(
            keys.robot_any(world, "status"), guard("status", self._on, self.drops)
        )

    def _on(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Status, self.drops, key=str(sample.key_expr))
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
    """Launch, show progress, stop when ``finished(statuses)``, at the end or after
    ``wall_limit_s``; the summary and the exit codes."""
    with RunWatcher(launch(config, run_dir=run_dir)) as watch:
        run = watch.run
        assert run.stats is not None
        statuses = StatusWatcher(run.stats.session, run.world)
        try:
            with progress_bar(console) as progress:
                task = progress.add_task("starting", total=config.run.duration_s, info="")

                def follow(w: RunWatcher) -> str | None:
                    snap = statuses.snapshot()
                    s = run.latest
                    if s is not None:
                        progress.update(
                            task,
                            completed=s.stamp,
                            description=s.state,
                            info=f"sim {s.stamp:6.1f}s rtf {s.rtf:4.2f} {describe(snap)}",
                        )
                    return "evaluation complete" if snap and finished(snap) else None

                outcome = watch.wait(timeout_s=wall_limit_s, on_poll=follow)
        finally:
            statuses.close()
        codes = watch.close()
    if outcome.interrupted:
        raise KeyboardInterrupt
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return summary, codes
