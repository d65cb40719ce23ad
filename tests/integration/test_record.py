"""Recording, replay, ROS 2 export and the viewer's file, end to end over real Zenoh.

One short lockstep run (training profile, two robots in a 12 m world, stereo camera with
depth, a radio blackout) is recorded with ``usar-swarm run --record``; every test reads that
recording or republishes it with ``usar-swarm replay`` as a real process.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO, Procs
from usar_swarm.apps.record.check import check_records
from usar_swarm.apps.record.mcapfile import read_metadata, read_records
from usar_swarm.base.transport import ZenohOptions, free_port, open_session

pytestmark = pytest.mark.integration

ROBOTS = ("r1", "r2")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run folder of one recorded run."""
    tmp = tmp_path_factory.mktemp("record")
    cfg = {
        "run": {"name": "rec", "seed": 2, "mode": "lockstep", "duration_s": 6.0},
        "world": {"size_m": [12, 12], "obstacles": {"density": 0.05}},
        "robots": {"count": len(ROBOTS)},
        "sensors": {
            "camera": {"enabled": True, "rate_hz": 2.0, "width": 64, "height": 36, "depth": True}
        },
        "scenario": {"events": [{"kind": "blackout", "t_start_s": 2.0, "t_end_s": 3.0}]},
    }
    path = tmp / "rec.yaml"
    path.write_text(yaml.safe_dump(cfg))
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(path), "--profile"]
    argv += ["training", "--out", str(tmp / "runs"), "--record"]
    proc = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = Path(proc.stdout.strip().splitlines()[-1])
    assert (run_dir / "record.mcap").is_file(), proc.stderr[-3000:]
    return run_dir


def test_the_recording_holds_every_message_its_senders_counted(recorded: Path) -> None:
    check = check_records(read_records(recorded / "record.mcap"))
    bad = [s for s in check.streams if not s.ok]
    assert not bad, bad
    streams = {s.stream.split("/")[1] for s in check.streams}
    assert {"clock", "scan", "odom", "link_table", "local_map", "radio"} <= streams
    for kind in ("clock", "scan", "odom", "cmd_vel", "image", "pose", "local_map"):
        assert check.by_type.get(kind, 0) > 0, kind
    assert check.by_type.get("radio_packet", 0) > 0
    # The world's own counters agree: every scan it published is in the file
    summary = json.loads((recorded / "summary.json").read_text())
    for robot in ROBOTS:
        scans = [s for s in check.streams if s.stream == f"ep0/scan/{robot}"][0]
        assert scans.recorded == summary["robots"][robot]["scans"]
    meta = read_metadata(recorded / "record.mcap")
    assert meta["usar_swarm"]["world"] == "w0"
    assert "lockstep" in meta["usar_swarm"]["config"]
    assert int(meta["usar_swarm.stats"]["written"]) == check.messages


def _start(procs: Procs, name: str, *args: str) -> subprocess.Popen:
    return procs.start(name, ["-m", "usar_swarm.apps.cli", *args])


def test_a_replay_gives_the_same_message_sequence(recorded: Path, procs: Procs) -> None:
    want = [
        (r.key, hashlib.sha256(r.data).hexdigest()) for r in read_records(recorded / "record.mcap")
    ]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(ZenohOptions(mode="router", listen=[endpoint]))
    got: list[tuple[str, str]] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append(
                (str(sample.key_expr), hashlib.sha256(sample.payload.to_bytes()).hexdigest())
            )

    sub = session.declare_subscriber("usar/w0/**", on_sample)
    try:
        proc = _start(
            procs,
            "replay",
            "replay",
            str(recorded / "record.mcap"),
            "--connect",
            endpoint,
            "--rate",
            "0",
        )
        assert proc.wait(timeout=120) == 0, procs.log("replay")
        deadline = time.monotonic() + 30
        while len(got) < len(want) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # nothing more may come
    finally:
        sub.undeclare()
        session.close()
    assert f"published={len(want)}" in procs.log("replay")
    assert len(got) == len(want)
    assert [k for k, _ in got] == [k for k, _ in want]
    assert got == want


