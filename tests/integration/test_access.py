"""Access control on a running world, checked on the wire by a legitimate subscriber.

A world server (``zenoh.security: auth``, the default) and two agents started by hand with
the logins the world wrote to its run folder run in lockstep. A session logged in as
``control`` watches every robot's ``cmd_vel`` and the clock. Then:

- a session without credentials cannot open as a client, and as a peer (which opens without
  its router) its commands never arrive;
- r1's own session, logged in as r1, puts a marked ``cmd_vel`` as r2 and a marked clock: none
  arrives, while the same session's marked command on r1's own key does;
- ``control`` may inject (``usar-swarm inject`` with ``--credentials``) and reset; ``policy``
  may not inject (no answer);
- a world asked to listen on 0.0.0.0 with ``zenoh.security: off`` exits 2 naming the key.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
import zenoh

from tests.integration.conftest import REPO, Inbox, Procs
from usar_swarm.base import access, keys
from usar_swarm.base.codec import decode_strict, encode
from usar_swarm.base.credentials import Login, login_path, read_login
from usar_swarm.base.messages import Clock, CmdVel, Control, WorldStats
from usar_swarm.base.transport import ZenohOptions, free_port, open_session

pytestmark = pytest.mark.integration

WORLD = "acl"
ROBOTS = ("r1", "r2")
MARK_V = 0.123  # the speed that marks a command this test forged
MARK_TICK = 10**9  # the tick that marks a forged clock
# A clock that, taken, would end the run: every agent exits
STOP_CLOCK = Clock(
    stamp=1.0,
    tick=MARK_TICK,
    control_dt=0.1,
    mode="lockstep",
    running=False,
    scan_seq={},
    odom_seq={},
)


def write_config(tmp: Path, port: int, **zenoh_cfg: object) -> Path:
    cfg = {
        "run": {"name": "acl", "seed": 5, "mode": "lockstep", "duration_s": 300.0},
        "world": {"size_m": [8, 8], "obstacles": {"density": 0.0}},
        "robots": {"count": len(ROBOTS), "start": "middle", "spacing_m": 1.5},
        "sensors": {"lidar": {"horizontal_resolution": 360}},
        "agent": {"behaviour": "wander"},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], **zenoh_cfg},
    }
    cfg["run"]["world_name"] = WORLD
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def wait_for(what: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not what() and time.monotonic() < deadline:
        time.sleep(0.05)
    return what()


def marked(cmds: Inbox[CmdVel]) -> dict[str, int]:
    """Forged commands seen, per robot."""
    return dict(Counter(c.robot for c in cmds.snapshot() if c.v == MARK_V))


def forged_cmd(robot: str, n: int) -> bytes:
    return encode(CmdVel(robot=robot, stamp=0.0, tick=n, v=MARK_V, w=0.0))


def cli(*args: str, timeout_s: float = 180.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        start_new_session=True,
    )


def test_only_logged_in_identities_reach_the_world(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run_dir = tmp_path / "run"
    cred_dir = run_dir / "credentials"
    config = write_config(tmp_path, port)
    world = procs.start(
        "world", ["-m", "world_server", "--config", str(config), "--run-dir", str(run_dir)]
    )
    control = open_session(
        ZenohOptions(
            connect=[endpoint], login=read_login_when_written(cred_dir, access.CONTROL, world)
        )
    )
    # The wire as a legitimate session sees it: every robot's commands, the clock, the stats
    cmds = Inbox(control, keys.robot_any(WORLD, "cmd_vel"), CmdVel)
    clocks = Inbox(control, keys.clock(WORLD), Clock)
    stats = Inbox(control, keys.metrics(WORLD), WorldStats)
    assert stats.wait(world, 120), procs.log("world")
    # The agents, started by hand, take their logins from the run folder
    for name in ROBOTS:
        cred = login_path(cred_dir, access.robot_user(WORLD, name))
        procs.start(
            name,
            ["-m", "robot_agent", "--world", WORLD, "--robot", name, "--connect", endpoint]
            + ["--credentials", str(cred), "--run-dir", str(run_dir)],
        )
    opened: list[zenoh.Session] = []
    try:
        # The world runs once both agents joined through the router's access control
        assert wait_for(lambda: len(clocks.snapshot()) >= 20, 240), {
            n: procs.log(n) for n in ("world", *ROBOTS)
        }

        # No login: a client cannot open at all; a peer opens alone and reaches nobody
        with pytest.raises(zenoh.ZError):
            open_session(ZenohOptions(mode="client", connect=[endpoint], connect_timeout_s=3.0))
        stranger = open_session(ZenohOptions(mode="peer", connect=[endpoint]))
        opened.append(stranger)
        # A wrong password is no better than none
        wrong = access.robot_user(WORLD, "r1")
        with pytest.raises(zenoh.ZError):
            open_session(
                ZenohOptions(
                    connect=[endpoint],
                    login=Login(user=wrong, password="guess"),
                    connect_timeout_s=3.0,
                )
            )

        # r1's login, used to speak for r2 and for the world
        r1 = open_session(
            ZenohOptions(
                connect=[endpoint],
                login=read_login(login_path(cred_dir, access.robot_user(WORLD, "r1"))),
            )
        )
        opened.append(r1)
        for n in range(50):
            stranger.put(keys.robot(WORLD, "r1", "cmd_vel"), forged_cmd("r1", n))
            r1.put(keys.robot(WORLD, "r2", "cmd_vel"), forged_cmd("r2", n))
            r1.put(
                keys.clock(WORLD),
                encode(STOP_CLOCK),
            )
            time.sleep(0.01)
        # ... while its puts on its own key arrive (the wire above would see forgeries)
        for n in range(50):
            r1.put(keys.robot(WORLD, "r1", "cmd_vel"), forged_cmd("r1", n))
        assert wait_for(lambda: marked(cmds).get("r1", 0) >= 50, 30), marked(cmds)
        ticks_then = len(clocks.snapshot())
        assert wait_for(lambda: len(clocks.snapshot()) >= ticks_then + 10, 120)  # ticks passed
        assert marked(cmds) == {"r1": 50}
        assert [c for c in clocks.snapshot() if c.tick == MARK_TICK] == []

        # control may inject (the CLI, logged in from the file) and reset; policy may not
        done = cli(
            "inject",
            "blackout",
            "--duration",
            "1",
            "--world",
            WORLD,
            "--connect",
            endpoint,
            "--credentials",
            str(login_path(cred_dir, access.CONTROL)),
        )
        assert done.returncode == 0, done.stdout + done.stderr
        policy = open_session(
            ZenohOptions(connect=[endpoint], login=read_login(login_path(cred_dir, access.POLICY)))
        )
        opened.append(policy)
        ask = encode(Control(command="inject", args={"kind": "blackout", "duration_s": 1.0}))
        answers = list(policy.get(keys.ctl(WORLD, "inject"), payload=ask, timeout=3.0))
        assert [a for a in answers if a.ok is not None] == []
        replies = [
            decode_strict(r.ok.payload.to_bytes(), Control)
            for r in control.get(
                keys.ctl(WORLD, "reset"),
                payload=encode(Control(command="reset", args={"seed": None})),
                timeout=180.0,
            )
            if r.ok is not None
        ]
        assert [r.command for r in replies] == ["reset_done"], replies
        assert world.poll() is None and all(p.poll() is None for _, p in procs.procs)
    finally:
        for inbox in (cmds, clocks, stats):
            inbox.close()
        for session in opened:
            session.close()
        control.close()


def read_login_when_written(cred_dir: Path, user: str, world: subprocess.Popen):
    """The login the world writes to its run folder as it starts."""
    deadline = time.monotonic() + 120
    path = login_path(cred_dir, user)
    while not (cred_dir / "users.txt").exists():
        assert world.poll() is None and time.monotonic() < deadline, "world wrote no logins"
        time.sleep(0.05)
    return read_login(path)


def test_listening_beyond_loopback_without_auth_exits_2(tmp_path: Path) -> None:
    config = write_config(tmp_path, 0, security="off")
    world = subprocess.run(
        [sys.executable, "-m", "world_server", "--config", str(config)]
        + ["--run-dir", str(tmp_path / "run"), "--listen", "tcp/0.0.0.0:0"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert world.returncode == 2
    assert "zenoh.listen tcp/0.0.0.0:0 is reachable beyond this host" in world.stderr
    assert not (tmp_path / "run").exists()
