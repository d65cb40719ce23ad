"""Start a world server and one robot-agent process per robot, watch them, tear them down.

Every child runs in its own process group so that teardown reaches its children too, and every
wait has a timeout: a run never leaves orphans behind and never hangs.

``launch_worlds`` runs K isolated worlds side by side on one Zenoh network (training): the
launcher holds the network's one router, world k is named ``w<k>`` (keys under ``usar/w<k>/``)
with the seed + k and its own run sub-folder, and its world server and agents are peers that
join that router.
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
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from usar_swarm.base import access, atomic, keys
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.config import Config, dump_config
from usar_swarm.base.credentials import (
    DIR_NAME,
    Login,
    login_path,
    read_login,
    users_path,
    write_credentials,
)
from usar_swarm.base.messages import Control, WorldStats
from usar_swarm.base.transport import (
    ZenohOptions,
    guard,
    open_session,
    open_while,
    resolve_endpoints,
)


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log: Path
    argv: list[str] = field(default_factory=list)
    restarts: int = 0  # times this child's process was started again after it died
    holds_sigint: bool = False  # started with SIGINT blocked, until it can take one


@dataclass
class RunHandle:
    """A launched world with its agents."""

    run_dir: Path
    world: str
    endpoint: str
    children: list[Child] = field(default_factory=list)
    restart_max: int = 0  # run.restart.max_per_robot: restarts of each agent's process
    interrupted: bool = False  # a Ctrl-C came while the processes were being started
    retired: list[Child] = field(default_factory=list)  # processes that died and were replaced
    credentials: Path | None = None  # the run's credentials folder (zenoh.security auth)

    @property
    def server(self) -> Child:
        return self.children[0]

    def login(self, user: str = access.CONTROL) -> Login | None:
        """``user``'s login to this run's router (None: the run takes no logins)."""
        if self.credentials is None:
            return None
        return read_login(login_path(self.credentials, user))


@dataclass
class WorldsHandle:
    """K worlds launched side by side, and the router they share (held by this process)."""

    run_dir: Path
    endpoint: str
    router: zenoh.Session
    runs: list[RunHandle] = field(default_factory=list)
    credentials: Path | None = None  # every world's logins (zenoh.security auth)

    @property
    def children(self) -> list[Child]:
        return [c for run in self.runs for c in run.children]


def new_run_dir(config: Config) -> Path:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = config.run.out_dir.resolve() / f"{config.run.name}-{stamp}"
    run_dir, n = base, 1
    while run_dir.exists():
        n += 1
        run_dir = base.with_name(f"{base.name}-{n}")
    (run_dir / "logs").mkdir(parents=True)
    return run_dir


def _spawn(
    name: str, argv: list[str], log: Path, *, append: bool = False, hold_sigint: bool = False
) -> Child:
    """Start a child in its own session. ``hold_sigint``: the child starts with SIGINT blocked
    (a blocked signal stays pending across exec), and unblocks it once it can answer one: a
    Ctrl-C during its interpreter's start-up then stops it where it saves what it must,
    instead of killing it before it could. Only for programs that unblock it
    (``world_server.__main__``, ``robot_agent.__main__``): any other would ignore SIGINT."""
    fh = log.open("ab" if append else "wb")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if hold_sigint else None
    try:
        proc = subprocess.Popen(
            argv, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, env=env
        )
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        fh.close()
    return Child(name, proc, log, argv=list(argv), holds_sigint=hold_sigint)


def restart_child(handle: RunHandle, child: Child) -> Child:
    """Start a dead child's process again with the same command line, its output appended
    to the same log; the new child takes the dead one's place (``retired`` keeps it)."""
    with child.log.open("ab") as fh:
        fh.write(f"\n--- restarted after exit {child.proc.returncode} ---\n".encode())
    new = _spawn(child.name, child.argv, child.log, append=True, hold_sigint=child.holds_sigint)
    new.restarts = child.restarts + 1
    handle.children[handle.children.index(child)] = new
    handle.retired.append(child)
    return new


def launch(
    config: Config,
    *,
    run_dir: Path | None = None,
    agents: bool = True,
    quiet_agents: bool = False,
    router: str | None = None,
    credentials: Path | None = None,
) -> RunHandle:
    """Write the run folder, start the world server, then the agents.

    Without ``router`` the world server is the run's Zenoh router; with it (an endpoint) the
    world server is a peer that joins that router, and so are the agents. With
    ``zenoh.security: auth`` every child gets its own login: from ``credentials`` (the
    router's folder, when it is not the world's), or written to ``<run_dir>/credentials``.
    """
    listen = resolve_endpoints(config.zenoh.listen)
    config.zenoh.listen = listen
    if router is not None:
        config.zenoh.connect = [router]
    run_dir = run_dir or new_run_dir(config)
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)
    atomic.write_text(run_dir / "config.yaml", dump_config(config))
    endpoint = router or listen[0]
    handle = RunHandle(
        run_dir=run_dir,
        world=config.run.world_name,
        endpoint=endpoint,
        restart_max=config.run.restart.max_per_robot,
    )
    if config.zenoh.security == "auth":
        handle.credentials = credentials or run_dir / DIR_NAME
        if credentials is None:
            write_credentials(
                handle.credentials, access.grants({handle.world: config.robots.robot_names()})
            )
    py = sys.executable
    server_argv = [
        py,
        "-m",
        "world_server",
        "--config",
        str(run_dir / "config.yaml"),
        "--run-dir",
        str(run_dir),
    ]
    if router is not None:
        server_argv += ["--zenoh-mode", "peer"]
    if handle.credentials is not None:
        server_argv += ["--credentials", str(handle.credentials)]
    # A Ctrl-C between two starts is kept for the watcher, which stops the run the way it
    # stops one under way (every process started, results written)
    with sigint_deferred() as asked:
        try:
            handle.children.append(
                _spawn("world", server_argv, run_dir / "logs" / "world.log", hold_sigint=True)
            )
            if agents:
                _spawn_agents(handle, config, run_dir)
        except BaseException:
            teardown(handle)
            raise
    handle.interrupted = bool(asked)
    return handle


