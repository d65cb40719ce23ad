"""The radio node's receive-side checks over a real Zenoh session, and the world's ray tests
for line of sight with real PyBullet."""

from __future__ import annotations

import time

import numpy as np
import pybullet as p
import pytest

from robot_agent.radio_node import RadioNode, TableHistory
from usar_swarm.base import keys
from usar_swarm.base.codec import encode
from usar_swarm.base.comm import CAUSES, LinkTable
from usar_swarm.base.comm.links import OCCLUSION, OK, RANGE
from usar_swarm.base.config.models import CommConfig
from usar_swarm.base.messages import LinkTableMsg, RadioPacket
from usar_swarm.base.transport import ZenohOptions, open_session
from world_server.comm_service import count_obstacles, event_from_args

WORLD = "unit_radio"


def table(stamp: float, cause_12: int, names=("r1", "r2")) -> LinkTable:
    cause = np.full((2, 2), OK, dtype=np.int8)
    cause[0, 1] = cause[1, 0] = cause_12
    return LinkTable(names=names, cause=cause, stamp=stamp)


def table_msg(tab: LinkTable, seq: int) -> bytes:
    return encode(
        LinkTableMsg(
            stamp=tab.stamp,
            seq=seq,
            names=list(tab.names),
            up=tab.up,
            cause=tab.cause,
            causes=list(CAUSES),
        )
    )


# --------------------------------------------------------------------------- table history


def test_table_history_answers_the_table_that_held():
    hist = TableHistory()
    assert hist.at(1.0) is None
    for seq, t in enumerate((0.1, 0.2, 0.3), start=1):
        assert hist.add(table(t, OK if seq != 2 else RANGE), seq)
    assert not hist.add(table(0.4, OK), 2)  # a repeated sequence number is refused
    assert hist.at(0.05) is None
    assert hist.at(0.2).cause_of("r1", "r2") == "range"
    assert hist.at(0.2999999).stamp == 0.3  # sums of physics steps land a hair short
    assert hist.at(0.25).stamp == 0.2 and hist.at(9.0).stamp == 0.3


# --------------------------------------------------------------------------- receiving


@pytest.fixture
def session():
    s = open_session(ZenohOptions(mode="peer", listen=["tcp/127.0.0.1:0"]))
    try:
        yield s
    finally:
        s.close()


def wait_for(cond, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)


def test_receiver_drops_packets_over_down_links(session, tmp_path):
    comm = CommConfig()
    r1 = RadioNode(
        session=session, world=WORLD, name="r1", comm=comm, log_path=tmp_path / "r1.jsonl"
    )
    r2 = RadioNode(session=session, world=WORLD, name="r2", comm=comm)
    links = session.declare_publisher(keys.comm_links(WORLD))
    try:
        # The link is up at 0.0 and goes down (occlusion) at 0.005, while r2's packet flies
        links.put(table_msg(table(0.0, OK), 1))
        wait_for(lambda: (r1.poll(0.0), r2.poll(0.0)) and r2.table is not None)
        assert r2.send("r1", "map", b"x" * 1000, now=0.0)
        links.put(table_msg(table(0.005, OCCLUSION), 2))
        # A forged packet, sent after the link went down, claims the older table
        forged = RadioPacket(
            src="r2",
            dst="r1",
            kind="map",
            seq=99,
            sent=0.006,
            deliver_at=0.0061,
            table_seq=1,
            size=100,
            body=b"y",
        )
        session.put(keys.radio(WORLD, "r2", "map/r1"), encode(forged))
        # And one whose key names another sender than its payload
        session.put(keys.radio(WORLD, "r3", "map/r1"), encode(forged))
        wait_for(lambda: r1._inbox.qsize() >= 4)
        assert r1.poll(0.1) == []
        rx = r1.stats()["rx"]
        assert rx["received_packets"] == 2 and rx["delivered_packets"] == 0
        assert rx["dropped_packets"]["occlusion"] == 2
        assert r1.stats()["dropped_messages"] == {"misaddressed": 1}
        # The sender's side counted its packet as sent; r1's log says why it never arrived
        assert r2.stats()["tx"]["delivered_packets"] == 1
        log = (tmp_path / "r1.jsonl").read_text()
        assert log.count('"ev": "drop"') == 2 and '"side": "rx"' in log
        # Back up: a packet sent now goes through, after its latency
        links.put(table_msg(table(0.2, OK), 3))
        wait_for(lambda: r2.poll(0.2) or r2.table.stamp == 0.2)
        assert r2.send("r1", "beacon", b"hello", now=0.2)
        wait_for(lambda: r1._inbox.qsize() >= 2)
        assert r1.poll(0.2) == []  # not yet: latency
        got = r1.poll(0.3)
        assert [(g.src, g.kind, g.body) for g in got] == [("r2", "beacon", b"hello")]
    finally:
        r1.close()
        r2.close()


