"""The communication model end to end: a world server and robot agents as real processes,
peer packets over real Zenoh, link tables from PyBullet ray tests, injected comm loss.

Every check reads what the processes wrote (delivery logs, event log, summary.json, ground
truth trajectories) or published (link tables, comm stats); nothing is computed in here.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO, Procs, group_alive
from usar_swarm.base import keys
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config.models import CommConfig
from usar_swarm.base.eventlog import read_events
from usar_swarm.base.messages import Clock, CmdVel, CommStats, LinkTableMsg, TruthPoses
from usar_swarm.base.transport import ZenohOptions, free_port, open_session
from world_server.world.spec import Obstacle, Part, WorldSpec

pytestmark = pytest.mark.integration

EPS = 1e-6


# --------------------------------------------------------------------------- harness


def base_config(
    tmp: Path,
    *,
    name: str,
    port: int,
    duration: float,
    poses: list,
    size=(14.0, 8.0),
    **sections: Any,
) -> dict:
    cfg: dict[str, Any] = {
        "run": {
            "name": name,
            "seed": 3,
            "mode": "lockstep",
            "duration_s": duration,
            "world_name": name,
            "out_dir": str(tmp / "runs"),
        },
        "world": {"size_m": list(size), "obstacles": {"density": 0.0}},
        "robots": {"count": len(poses), "start": "explicit", "poses": poses},
        "sensors": {"lidar": {"horizontal_resolution": 450}},
        "agent": {"behaviour": "teleop"},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "security": "off"},
    }
    for key, value in sections.items():
        cfg.setdefault(key, {}).update(value)
    return cfg


class Run:
    """One world and its agents, started in their own process groups."""

    def __init__(self, procs: Procs, tmp: Path, cfg: dict) -> None:
        self.procs = procs
        self.cfg = cfg
        self.world = cfg["run"]["world_name"]
        self.endpoint = cfg["zenoh"]["listen"][0]
        self.run_dir = tmp / "run"
        self.names = [f"r{i + 1}" for i in range(cfg["robots"]["count"])]
        path = tmp / "config.yaml"
        path.write_text(yaml.safe_dump(cfg))
        self.server = procs.start(
            "world", ["-m", "world_server", "--config", str(path), "--run-dir", str(self.run_dir)]
        )
        self.agents = [
            procs.start(
                n,
                [
                    "-m",
                    "robot_agent",
                    "--world",
                    self.world,
                    "--robot",
                    n,
                    "--connect",
                    self.endpoint,
                    "--run-dir",
                    str(self.run_dir),
                ],
            )
            for n in self.names
        ]
        self.session = open_session(ZenohOptions(mode="peer", connect=[self.endpoint]))
        self.lock = threading.Lock()
        self.sim_t = 0.0
        self.tables: list[LinkTableMsg] = []
        self.truth: TruthPoses | None = None
        self.stats: list[CommStats] = []
        self._subs = [
            self.session.declare_subscriber(keys.clock(self.world), self._on_clock),
            self.session.declare_subscriber(keys.comm_links(self.world), self._on_table),
            self.session.declare_subscriber(keys.truth(self.world, "poses"), self._on_truth),
            self.session.declare_subscriber(
                keys.robot_any(self.world, "comm_stats"), self._on_stats
            ),
        ]
        self.teleop = {
            n: self.session.declare_publisher(keys.robot(self.world, n, "teleop"))
            for n in self.names
        }

    def _on_clock(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), Clock)
        if msg is not None:
            self.sim_t = msg.stamp

    def _on_truth(self, sample) -> None:
        self.truth = decode(sample.payload.to_bytes(), TruthPoses) or self.truth

    def gap(self, a: str, b: str) -> float:
        """Ground-truth distance between two robots now (inf before the first truth)."""
        truth = self.truth
        if truth is None:
            return math.inf
        pa, pb = (truth.poses[truth.names.index(n)] for n in (a, b))
        return float(math.hypot(pa[0] - pb[0], pa[1] - pb[1]))

    def _on_table(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), LinkTableMsg)
        if msg is not None:
            with self.lock:
                self.tables.append(msg)

    def _on_stats(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), CommStats)
        if msg is not None:
            with self.lock:
                self.stats.append(msg)

    def drive(self, commands=None, *, on_time=None, timeout_s: float = 300.0) -> None:
        """Until the world exits: teleop ``commands(t) -> {robot: (v, w)}``, ``on_time(t)``."""
        deadline = time.monotonic() + timeout_s
        while self.server.poll() is None and time.monotonic() < deadline:
            t = self.sim_t
            for name, (v, w) in (commands(t) if commands else {}).items():
                self.teleop[name].put(encode(CmdVel(robot=name, stamp=t, tick=0, v=v, w=w)))
            if on_time is not None:
                on_time(t)
            time.sleep(0.02)

    def finish(self) -> dict:
        codes = self.procs.wait_all(timeout_s=60)
        for s in self._subs:
            s.undeclare()
        self.session.close()
        assert codes["world"] == 0, self.procs.log("world")
        assert all(codes[n] == 0 for n in self.names), {n: self.procs.log(n) for n in codes}
        for proc in [self.server, *self.agents]:
            assert not group_alive(proc.pid)
        return json.loads((self.run_dir / "summary.json").read_text())

    def radio_log(self, name: str) -> list[dict]:
        path = self.run_dir / "radio" / f"{name}.jsonl"
        return [json.loads(line) for line in path.read_text().splitlines() if line]

    def deliveries(self) -> list[dict]:
        return [r for n in self.names for r in self.radio_log(n) if r["ev"] == "deliver"]

    def events(self) -> list[dict]:
        return read_events(self.run_dir / "events.jsonl")


def truth_distance(run_dir: Path, a: str, b: str):
    """Ground-truth distance between two robots as a function of sim time (10 Hz samples)."""
    traj = np.load(run_dir / "trajectories.npz")
    ta, tb = traj[a], traj[b]
    n = min(len(ta), len(tb))
    t = ta[:n, 0]
    d = np.hypot(ta[:n, 1] - tb[:n, 1], ta[:n, 2] - tb[:n, 2])
    return lambda s: float(d[min(np.searchsorted(t, s - EPS), n - 1)])


def cross(rec: dict, group_a: set[str], group_b: set[str]) -> bool:
    return (rec["src"] in group_a and rec["dst"] in group_b) or (
        rec["src"] in group_b and rec["dst"] in group_a
    )


# --------------------------------------------------------------------------- (a) range


def test_out_of_range_then_converge(procs: Procs, tmp_path: Path) -> None:
    """12 m apart nothing is delivered; driven to 3.5 m apart, the team maps become identical."""
    port = free_port()
    cfg = base_config(
        tmp_path,
        name="comm_a",
        port=port,
        duration=22.0,
        size=(18.0, 8.0),
        poses=[[-6.0, 0.0, 0.0], [6.0, 0.0, math.pi]],
    )
    run = Run(procs, tmp_path, cfg)
    drive_from = 4.0
    arrived: list[float] = []

    def commands(t: float) -> dict:
        if not arrived and t >= drive_from and run.gap("r1", "r2") <= 3.5:
            arrived.append(t)
        v = 0.8 if drive_from <= t and not arrived else 0.0
        return {"r1": (v, 0.0), "r2": (v, 0.0)}

    run.drive(commands)
    summary = run.finish()
    distance = truth_distance(run.run_dir, "r1", "r2")
    range_m = CommConfig().range_m

    # The link came up once, while driving, within range
    ups = [e for e in run.events() if e["event"] == "link_up"]
    assert len(ups) == 1 and ups[0]["robots"] == ["r1", "r2"], ups
    t_up = ups[0]["t"]
    assert arrived and drive_from < t_up < arrived[0] + 1.0
    assert distance(t_up) <= range_m + 0.05 and distance(t_up - 0.5) > range_m

    # Nothing crossed while out of range; everything delivered was sent within range
    delivered = run.deliveries()
    assert delivered, "no packet at all was delivered once in range"
    assert all(r["sent"] >= t_up - EPS for r in delivered)
    assert max(distance(r["sent"]) for r in delivered) <= range_m + 0.05
    out_of_range = [
        r for n in run.names for r in run.radio_log(n) if r["ev"] == "drop" and r["t"] < t_up - EPS
    ]
    assert out_of_range and {r["cause"] for r in out_of_range} == {"range"}

    # Before the link, each team map is its own; after it, both hold the same team map
    with run.lock:
        stats = list(run.stats)
    by_stamp: dict[float, dict[str, CommStats]] = {}
    for s in stats:
        by_stamp.setdefault(round(s.stamp, 3), {})[s.robot] = s
    before = [s for s in stats if s.stamp < t_up]
    assert before and all(s.exchange["sources"] == [s.robot] for s in before)
    same = sorted(
        t
        for t, pair in by_stamp.items()
        if len(pair) == 2
        and t > t_up
        and pair["r1"].exchange["team_hash"] == pair["r2"].exchange["team_hash"]
        and pair["r1"].exchange["sources"] == ["r1", "r2"]
        and pair["r1"].exchange["known_cells"] > 1000
    )
    assert same, {
        t: {n: (s.exchange["team_hash"][:8], s.exchange["sources"]) for n, s in p.items()}
        for t, p in sorted(by_stamp.items())
    }
    known = by_stamp[same[0]]["r1"].exchange["known_cells"]
    print(
        f"link up at {t_up:.1f} s, identical team maps at {same[0]:.1f} s "
        f"({same[0] - t_up:.1f} s later), {known} known cells"
    )
    assert same[0] - t_up <= 5.0

    # summary.json: comm totals add up with the agents' own counters
    comm = summary["comm"]
    assert comm["agents_final"] == ["r1", "r2"]
    assert comm["totals"]["delivered_bytes"] == sum(r["bytes"] for r in delivered)
    assert comm["totals"]["dropped_packets"]["range"] == len(out_of_range)
    pair = comm["pairs"]["r1-r2"]
    assert pair["up_events"] == 1 and pair["down_events"] == 0
    assert pair["connected_s"] == pytest.approx(summary["sim_time_s"] - t_up, abs=0.11)


# --------------------------------------------------------------------------- (b) occlusion


def test_wall_blocks_every_packet(procs: Procs, tmp_path: Path) -> None:
    """A wall between robots 2 m apart: every packet across it dropped with cause occlusion."""
    spec = WorldSpec.empty((12.0, 8.0))
    spec.obstacles.append(Obstacle("wall", 0.0, 0.0, 0.0, (Part.box(0.1, 2.5, 0.75),)))
    world_file = spec.save(tmp_path / "wall_world.json")
    port = free_port()
    cfg = base_config(
        tmp_path,
        name="comm_b",
        port=port,
        duration=6.0,
        size=(12.0, 8.0),
        poses=[[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi], [-1.0, 1.5, 0.0]],
        world={"file": str(world_file)},
    )
    run = Run(procs, tmp_path, cfg)
    run.drive()
    summary = run.finish()
    assert truth_distance(run.run_dir, "r1", "r2")(3.0) == pytest.approx(2.0, abs=0.05)

    logs = {n: run.radio_log(n) for n in run.names}
    walled = ({"r1", "r3"}, {"r2"})
    across = [r for log in logs.values() for r in log if cross(r, *walled)]
    # Packets were tried across the wall; none was delivered, all dropped for occlusion
    assert [r for r in across if r["ev"] == "deliver"] == []
    assert [r for r in across if r["ev"] == "send"] == []
    drops = [r for r in across if r["ev"] == "drop"]
    assert len(drops) >= 4 * 5 and {r["cause"] for r in drops} == {"occlusion"}
    # On the same side of the wall the radio works
    same_side = [
        r
        for r in logs["r1"] + logs["r3"]
        if r["ev"] == "deliver" and {r["src"], r["dst"]} == {"r1", "r3"}
    ]
    assert len(same_side) >= 10
    # The world's accounting says the same
    pairs = summary["comm"]["pairs"]
    for pair in ("r1-r2", "r2-r3"):
        assert pairs[pair]["connected_s"] == 0.0 and pairs[pair]["up_events"] == 0
        assert set(pairs[pair]["down_s_by_cause"]) == {"occlusion"}
    assert pairs["r1-r3"]["down_events"] == 0 and pairs["r1-r3"]["connected_s"] > 5.0
    dropped = summary["comm"]["totals"]["dropped_packets"]
    assert dropped["occlusion"] == len(drops)
    assert sum(dropped.values()) == dropped["occlusion"]


# --------------------------------------------------------------------------- (c) partition


def test_partition_window(procs: Procs, tmp_path: Path) -> None:
    """A scenario partition stops delivery across groups exactly during its window."""
    scenario = tmp_path / "partition.yaml"
    scenario.write_text(
        yaml.safe_dump(
            {
                "events": [
                    {
                        "kind": "partition",
                        "t_start_s": 3.0,
                        "t_end_s": 6.0,
                        "groups": [["r1"], ["r2", "r3"]],
                    },
                ]
            }
        )
    )
    port = free_port()
    cfg = base_config(
        tmp_path,
        name="comm_c",
        port=port,
        duration=9.0,
        poses=[[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi], [0.0, 1.5, 0.0]],
        comm={"exchange_rate_hz": 5.0},
        scenario={"file": str(scenario)},
    )
    run = Run(procs, tmp_path, cfg)
    run.drive()
    run.finish()

    # The event log has the window, and the links it took down and brought back
    events = run.events()
    start = [e for e in events if e["event"] == "comm_event_start"]
    end = [e for e in events if e["event"] == "comm_event_end"]
    assert [(e["kind"], e["t"]) for e in start] == [("partition", 3.0)]
    assert [(e["kind"], e["t"]) for e in end] == [("partition", 6.0)]
    t0, t1 = start[0]["t"], end[0]["t"]
    downs = {(tuple(e["robots"]), e["t"], e["cause"]) for e in events if e["event"] == "link_down"}
    ups = {(tuple(e["robots"]), e["t"]) for e in events if e["event"] == "link_up"}
    assert downs == {(("r1", "r2"), t0, "injected"), (("r1", "r3"), t0, "injected")}
    assert {(("r1", "r2"), t1), (("r1", "r3"), t1)} <= ups

    def inside(t: float) -> bool:
        return t0 - EPS <= t < t1 - EPS

    groups = ({"r1"}, {"r2", "r3"})
    delivered = run.deliveries()
    crossing = [r for r in delivered if cross(r, *groups)]
    # No crossing packet was sent, or arrived, inside the window
    assert [r for r in crossing if inside(r["sent"]) or inside(r["deliver_at"])] == []
    # ... but crossing packets flowed right up to it and right after it
    assert any(t0 - 1.0 <= r["sent"] < t0 for r in crossing)
    assert any(t1 <= r["sent"] < t1 + 1.0 for r in crossing)
    # Inside a group the radio kept working during the window
    assert sum(1 for r in delivered if {r["src"], r["dst"]} == {"r2", "r3"} and inside(r["sent"]))
    # Crossing sends during the window were dropped with cause injected
    tried = [
        r for n in run.names for r in run.radio_log(n) if r["ev"] == "drop" and cross(r, *groups)
    ]
    assert tried and all(inside(r["t"]) and r["cause"] == "injected" for r in tried)


# --------------------------------------------------------------------------- (d) run time


def test_inject_at_run_time(procs: Procs, tmp_path: Path) -> None:
    """`usar-swarm inject` takes effect within one link-table period and ends on time."""
    port = free_port()
    cfg = base_config(
        tmp_path,
        name="comm_d",
        port=port,
        duration=20.0,
        poses=[[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi]],
    )
    run = Run(procs, tmp_path, cfg)
    cli = [
        sys.executable,
        "-m",
        "usar_swarm.apps.cli",
        "inject",
        "--world",
        run.world,
        "--connect",
        run.endpoint,
    ]
    results: dict[str, subprocess.CompletedProcess] = {}

    def on_time(t: float) -> None:
        if t >= 3.0 and "blackout" not in results:
            results["blackout"] = subprocess.run(
                [*cli, "blackout", "--duration", "3"],
                cwd=REPO,
                capture_output=True,
                text=True,
                timeout=60,
                start_new_session=True,
            )
            results["bad"] = subprocess.run(
                [*cli, "radio_down", "--robots", "r9", "--duration", "1"],
                cwd=REPO,
                capture_output=True,
                text=True,
                timeout=60,
                start_new_session=True,
            )

    run.drive(on_time=on_time)
    run.finish()

    ok, bad = results["blackout"], results["bad"]
    assert ok.returncode == 0, ok.stderr
    reply = json.loads(ok.stdout.strip().splitlines()[-1])
    assert bad.returncode == 1 and "unknown robot 'r9' (team: r1, r2)" in bad.stderr, bad.stderr

    # The event started at the first link table after the world received it
    events = run.events()
    injected = [e for e in events if e["event"] == "comm_event_injected"]
    assert len(injected) == 1 and injected[0]["kind"] == "blackout"
    t_start, received = injected[0]["t"], injected[0]["received_t"]
    assert received == reply["received_t"]
    period = 1.0 / 10.0
    assert 0.0 <= t_start - received <= period + EPS
    assert injected[0]["t_end_s"] == pytest.approx(t_start + 3.0)

    # The link tables the test heard: up before, all injected during, up after
    with run.lock:
        tables = sorted(run.tables, key=lambda m: m.seq)
    assert [m.seq for m in tables] == list(range(tables[0].seq, tables[0].seq + len(tables)))
    causes = [
        (m.stamp, {str(m.causes[c]) for c in np.asarray(m.cause)[~np.eye(2, dtype=bool)]})
        for m in tables
    ]
    during = [c for t, c in causes if t_start - EPS <= t < t_start + 3.0 - EPS]
    assert len(during) == 30 and all(c == {"injected"} for c in during)
    assert [c for t, c in causes if t < t_start - EPS][-1] == {"ok"}
    assert [c for t, c in causes if t >= t_start + 3.0 - EPS][0] == {"ok"}

    # And no packet got through meanwhile
    delivered = run.deliveries()
    assert not [r for r in delivered if t_start - EPS <= r["sent"] < t_start + 3.0 - EPS]
    assert any(r["sent"] >= t_start + 3.0 - EPS for r in delivered)


def test_a_partition_counts_every_packet_it_stopped(procs: Procs, tmp_path: Path) -> None:
    """r3 is out of everyone's range while {r1} is partitioned from the rest: packets r1<->r3
    are dropped with cause 'range' (physics first) yet the scenario stopped them too. The
    scenario's own count is every crossing packet dropped inside its window, and the team's
    totals add up with the packets in flight."""
    port = free_port()
    t0, t1 = 2.0, 6.0
    cfg = base_config(
        tmp_path,
        name="comm_own",
        port=port,
        duration=8.0,
        poses=[[-5.0, 0.0, 0.0], [-3.5, 0.0, 0.0], [5.5, 0.0, math.pi]],
        comm={"exchange_rate_hz": 5.0},
        scenario={
            "events": [{"kind": "partition", "t_start_s": t0, "t_end_s": t1, "groups": [["r1"]]}]
        },
    )
    run = Run(procs, tmp_path, cfg)
    run.drive()
    summary = run.finish()
    comm = summary["comm"]
    totals = comm["totals"]

    def inside(t: float) -> bool:
        return t0 - EPS <= t < t1 - EPS

    drops = [r for n in run.names for r in run.radio_log(n) if r["ev"] == "drop"]
    # A receiver drops a packet whose link was down when it was sent or when it arrives
    crossing = [
        r
        for r in drops
        if cross(r, {"r1"}, {"r2", "r3"}) and (inside(r["t"]) or inside(r.get("sent", r["t"])))
    ]
    flagged = [r for r in drops if r["scenario"]]
    assert crossing and sorted(map(json.dumps, flagged)) == sorted(map(json.dumps, crossing))
    assert totals["scenario_dropped_packets"] == len(crossing)
    assert totals["scenario_dropped_bytes"] == sum(r["bytes"] for r in crossing)
    # Cause by precedence: r1<->r3 stays 'range', so summing 'injected' alone under-reports
    assert {r["cause"] for r in crossing} == {"range", "injected"}
    assert totals["dropped_packets"]["injected"] < totals["scenario_dropped_packets"]
    # The pair out of range shows the partition's time too
    pairs = comm["pairs"]
    assert pairs["r1-r3"]["down_s_by_cause"] == {"range": pytest.approx(8.0, abs=0.15)}
    for pair in ("r1-r2", "r1-r3"):
        assert pairs[pair]["scenario_down_s"] == pytest.approx(t1 - t0, abs=0.15), pair
    assert pairs["r2-r3"]["scenario_down_s"] == 0.0
    # sent = delivered + dropped + in flight, in packets and bytes
    for unit in ("packets", "bytes"):
        assert (
            totals[f"sent_{unit}"]
            == totals[f"delivered_{unit}"]
            + sum(totals[f"dropped_{unit}"].values())
            + totals[f"in_flight_{unit}"]
        ), unit
