"""Start a world server and one robot-agent process per robot, watch them, tear them down.

Every child runs in its own process group so that teardown reaches its children too, and every
wait has a timeout: a run never leaves orphans behind and never hangs.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from usar_swarm import keys
from usar_swarm.codec import decode, encode
from usar_swarm.config import Config, dump_config
from usar_swarm.messages import Control, WorldStats
from usar_swarm.transport import ZenohOptions, open_session, resolve_endpoints


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log: Path


@dataclass
class RunHandle:
    """A launched world with its agents."""

    run_dir: Path
    world: str
    endpoint: str
    children: list[Child] = field(default_factory=list)

    @property
    def server(self) -> Child:
        return self.children[0]


def new_run_dir(config: Config) -> Path:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = config.run.out_dir.resolve() / f"{config.run.name}-{stamp}"
    run_dir, n = base, 1
    while run_dir.exists():
        n += 1
        run_dir = base.with_name(f"{base.name}-{n}")
    (run_dir / "logs").mkdir(parents=True)
    return run_dir


def _spawn(name: str, argv: list[str], log: Path) -> Child:
    fh = log.open("wb")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        argv, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, env=env
    )
    fh.close()
    return Child(name, proc, log)


def launch(
    config: Config, *, run_dir: Path | None = None, agents: bool = True, quiet_agents: bool = False
) -> RunHandle:
    """Write the run folder, start the world server, then the agents."""
    listen = resolve_endpoints(config.zenoh.listen)
    config.zenoh.listen = listen
    run_dir = run_dir or new_run_dir(config)
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(dump_config(config))
    endpoint = listen[0]
    handle = RunHandle(run_dir=run_dir, world=config.run.world_name, endpoint=endpoint)
    py = sys.executable
    handle.children.append(
        _spawn(
            "world",
            [
                py,
                "-m",
                "world_server",
                "--config",
                str(run_dir / "config.yaml"),
                "--run-dir",
                str(run_dir),
            ],
            run_dir / "logs" / "world.log",
        )
    )
    if agents:
        for name in config.robots.robot_names():
            argv = [
                py,
                "-m",
                "robot_agent",
                "--world",
                handle.world,
                "--robot",
                name,
                "--connect",
                endpoint,
                "--run-dir",
                str(run_dir),
            ]
            handle.children.append(_spawn(name, argv, run_dir / "logs" / f"{name}.log"))
    return handle


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


def teardown(handle: RunHandle, *, grace_s: float = 10.0) -> dict[str, int | None]:
    """Stop every child: SIGINT, then SIGTERM, then SIGKILL, each with a deadline."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        alive = [c for c in handle.children if c.proc.poll() is None]
        if not alive:
            break
        for c in alive:
            _signal_group(c.proc, sig)
        deadline = time.monotonic() + wait_s
        for c in alive:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=max(0.05, deadline - time.monotonic()))
    # Reap whatever is left of each group (grandchildren included).
    for c in handle.children:
        _signal_group(c.proc, signal.SIGKILL)
    return {c.name: c.proc.returncode for c in handle.children}


def progress_bar(console) -> Progress:
    """The run progress bar shared by ``usar-swarm run`` and the evaluations."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=console,
    )


class StatsWatcher:
    """Follows the world's 1 Hz stats over Zenoh (for progress bars and tests)."""

    def __init__(self, endpoint: str, world: str) -> None:
        self.session = open_session(ZenohOptions(mode="peer", connect=[endpoint]))
        self.world = world
        self.latest: WorldStats | None = None
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(keys.metrics(world), self._on_stats)

    def _on_stats(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), WorldStats)
        if msg is not None:
            with self._lock:
                self.latest = msg

    def request_stop(self, reason: str) -> None:
        self.session.put(keys.ctl(self.world, "stop"), encode(Control("stop", {"reason": reason})))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()
            self.session.close()
