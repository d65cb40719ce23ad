"""Hostile content on every key of a running lockstep world: nobody dies, the run completes.

An outside Zenoh session sends, on every key of the world, well-formed messages whose
content breaks their schema (generated from the schemas: ``tests/fuzzing.py``), messages of
other types, undecodable bytes, and messages that pass the schema but not the receivers'
windows (huge sequence numbers, stamps from the future, a clock episodes ahead); inject and
reset queries with bad payloads. Every process must run to the normal end, the run folder be
complete, and each drop be counted by reason.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import pytest
import yaml

from tests.fuzzing import mutants, valid_samples
from tests.integration.conftest import Inbox, Procs, group_alive
from usar_swarm.base import keys
from usar_swarm.base.codec import DecodeError, decode, decode_strict, encode
from usar_swarm.base.messages import Clock, Control, WorldStats
from usar_swarm.base.run_files import check_run_folder
from usar_swarm.base.transport import ZenohOptions, free_port, open_session

pytestmark = pytest.mark.integration

WORLD = "fuzz"
ROBOTS = ("r1", "r2")
DURATION_S = 12.0
GARBAGE = [b"", b"\x00", b"\xff" * 7, b"\x81\xa2_t\xa4scan", b"\x92\x01\x02", b"not msgpack"]
SCHEMA_REASONS = {"dtype", "shape", "size", "nonfinite", "range", "value", "malformed"}


def rejected(msg: object) -> bool:
    try:
        decode_strict(encode(msg), type(msg))
    except DecodeError:
        return True
    return False


def bad_messages(name: str) -> list[bytes]:
    """The locally rejected mutants of message type ``name``, encoded."""
    sample = valid_samples()[name]
    return [encode(m) for _, m in mutants(sample) if rejected(m)]


def write_config(tmp: Path, port: int) -> Path:
    cfg = {
        "run": {
            "name": "fuzz",
            "seed": 3,
            "mode": "lockstep",
            "duration_s": DURATION_S,
            "world_name": WORLD,
        },
        "world": {"size_m": [10, 10], "obstacles": {"density": 0.03}},
        "robots": {"count": len(ROBOTS), "start": "middle", "spacing_m": 1.5},
        "sensors": {"lidar": {"horizontal_resolution": 450}},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]},
    }
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_hostile_messages_on_every_key_kill_nobody(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run_dir = tmp_path / "run"
    config = write_config(tmp_path, port)
    world = procs.start(
        "world", ["-m", "world_server", "--config", str(config), "--run-dir", str(run_dir)]
    )
    session = open_session(ZenohOptions(mode="peer", connect=[endpoint]))
    clocks = Inbox(session, keys.clock(WORLD), Clock)
    stats = Inbox(session, keys.metrics(WORLD), WorldStats)
    subs = [clocks, stats]
    assert stats.wait(world), procs.log("world")
    agents = {
        name: procs.start(
            name,
            ["-m", "robot_agent", "--world", WORLD, "--robot", name, "--connect", endpoint]
            + ["--run-dir", str(run_dir)],
        )
        for name in ROBOTS
    }

    # What goes on which key: the key's own type broken field by field, every other type,
    # undecodable bytes
    samples = valid_samples()
    everything = {name: encode(m) for name, m in samples.items()}
    robot_topics = {
        "scan": "scan",
        "odom": "odom",
        "imu": "imu",
        "camera/stereo": "image",
        "cmd_vel": "cmd_vel",
        "teleop": "cmd_vel",
        "status": "status",
        "obs": "policy_obs",
        "goal": "policy_goal",
        "pose": "pose",
        "map": "local_map",
        "comm_stats": "comm_stats",
    }
    carried: list[tuple[str, str]] = [
        (keys.robot(WORLD, robot, topic), kind)
        for robot in ROBOTS
        for topic, kind in robot_topics.items()
    ]
    carried += [
        (keys.clock(WORLD), "clock"),
        (keys.comm_links(WORLD), "link_table"),
        (keys.ctl(WORLD, "stop"), "ctl"),
        (keys.ctl(WORLD, "pause"), "ctl"),
        (keys.truth(WORLD, "poses"), "truth_poses"),
        (keys.metrics(WORLD), "world_stats"),
    ]
    carried += [
        (keys.radio(WORLD, src, f"{kind}/{dst}"), "radio_packet")
        for src, dst in (("r2", "r1"), ("r1", "r2"))
        for kind in ("beacon", "map")
    ]
    # Every key also gets a valid message of every type it does not carry (dropped as
    # 'type') and garbage; never a valid one of its own type, which would be accepted
    plan = [
        (key, bad_messages(kind) + [everything[k] for k in everything if k != kind] + GARBAGE)
        for key, kind in carried
    ]
    sent = 0
    replies: list[Control | None] = []
    try:
        # Wait until the clock runs, then fuzz while the agents work
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and world.poll() is None:
            got = clocks.snapshot()
            if got and got[-1].running and got[-1].tick >= 5:
                break
            time.sleep(0.05)
        got = clocks.snapshot()
        assert got and got[-1].tick >= 5, procs.log("world")
        pubs = {key: session.declare_publisher(key) for key, _ in plan}
        for key, msgs in plan:
            for data in msgs:
                pubs[key].put(data)
                sent += 1
                if sent % 50 == 0:
                    time.sleep(0.01)  # bounded rate: the run must go on meanwhile
        # Content the schemas allow but the receivers' windows do not
        scan = samples["scan"]
        now = clocks.snapshot()[-1]
        # Within the seq window (1000) beyond any real scan by now, but from the future
        seq = now.scan_seq.get("r1", 0) + 500
        window_cases = [
            (keys.robot(WORLD, "r1", "scan"), dataclasses.replace(scan, seq=10**9)),
            (keys.robot(WORLD, "r1", "scan"), dataclasses.replace(scan, seq=seq, stamp=1e6)),
            (keys.robot(WORLD, "r1", "odom"), dataclasses.replace(samples["odom"], seq=10**9)),
            (keys.comm_links(WORLD), dataclasses.replace(samples["link_table"], seq=10**7)),
            (
                keys.robot(WORLD, "r1", "cmd_vel"),
                dataclasses.replace(samples["cmd_vel"], tick=10**9),
            ),
            (
                keys.clock(WORLD),
                dataclasses.replace(samples["clock"], episode=5, stamp=now.stamp, tick=now.tick),
            ),
            (
                keys.robot(WORLD, "r9", "status"),
                dataclasses.replace(samples["status"], robot="r9"),
            ),
        ]
        for key, msg in window_cases:
            session.put(key, encode(msg))
            sent += 1
        # Queries: inject with a NaN duration, resets and injects that are not ctl messages
        nan_inject = Control(command="inject", args={"kind": "blackout", "duration_s": math.nan})
        for key, payload in (
            (keys.ctl(WORLD, "inject"), encode(nan_inject)),
            (keys.ctl(WORLD, "inject"), b"\xc1"),
            (keys.ctl(WORLD, "reset"), encode(samples["scan"])),
            (keys.ctl(WORLD, "reset"), encode(Control(command="reset", args={"seed": math.inf}))),
        ):
            for reply in session.get(key, payload=payload, timeout=10.0):
                replies.append(
                    decode(reply.ok.payload.to_bytes(), Control) if reply.ok is not None else None
                )
        for pub in pubs.values():
            pub.undeclare()
        # Every process runs to the normal end
        codes = procs.wait_all(timeout_s=150)
    finally:
        for s in subs:
            s.close()
        session.close()

    logs = {name: procs.log(name)[-3000:] for name in ("world", *ROBOTS)}
    assert codes == {"world": 0, "r1": 0, "r2": 0}, logs
    assert sent > 1000
    # The inject and malformed queries were answered as rejected (the NaN one never queued)
    commands = [r.command for r in replies if r is not None]
    assert commands.count("inject_rejected") == 2, commands
    assert commands.count("reset_rejected") == 2, commands

    # The run is complete: the world's files, every agent's map, all against the schema
    text = (run_dir / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"bare {c} in summary"))
    assert summary["sim_time_s"] == pytest.approx(DURATION_S)
    assert summary["stop_reason"] == "duration reached"
    assert check_run_folder(run_dir) == [], check_run_folder(run_dir)

    # Drops counted by reason, world side ...
    world_drops = summary["dropped_messages"]
    assert SCHEMA_REASONS - {"size"} <= set(world_drops), world_drops
    assert {"type", "seq_window", "unknown_robot"} <= set(world_drops), world_drops
    assert summary["handler_errors"] == {}
    by_key = summary["dropped_by_key"]
    assert by_key[keys.robot(WORLD, "r1", "status")]["value"] > 0, by_key
    assert by_key[keys.robot(WORLD, "r1", "cmd_vel")]["seq_window"] == 1, by_key
    assert summary["comm"]["dropped_messages"]["nonfinite"] >= 1, summary["comm"]
    # ... and on each agent, in its final status
    for name in ROBOTS:
        detail = summary["robots"][name]["agent"]
        assert SCHEMA_REASONS - {"size"} <= set(detail["dropped"]), (name, detail["dropped"])
        assert {"type", "seq_window", "episode_window"} <= set(detail["dropped"]), name
        assert detail["handler_errors"] == {}, (name, detail["handler_errors"])
        assert keys.comm_links(WORLD) in detail["dropped_by_key"], name
    r1 = summary["robots"]["r1"]["agent"]
    assert r1["dropped"]["stamp_window"] >= 1, r1["dropped"]
    assert r1["dropped_by_key"][keys.robot(WORLD, "r1", "imu")]["shape"] > 0
    for proc in [world, *agents.values()]:
        assert not group_alive(proc.pid)