def test_a_packet_lost_in_transport_costs_one_timeout_not_every_tick(session):
    """Lockstep: r2 says (through the clock) it sent r1 two packets, one never comes. r1 waits
    for it once, counts it lost, and the next tick, with nothing else missing, does not wait."""
    comm = CommConfig()
    r1 = RadioNode(session=session, world=WORLD, name="r1", comm=comm)
    links = session.declare_publisher(keys.comm_links(WORLD))
    try:
        links.put(table_msg(table(0.0, OK), 1))
        wait_for(lambda: r1.poll(0.0) == [] and r1.table is not None)
        pkt = RadioPacket(
            src="r2",
            dst="r1",
            kind="map",
            seq=1,
            sent=0.0,
            deliver_at=0.01,
            table_seq=1,
            size=100,
            body=b"x",
        )
        session.put(keys.radio(WORLD, "r2", "map/r1"), encode(pkt))
        assert not r1.await_sent({"r2": 2}, 1, now=0.1, timeout_s=1.0)  # the second is lost
        assert r1.arrived_from["r2"] == 2 and r1.stats()["lost_in_transport"] == 1
        # Nothing new is missing: True (it would time out and say False were it still waiting)
        assert r1.await_sent({"r2": 2}, 1, now=0.2, timeout_s=5.0)
    finally:
        r1.close()


# --------------------------------------------------------------------------- ray tests


def test_count_obstacles_counts_distinct_blocking_bodies():
    cid = p.connect(p.DIRECT)
    try:
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 1, 1], physicsClientId=cid)
        wall_a = p.createMultiBody(0, box, basePosition=[0, 0, 1], physicsClientId=cid)
        wall_b = p.createMultiBody(0, box, basePosition=[2, 0, 1], physicsClientId=cid)
        # One body of two parts: crossing both parts is still one obstacle
        twin = p.createCollisionShapeArray(
            [p.GEOM_BOX, p.GEOM_BOX],
            halfExtents=[[0.1, 1, 1], [0.1, 1, 1]],
            collisionFramePositions=[[0, 0, 0], [0.5, 0, 0]],
            physicsClientId=cid,
        )
        twin_body = p.createMultiBody(0, twin, basePosition=[0, 5, 1], physicsClientId=cid)
        robot = p.createMultiBody(0, box, basePosition=[0, 10, 1], physicsClientId=cid)
        world = {wall_a, wall_b, twin_body}
        starts = np.array([[-1, 0, 0.5], [-1, 0, 0.5], [-1, 5, 0.5], [-1, 10, 0.5], [-1, 3, 0.5]])
        ends = np.array([[3, 0, 0.5], [1, 0, 0.5], [1, 5, 0.5], [1, 10, 0.5], [3, 3, 0.5]])
        counts = count_obstacles(cid, starts, ends, blocking=lambda b: b in world)
        assert counts.tolist() == [2, 1, 1, 0, 0]
        assert robot not in world
    finally:
        p.disconnect(cid)


# --------------------------------------------------------------------------- inject requests


def test_inject_requests_become_events():
    ev = event_from_args({"kind": "blackout", "duration_s": 3.0}, now=4.5)
    assert (ev.t_start_s, ev.t_end_s) == (4.5, 7.5)
    ev = event_from_args({"kind": "partition", "groups": [["r1"], ["r2"]], "until_s": 9.0}, now=2.0)
    assert (ev.t_start_s, ev.t_end_s, ev.groups) == (2.0, 9.0, [["r1"], ["r2"]])
    ev = event_from_args({"kind": "radio_down", "robots": ["r2"], "t_start_s": 0.0}, now=5.0)
    assert (ev.t_start_s, ev.t_end_s) == (0.0, None)
    with pytest.raises(ValueError, match="give duration_s or until_s, not both"):
        event_from_args({"kind": "blackout", "duration_s": 1.0, "until_s": 2.0}, now=0.0)