def test_the_ros2_export_reads_back_with_rosbags(recorded: Path, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    from robot_agent.mapping.export import load_map_server

    out = tmp_path / "ros2.mcap"
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "export", "ros2"]
    proc = subprocess.run(
        [*argv, str(recorded / "record.mcap"), str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    sent = Counter()
    for rec in read_records(recorded / "record.mcap"):
        if rec.type in ("scan", "odom", "local_map", "image", "pose"):
            robot = rec.key.split("/")[3]
            sent[(robot, rec.type)] += 1
        elif rec.type == "truth_poses":
            for robot in ROBOTS:
                sent[(robot, "truth_poses")] += 1
    types: dict[str, str] = {}
    counts: Counter[str] = Counter()
    frames: Counter[tuple[str, str]] = Counter()
    last_map: dict[str, object] = {}
    with AnyReader([out]) as reader:
        for conn in reader.connections:
            types[conn.topic] = conn.msgtype
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            if conn.msgtype == "tf2_msgs/msg/TFMessage":
                for tf in msg.transforms:
                    frames[(tf.header.frame_id, tf.child_frame_id)] += 1
            else:
                frames[(conn.topic, msg.header.frame_id)] += 1
            if conn.msgtype == "nav_msgs/msg/OccupancyGrid":
                last_map[conn.topic] = msg
    for r in ROBOTS:
        assert types[f"/{r}/scan"] == "sensor_msgs/msg/PointCloud2"
        assert types[f"/{r}/odom"] == "nav_msgs/msg/Odometry"
        assert types[f"/{r}/map"] == "nav_msgs/msg/OccupancyGrid"
        assert types[f"/{r}/pose"] == "geometry_msgs/msg/PoseStamped"
        assert types[f"/{r}/truth_pose"] == "geometry_msgs/msg/PoseStamped"
        assert types[f"/{r}/camera/left/image_raw"] == "sensor_msgs/msg/Image"
        assert types[f"/{r}/camera/depth/image_raw"] == "sensor_msgs/msg/Image"
        assert counts[f"/{r}/scan"] == sent[(r, "scan")] > 0
        assert counts[f"/{r}/odom"] == sent[(r, "odom")] > 0
        assert counts[f"/{r}/map"] == sent[(r, "local_map")] > 0
        assert counts[f"/{r}/pose"] == sent[(r, "pose")] > 0
        assert counts[f"/{r}/truth_pose"] == sent[(r, "truth_poses")] > 0
        assert counts[f"/{r}/camera/left/image_raw"] == sent[(r, "image")] > 0
        # REP-105: map -> odom -> base_link -> sensors
        assert frames[(f"/{r}/scan", f"{r}/lidar")] == sent[(r, "scan")]
        assert frames[(f"/{r}/map", "map")] == sent[(r, "local_map")]
        assert frames[(f"/{r}/pose", "map")] == sent[(r, "pose")]
        assert frames[(f"/{r}/camera/left/image_raw", f"{r}/camera_left_optical")] > 0
        assert frames[(f"{r}/odom", f"{r}/base_link")] == sent[(r, "odom")]
        assert frames[("map", f"{r}/odom")] == sent[(r, "pose")]
        for child in ("lidar", "camera_left", "camera_right"):
            assert frames[(f"{r}/base_link", f"{r}/{child}")] == 1
        assert frames[(f"{r}/camera_left", f"{r}/camera_left_optical")] == 1
        # The last map is the map file the agent saved
        grid = last_map[f"/{r}/map"]
        saved = load_map_server(recorded / "maps" / f"{r}.yaml")
        assert (grid.info.width, grid.info.height) == (saved.width, saved.height)
        assert grid.info.resolution == pytest.approx(saved.resolution)
        assert grid.info.origin.position.x == pytest.approx(saved.origin[0])
        assert grid.info.origin.position.y == pytest.approx(saved.origin[1])
        np.testing.assert_array_equal(np.asarray(grid.data, dtype=np.int8), saved.data)
    assert types["/tf"] == types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert counts["/tf_static"] == 1


VIEW_ENTITIES = {
    "world/boxes",
    "world/frontiers",
    "links",
    "events",
    "maps/team",
    "stats/coverage",
    "stats/rtf",
    *(f"maps/{r}" for r in ROBOTS),
    *(
        f"robots/{r}/{what}"
        for r in ROBOTS
        for what in ("truth", "truth_trail", "estimate", "estimate_trail", "scan", "depth", "goal")
    ),
    *(f"stats/bytes/{a}-{b}" for a in ROBOTS for b in ROBOTS if a != b),
}


def test_view_save_writes_the_listed_entities(recorded: Path, procs: Procs, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rrd = tmp_path / "view.rrd"
    replay = _start(
        procs,
        "replay",
        "replay",
        str(recorded / "record.mcap"),
        "--listen",
        endpoint,
        "--rate",
        "4",
        "--wait",
        "60",
    )
    time.sleep(1.0)  # the router listens
    view = _start(
        procs, "view", "view", "--connect", endpoint, "--save", str(rrd), "--duration", "120"
    )
    assert view.wait(timeout=180) == 0, procs.log("view")
    assert replay.wait(timeout=60) == 0, procs.log("replay")
    rows: Counter[str] = Counter()
    for chunk in RrdReader(rrd).stream():
        rows[chunk.entity_path.lstrip("/")] += chunk.num_rows
    missing = VIEW_ENTITIES - set(rows)
    assert not missing, (missing, procs.log("view"))
    # What the viewer did not draw it dropped and counted (it never holds the senders up)
    line = [x for x in procs.log("view").splitlines() if x.startswith("dropped_by_type=")][-1]
    dropped = json.loads(line.partition("=")[2])
    records = list(read_records(recorded / "record.mcap"))
    maps = sum(1 for x in records if x.type == "local_map")
    scans = sum(1 for x in records if x.type == "scan")
    assert sum(rows[f"maps/{r}"] for r in ROBOTS) + dropped.get("local_map", 0) == maps
    # A scan is drawn from its robot's pose: none before the robot's first pose or truth
    drawn = sum(rows[f"robots/{r}/scan"] for r in ROBOTS)
    assert scans - 2 * len(ROBOTS) <= drawn + dropped.get("scan", 0) <= scans


@pytest.mark.slow
def test_the_recorder_keeps_up_with_six_robots(tmp_path: Path) -> None:
    """The bench's full6 case (full profile, 6 robots, 40 m world, fast mode) recorded:
    nothing the senders counted is missing."""
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "run", "configs/world_40x40.yaml"]
    argv += ["--profile", "full", "--robots", "6", "--mode", "fast", "--duration", "20"]
    argv += ["--out", str(tmp_path), "--record"]
    proc = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = Path(proc.stdout.strip().splitlines()[-1])
    check = check_records(read_records(run_dir / "record.mcap"))
    assert check.ok, [s for s in check.streams if not s.ok]
    assert check.sent > 10_000
    assert {s.stream.split("/")[1] for s in check.streams} >= {"scan", "odom", "imu", "radio"}
