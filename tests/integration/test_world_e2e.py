"""A world server and three robot agents as real processes over real Zenoh."""

from __future__ import annotations

import json
import math
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO, Inbox, Procs, group_alive
from usar_swarm.base import keys
from usar_swarm.base.codec import encode
from usar_swarm.base.messages import CmdVel, Scan, TruthPoses, WorldStats
from usar_swarm.base.transport import ZenohOptions, free_port, open_session

pytestmark = pytest.mark.integration

WORLD = "itest"


def write_config(
    tmp: Path,
    *,
    mode: str,
    duration: float,
    port: int,
    density: float = 0.05,
    poses: list | None = None,
) -> Path:
    cfg = {
        "run": {
            "name": "itest",
            "seed": 5,
            "mode": mode,
            "duration_s": duration,
            "world_name": WORLD,
            "out_dir": str(tmp / "runs"),
        },
        "world": {"size_m": [14, 12], "obstacles": {"density": density}},
        "robots": {"count": 3, "start": "middle", "spacing_m": 1.5}
        if poses is None
        else {"count": 3, "start": "explicit", "poses": poses},
        "sensors": {"lidar": {"horizontal_resolution": 900}},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "security": "off"},
    }
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_world_and_three_agents(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    # No obstacles: r1 drives straight ahead for the whole run.
    lane = [[-5.5, -3.0, 0.0], [-5.5, 3.0, 0.0], [3.0, 3.0, 0.0]]  # r1 has y = -3 to itself
    config = write_config(
        tmp_path, mode="lockstep", duration=12.0, port=port, density=0.0, poses=lane
    )
    run_dir = tmp_path / "run"
    world = procs.start(
        "world", ["-m", "world_server", "--config", str(config), "--run-dir", str(run_dir)]
    )
    session = open_session(ZenohOptions(mode="peer", connect=[endpoint]))
    scan_box = Inbox(session, keys.robot_any(WORLD, "scan"), Scan)
    truth_box = Inbox(session, keys.truth(WORLD, "poses"), TruthPoses)
    stats_box = Inbox(session, keys.metrics(WORLD), WorldStats)
    subs = [scan_box, truth_box, stats_box]
    teleop = session.declare_publisher(keys.robot(WORLD, "r1", "teleop"))
    # The world starts its clock once every agent has joined: listen before they start, and
    # start them only once the world's "waiting" stats reach us (the route is in place).
    first = stats_box.wait(world)
    assert first and first[0].state == "waiting", procs.log("world")
    agents = [
        procs.start(
            name,
            ["-m", "robot_agent", "--world", WORLD, "--robot", name, "--connect", endpoint]
            + ["--behaviour", "teleop"],  # only r1 is driven; r2 and r3 stand aside
        )
        for name in ("r1", "r2", "r3")
    ]

    try:
        # Drive r1 straight at 0.5 m/s through its teleop behaviour while the world runs.
        deadline = time.monotonic() + 240
        while world.poll() is None and time.monotonic() < deadline:
            teleop.put(encode(CmdVel(robot="r1", stamp=0.0, tick=0, v=0.5, w=0.0)))
            time.sleep(0.02)
        codes = procs.wait_all(timeout_s=30)
    finally:
        for s in subs:
            s.close()
        session.close()
    scans: dict[str, list[tuple[float, int, tuple[int, ...]]]] = {"r1": [], "r2": [], "r3": []}
    for msg in scan_box.snapshot():
        scans[msg.robot].append((msg.stamp, msg.seq, msg.ranges.shape))
    truth, stats = truth_box.snapshot(), stats_box.snapshot()

    assert codes["world"] == 0, procs.log("world")
    assert all(codes[n] == 0 for n in ("r1", "r2", "r3")), {n: procs.log(n) for n in codes}

    # Every robot's scans arrive at 10 Hz of sim time, complete and in order.
    for name, got in scans.items():
        stamps = np.array([s[0] for s in got])
        assert got[0][1] == 1 and len(got) == 120, (name, got[0], len(got))
        assert np.allclose(np.diff(stamps), 0.1, atol=1e-6), name
        assert [s[1] for s in got] == list(range(got[0][1], got[0][1] + len(got)))
        assert {s[2] for s in got} == {(16, 900)}

    # r1 moved along its heading as commanded: about 0.5 m/s once up to speed.
    idx = truth[0].names.index("r1")
    t = np.array([m.stamp for m in truth])
    xy = np.array([m.poses[idx][:2] for m in truth])
    yaw0 = truth[0].poses[idx][3]
    late = t > 2.0
    speed = np.hypot(*(xy[late][-1] - xy[late][0])) / (t[late][-1] - t[late][0])
    heading = math.atan2(*(xy[late][-1] - xy[late][0])[::-1])
    assert 0.4 < speed < 0.55, speed
    assert abs((heading - yaw0 + math.pi) % (2 * math.pi) - math.pi) < 0.15

    # The run folder holds what the launcher promises.
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["sim_time_s"] == pytest.approx(12.0)
    assert summary["robots"]["r1"]["distance_m"] > 4.0
    assert summary["robots"]["r1"]["collisions"] == 0
    assert set(summary["robots"]) == {"r1", "r2", "r3"}
    assert (run_dir / "world.png").stat().st_size > 10_000
    assert any(s.state == "running" for s in stats)

    # Nothing is left behind.
    for proc in [world, *agents]:
        assert not group_alive(proc.pid)


def test_lockstep_runs_are_identical(tmp_path: Path) -> None:
    """Two lockstep runs with the same seed, through the CLI, give identical trajectories."""
    import subprocess
    import sys

    runs = []
    for i in range(2):
        out = tmp_path / f"out{i}"
        cfg = write_config(tmp_path, mode="lockstep", duration=6.0, port=0)
        text = cfg.read_text().replace(f"out_dir: {tmp_path / 'runs'}", f"out_dir: {out}")
        cfg.write_text(text)
        res = subprocess.run(
            [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(cfg), "--seed", "11"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
            start_new_session=True,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        runs.append(Path(res.stdout.strip().splitlines()[-1]))
    a = np.load(runs[0] / "trajectories.npz")
    b = np.load(runs[1] / "trajectories.npz")
    # The last write compresses (the flushes during the run do not)
    for name in ("trajectories.npz", "commands.npz"):
        with zipfile.ZipFile(runs[0] / name) as z:
            assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
    assert sorted(a.files) == sorted(b.files) == ["r1", "r2", "r3"]
    for name in a.files:
        assert a[name].shape == b[name].shape and a[name].shape[0] > 50
        np.testing.assert_array_equal(a[name], b[name])
        assert np.hypot(*(a[name][-1, 1:3] - a[name][0, 1:3])) > 0.5  # they did move