def test_team_totals_add_up_with_the_packets_in_flight(session):
    """sent = delivered + dropped + in flight, where in flight is what had left a sender but
    was neither handed on nor refused: one packet still in transport (the receiver's counters
    were taken before it was published), one held for its delivery time."""
    from world_server.comm_service import radio_totals

    comm = CommConfig(latency_s=0.5)
    r1 = RadioNode(session=session, world=WORLD, name="r1", comm=comm)
    r2 = RadioNode(session=session, world=WORLD, name="r2", comm=comm)
    links = session.declare_publisher(keys.comm_links(WORLD))
    try:
        links.put(table_msg(table(0.0, OK), 1))
        wait_for(lambda: (r1.poll(0.0), r2.poll(0.0)) and r1.table and r2.table is not None)
        assert r1.send("r2", "map", b"a" * 100, now=0.0)  # delivered at 0.5
        assert r1.send("r2", "map", b"b" * 100, now=0.6)  # held: due at 1.1
        links.put(table_msg(table(0.7, RANGE), 2))
        wait_for(lambda: (r1.poll(0.7), r1.table.stamp == 0.7)[1])
        assert not r1.send("r2", "map", b"c" * 100, now=0.7)  # dropped by the sender
        wait_for(lambda: r2._inbox.qsize() >= 3)
        got = r2.poll(0.8)
        assert [g.body[:1] for g in got] == [b"a"]
        r2_stats = r2.stats()
        links.put(table_msg(table(0.9, OK), 3))
        wait_for(lambda: (r1.poll(0.9), r1.table.stamp == 0.9)[1])
        assert r1.send("r2", "beacon", b"d" * 10, now=0.9)  # after r2's counters: in transport
        totals = radio_totals({"r1": r1.stats(), "r2": r2_stats})
        for unit in ("packets", "bytes"):
            assert totals[f"sent_{unit}"] == (
                totals[f"delivered_{unit}"]
                + sum(totals[f"dropped_{unit}"].values())
                + totals[f"in_flight_{unit}"]
            )
        assert totals["sent_packets"] == 4 and totals["delivered_packets"] == 1
        assert totals["dropped_packets"]["range"] == 1
        assert (totals["held_packets"], totals["in_transport_packets"]) == (1, 1)
        assert totals["in_flight_packets"] == 2
        assert totals["held_bytes"] == 100 + 64 and totals["in_transport_bytes"] == 10 + 64
    finally:
        r1.close()
        r2.close()


def test_a_rejoining_radio_takes_the_clocks_counts_as_its_past(session):
    r2 = RadioNode(session=session, world=WORLD, name="r2", comm=CommConfig())
    try:
        # r1 had sent 7 packets to r2's previous process, which had sent 4 to r1; 120 link
        # tables went out before this process subscribed
        r2.rejoin({"r2": {"r1": 7}, "r1": {"r2": 4, "r3": 1}}, 120)
        assert r2.arrived_from["r1"] == 7 and r2.sent_to["r1"] == 4
        # The lockstep wait for what the clock says is satisfied by that past, at once
        assert r2.await_sent({"r1": 7}, 120, now=0.0, timeout_s=0.0)
        assert r2.history.latest_seq == 120
        assert not r2.history.add(table(1.0, OK), 120)  # the past is not taken again
        assert r2.history.add(table(1.1, OK), 121)
    finally:
        r2.close()


