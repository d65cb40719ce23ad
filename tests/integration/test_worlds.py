"""``usar-swarm run CONFIG --worlds 2``: two worlds side by side on one Zenoh network.

Both worlds have robots of the same names (r1, r2), so a message that crossed from one world
into the other would be invisible in its fields; it shows in the counts instead. The test
listens to everything (``usar/**``) on the launcher's router and checks that every key lies
under ``usar/w0/`` or ``usar/w1/``, that each message's robot fields agree with its key, that
each world's scan and tick sequences are gapless and free of duplicates, and that what each
agent received (scans, radio packets) never exceeds what its own world sent.
"""

from __future__ import annotations

import json
import socket
import time
from collections import Counter, defaultdict
from pathlib import Path

import pytest
import yaml

from tests.integration.conftest import Procs, group_alive
from usar_swarm.base.codec import decode
from usar_swarm.base.messages import Clock, CmdVel, LocalMap, RadioPacket, Scan, Status
from usar_swarm.base.transport import ZenohOptions, free_port, open_session

pytestmark = pytest.mark.integration

WORLDS = ("w0", "w1")
NAMES = ("r1", "r2")
ROBOT_TYPES = {"scan": Scan, "cmd_vel": CmdVel, "status": Status, "map": LocalMap}


def write_config(tmp: Path, port: int) -> Path:
    cfg = {
        "run": {
            "name": "worlds",
            "seed": 5,
            "mode": "lockstep",
            "duration_s": 5.0,
            "out_dir": str(tmp / "runs"),
        },
        "world": {"size_m": [10, 10], "obstacles": {"density": 0.04}},
        "robots": {"count": 2, "start": "bottom_left"},
        "sensors": {"lidar": {"horizontal_resolution": 450}},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "security": "off"},
    }
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def wait_port(port: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on port {port}")


def test_two_worlds_never_cross(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    config = write_config(tmp_path, port)
    cli = procs.start("cli", ["-m", "usar_swarm.apps.cli", "run", str(config), "--worlds", "2"])
    wait_port(port)
    session = open_session(ZenohOptions(mode="peer", connect=[f"tcp/127.0.0.1:{port}"]))
    seen: list[tuple[str, bytes]] = []
    sub = session.declare_subscriber(
        "usar/**", lambda s: seen.append((str(s.key_expr), s.payload.to_bytes()))
    )
    try:
        deadline = time.monotonic() + 400
        while cli.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        code = cli.poll()
    finally:
        sub.undeclare()
        session.close()
    assert code == 0, procs.log("cli")[-3000:]
    assert not group_alive(cli.pid)
    run_dir = Path(procs.log("cli").strip().splitlines()[-1])

    # Every key is one of the two worlds'; every message agrees with its key
    samples = list(seen)
    assert len(samples) > 500
    per_world: Counter[str] = Counter()
    scan_seqs: dict[tuple[str, str], list[int]] = defaultdict(list)
    ticks: dict[str, list[int]] = defaultdict(list)
    packets: dict[tuple[str, str, str], list[int]] = defaultdict(list)
    for key, payload in samples:
        parts = key.split("/")
        assert parts[0] == "usar" and parts[1] in WORLDS, key
        world = parts[1]
        per_world[world] += 1
        if parts[2] == "robot" and parts[4] in ROBOT_TYPES and len(parts) == 5:
            msg = decode(payload, ROBOT_TYPES[parts[4]])
            assert msg is not None and msg.robot == parts[3] and msg.robot in NAMES, key
            if parts[4] == "scan":
                scan_seqs[(world, msg.robot)].append(msg.seq)
        elif parts[2] == "radio":
            pkt = decode(payload, RadioPacket)
            assert pkt is not None and (pkt.src, pkt.dst) == (parts[3], parts[5]), key
            packets[(world, pkt.src, pkt.dst)].append(pkt.seq)
        elif parts[2] == "clock":
            clock = decode(payload, Clock)
            assert clock is not None, key
            if clock.tick > 0 and clock.running:
                ticks[world].append(clock.tick)
    assert set(per_world) == set(WORLDS), per_world
    # One stream per world: no duplicates, no interleaving of another world's numbering
    for (world, name), seqs in scan_seqs.items():
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), (world, name)
    for world, t in ticks.items():
        assert t == list(range(t[0], t[0] + len(t))), world
    for route, seqs in packets.items():
        assert len(seqs) == len(set(seqs)), route
    assert {w for w, _ in scan_seqs} == set(WORLDS)
    assert {w for w, _, _ in packets} == set(WORLDS), "the robots exchanged no packets"

    # What each agent received is no more than its own world sent
    seeds = set()
    for world in WORLDS:
        summary = json.loads((run_dir / world / "summary.json").read_text())
        assert summary["world"] == world and summary["agents_joined"]
        assert summary["sim_time_s"] == pytest.approx(5.0)
        seeds.add(summary["world_seed"])
        comm = summary["comm"]["robots"]
        for name in NAMES:
            robot = summary["robots"][name]
            assert 0 < robot["agent"]["scans"] <= robot["scans"], (world, name)
            peer = next(n for n in NAMES if n != name)
            received = comm[name]["radio"]["rx"]["received_packets"]
            assert 0 < received <= comm[peer]["radio"]["tx"]["sent_packets"], (world, name)
        config = yaml.safe_load((run_dir / world / "config.yaml").read_text())
        assert config["run"]["world_name"] == world
    assert seeds == {5, 6}