@contextlib.contextmanager
def sigint_deferred() -> Iterator[list[int]]:
    """SIGINT within the block is noted (in the list it yields), not raised; on the main
    thread only (elsewhere the block runs as is)."""
    asked: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield asked
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: asked.append(signum))
    try:
        yield asked
    finally:
        signal.signal(signal.SIGINT, previous)


def _spawn_agents(handle: RunHandle, config: Config, run_dir: Path) -> None:
    for name in config.robots.robot_names():
        argv = [
            sys.executable,
            "-m",
            "robot_agent",
            "--world",
            handle.world,
            "--robot",
            name,
            "--connect",
            handle.endpoint,
            "--run-dir",
            str(run_dir),
        ]
        if handle.credentials is not None:
            user = access.robot_user(handle.world, name)
            argv += ["--credentials", str(login_path(handle.credentials, user))]
        log = run_dir / "logs" / f"{name}.log"
        handle.children.append(_spawn(name, argv, log, hold_sigint=True))


def world_config(config: Config, k: int) -> Config:
    """World k of a parallel run: named ``w<k>``, run (and world) seed + k, its own endpoint."""
    cfg = config.model_copy(deep=True)
    cfg.run.world_name = f"w{k}"
    cfg.run.seed = config.run.seed + k
    if config.world.seed is not None:
        cfg.world.seed = config.world.seed + k
    cfg.zenoh.listen = ["tcp/127.0.0.1:0"]
    return cfg


def launch_worlds(config: Config, *, worlds: int, run_dir: Path | None = None) -> WorldsHandle:
    """K isolated worlds on one Zenoh network: the router here, on ``config.zenoh.listen``."""
    if worlds < 1:
        raise ValueError(f"worlds must be at least 1, got {worlds}")
    endpoint = resolve_endpoints(config.zenoh.listen)[0]
    run_dir = run_dir or new_run_dir(config)
    configs = [world_config(config, k) for k in range(worlds)]
    opts = ZenohOptions(mode="router", listen=[endpoint])
    cred_dir = None
    if config.zenoh.security == "auth":
        cred_dir = run_dir / DIR_NAME
        grants = access.grants({c.run.world_name: c.robots.robot_names() for c in configs})
        write_credentials(cred_dir, grants)
        opts.users_file, opts.acl = str(users_path(cred_dir)), access.acl_config(grants)
    router = open_session(opts)
    handle = WorldsHandle(run_dir=run_dir, endpoint=endpoint, router=router, credentials=cred_dir)
    try:
        for cfg in configs:
            handle.runs.append(
                launch(
                    cfg, run_dir=run_dir / cfg.run.world_name, router=endpoint, credentials=cred_dir
                )
            )
    except BaseException:
        teardown_worlds(handle)
        raise
    return handle


def teardown_worlds(handle: WorldsHandle, *, grace_s: float = 10.0) -> dict[str, int | None]:
    """Stop every world's processes (all at once, each with the deadlines of ``teardown``),
    then the router; codes are keyed ``<world>/<process>``."""
    teardown(RunHandle(handle.run_dir, "", handle.endpoint, handle.children), grace_s=grace_s)
    with contextlib.suppress(Exception):
        handle.router.close()
    return {f"{run.world}/{c.name}": c.proc.returncode for run in handle.runs for c in run.children}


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

    def __init__(
        self,
        endpoint: str,
        world: str,
        *,
        session: zenoh.Session | None = None,
        login: Login | None = None,
        router_alive: Callable[[], bool] = lambda: True,
    ) -> None:
        """``session``: watch on an open session (kept open on close) instead of a new one;
        ``login``: the control login a new session takes (a run with zenoh.security auth),
        waiting for the router while ``router_alive()``."""
        self._own = session is None
        self.session = session or open_while(
            ZenohOptions(mode="peer", connect=[endpoint], login=login),
            router_alive,
            timeout_s=120.0,
        )
        self.world = world
        self.latest: WorldStats | None = None
        self._lock = threading.Lock()
        self.drops = DropCounter(label="launcher")
        self._sub = self.session.declare_subscriber(
            keys.metrics(world), guard("stats", self._on_stats, self.drops)
        )

    def _on_stats(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), WorldStats, self.drops, key=str(sample.key_expr))
        if msg is not None:
            with self._lock:
                self.latest = msg

    def request_stop(self, reason: str) -> None:
        self.session.put(
            keys.ctl(self.world, "stop"), encode(Control(command="stop", args={"reason": reason}))
        )

    def report_process(self, robot: str, event: str, *, code: int | None) -> None:
        """Tell the world an agent's process ``died`` (exit ``code``, negative: the signal),
        was ``restarted`` or ``given_up`` on (its events.jsonl and summary.json keep it)."""
        sig = signal.Signals(-code).name if code is not None and code < 0 else None
        args = {"robot": robot, "event": event, "code": code, "signal": sig}
        self.session.put(
            keys.ctl(self.world, "process"), encode(Control(command="process", args=args))
        )

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()
            if self._own:
                self.session.close()