def test_victims_travel_over_the_radio_once_per_victim(session):
    """Two exchange nodes on real radios: r2's report reaches r1 while the link is up, again
    every period (idempotent: still one victim), and nothing crosses a down link."""
    from robot_agent.comm_node import ExchangeNode
    from robot_agent.exchange import GridSpec
    from robot_agent.victims import VictimBook

    comm = CommConfig()
    grid = GridSpec.for_world((10.0, 10.0), resolution_m=0.1)
    books = {n: VictimBook(n, confirm_hits=2) for n in ("r1", "r2")}
    radios = {n: RadioNode(session=session, world=WORLD, name=n, comm=comm) for n in books}
    nodes = {
        n: ExchangeNode(
            radio=radios[n], robot=n, team=["r1", "r2"], grid=grid, local_map=lambda: None,
            pose=lambda: (0.0, 0.0, 0.0), victims=books[n],
        )
        for n in books
    }  # fmt: skip
    links = session.declare_publisher(keys.comm_links(WORLD))
    try:
        books["r2"].add_detection(2.0, 1.0, 0.5)
        books["r2"].add_detection(2.1, 1.0, 0.6)
        assert list(books["r2"].reports) == ["r2#1"]
        links.put(table_msg(table(0.0, OK), 1))
        wait_for(lambda: all(r.poll(0.0) or r.table is not None for r in radios.values()))
        for t in (1.0, 2.0):  # two exchange periods: the same report twice
            for n in nodes.values():
                n.step(t)
            wait_for(lambda t=t: radios["r1"]._inbox.qsize() >= 1)
            time.sleep(0.1)
            nodes["r1"].merge_arrivals(t + 0.5)
        assert nodes["r1"].counts["victims_received"] == 2
        assert nodes["r1"].counts["victim_reports_merged"] == 1
        assert [v.reports for v in books["r1"].victims()] == [("r2#1",)]
        # The link goes down: a newer version of the report does not arrive
        links.put(table_msg(table(2.9, RANGE), 2))
        wait_for(lambda: radios["r2"].poll(2.9) or radios["r2"].table.stamp == 2.9)
        books["r2"].add_detection(2.2, 1.0, 2.95)
        nodes["r2"].step(3.0)
        time.sleep(0.2)
        nodes["r1"].merge_arrivals(3.5)
        assert books["r1"].reports["r2#1"].version == 1 and books["r2"].reports["r2#1"].version == 2
    finally:
        for r in radios.values():
            r.close()


def test_a_teammate_counts_for_the_behaviours_once_its_frame_is_aligned(session):
    """Two agents' radio sides (real CommNodes) without a shared frame: r2's beacon reaches r1,
    but r1's behaviours see r2 only once r1 accepted a transform to r2's frame, and then in
    r1's frame; r3, aligned through r2's report but never heard, is aligned and not heard."""
    import math

    from robot_agent.behaviours.team import CommTeamView
    from robot_agent.comm_node import CommNode
    from usar_swarm.base import se2
    from usar_swarm.base.config import Config

    cfg = Config.model_validate({"robots": {"count": 3, "shared_frame": False}})
    pose = {"r1": (0.0, 0.0, 0.0), "r2": (1.0, 0.0, 0.0)}  # each in its own frame
    nodes = {
        n: CommNode(cfg, session=session, world=WORLD, name=n, local_map=lambda: None,
                    pose=lambda n=n: pose[n])
        for n in pose
    }  # fmt: skip
    view = CommTeamView(nodes["r1"])
    links = session.declare_publisher(keys.comm_links(WORLD))
    try:
        names = ("r1", "r2", "r3")
        links.put(table_msg(LinkTable(names, np.full((3, 3), OK, np.int8), 0.0), 1))
        wait_for(
            lambda: all(c.radio.poll(0.0) or c.radio.table is not None for c in nodes.values())
        )
        nodes["r2"].step(1.0)
        wait_for(lambda: nodes["r1"].radio._inbox.qsize() >= 1)
        time.sleep(0.1)
        nodes["r1"].exchange.merge_arrivals(1.5)
        # Heard, but in a frame r1 does not know: as with no contact
        assert nodes["r1"].exchange.counts["beacons_received"] == 1
        assert dict(view.teammates()) == {} and not view.aligned("r2")
        # r1 accepts T_r1_r2; r2 reports T_r2_r3
        t12 = se2.se2(2.0, 1.0, math.pi / 2)
        aligner = nodes["r1"].exchange.aligner
        assert aligner is not None
        aligner.add("r1", "r2", t12, 0.9, 2.0)
        aligner.take_reported("r2", [("r2", "r3", se2.se2(0.0, 3.0, 0.0), 0.8)], 2.0)
        mates = view.teammates()
        assert list(mates) == ["r2"]
        np.testing.assert_allclose(mates["r2"].pose, (2.0, 2.0, math.pi / 2), atol=1e-9)
        assert view.aligned("r2") and view.aligned("r3")
    finally:
        for c in nodes.values():
            c.close()
