"""Opening Zenoh sessions the same way in every process.

Multicast scouting is always off (these machines have no multicast, and a stray peer on the
LAN must not join a run): peers find each other through the router they connect to, which
gossips their addresses so that agents then talk directly.

In a secured run (``zenoh.security: auth``, see ``usar_swarm.base.access``) every session
logs in with its own user name and password and is a *client* of the run's router: it
listens on nothing and all its traffic passes the router, which checks the user's rights
(access control) on every message.
"""

from __future__ import annotations

import json
import random
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from usar_swarm.base.codec import DropCounter
from usar_swarm.base.credentials import Login

A = TypeVar("A")


@dataclass
class ZenohOptions:
    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None
    login: Login | None = None  # log in to the router as this user (the session is a client)
    users_file: str | None = None  # router: the user dictionary every link must log in with
    acl: dict[str, Any] | None = None  # router: the ``access_control`` section
    connect_timeout_s: float = 60.0  # client: how long opening waits for the router


_PORT_PICKER = random.Random()  # its own state: a test's random.seed() must not make runs collide


def _ephemeral_low() -> int:
    """The lowest port the OS hands to outgoing connections (Linux; 32768 elsewhere)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_port(host: str = "127.0.0.1", attempts: int = 200) -> int:
    """A TCP port free right now, for a listener bound a moment later.

    The port is drawn below the OS's ephemeral range: a port from that range, free when
    probed, can be taken by any process's outgoing connection before the listener binds it.
    """
    high = _ephemeral_low()
    low = max(1024, high - 12000)
    for _ in range(attempts if high > low else 0):  # no ports below the range: the OS picks
        port = _PORT_PICKER.randrange(low, high)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # all taken: let the OS pick
        s.bind((host, 0))
        return int(s.getsockname()[1])


def resolve_endpoints(endpoints: list[str]) -> list[str]:
    """Replace port 0 in ``tcp/host:0`` endpoints with a free port."""
    out = []
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        if port == "0" and proto in ("tcp", "udp"):
            ep = f"{proto}/{host}:{free_port(host)}"
        out.append(ep)
    return out


_CLIENT_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}


def open_session(opts: ZenohOptions) -> zenoh.Session:
    conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    mode = "client" if opts.login is not None and opts.mode == "peer" else opts.mode
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if opts.connect:
        conf.insert_json5("connect/endpoints", json.dumps(opts.connect))
    listen = opts.listen or (["tcp/127.0.0.1:0"] if mode == "peer" else [])
    if listen and mode != "client":
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if mode == "client":
        # A client is nothing without its router: opening waits (retrying every 0.1-0.5 s)
        # until the router is up and has accepted the login, or fails after the timeout
        conf.insert_json5("connect/timeout_ms", str(int(opts.connect_timeout_s * 1000)))
        conf.insert_json5("connect/retry", json.dumps(_CLIENT_RETRY))
    if opts.login is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(opts.login.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(opts.login.password))
    if opts.users_file is not None:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(opts.users_file))
    if opts.acl is not None:
        conf.insert_json5("access_control", json.dumps(opts.acl))
    return zenoh.open(conf)


def connect_to(endpoint: str, login: Login | None = None) -> zenoh.Session:
    """A session joined to the one listening on ``endpoint``: a client of that router when
    ``login`` is given (a run with zenoh.security auth), otherwise a peer."""
    return open_session(ZenohOptions(mode="peer", connect=[endpoint], login=login))


def open_while(opts: ZenohOptions, alive: Callable[[], bool], *, timeout_s: float) -> zenoh.Session:
    """``open_session`` for a client whose router is a process just started: tries of about
    a second each while ``alive()`` holds (so a router that died, or Ctrl-C, ends the wait
    within a second), ``zenoh.ZError`` after ``timeout_s``. Non-clients open at once."""
    if opts.login is None and opts.mode != "client":
        return open_session(opts)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(replace(opts, connect_timeout_s=1.0))
        except zenoh.ZError:
            if not alive() or time.monotonic() > deadline:
                raise


def lossy(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher for sensor-like streams: drop rather than block when congested."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)


def reliable(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that blocks when congested (lockstep data, control, commands)."""
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def guard(name: str, handler: Callable[[A], Any], drops: DropCounter) -> Callable[[A], None]:
    """``handler`` as a Zenoh callback that cannot take its process down: an exception it
    raises is counted under ``name`` (``drops.handler_errors``), logged at a rate limit, and
    the process goes on with the next message."""

    def call(arg: A) -> None:
        try:
            handler(arg)
        except Exception as exc:  # any handler bug or bad input: counted, never fatal
            drops.add_error(name, exc)

    call.__name__ = f"guarded_{name}"
    return call
