"""Valid wire messages of every type, and bad-content variants generated from their fields.

:func:`valid_samples` holds one well-formed message per registered type; :func:`mutants`
replaces one field at a time by values that break a schema (wrong shapes and dtypes, NaN and
infinities, out-of-range and huge numbers, oversized strings and containers), each still a
well-formed msgpack message of the right type. The unit tests check every mutant is dropped
with a reason; the fuzz test sends them to a running world.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

import robot_agent.exchange.payloads  # noqa: F401  (registers map_delta, peer_beacon)
from robot_agent.exchange.payloads import MapDelta, PeerBeacon
from usar_swarm.base.codec import _REGISTRY
from usar_swarm.base.messages import (
    Clock,
    CmdVel,
    CommStats,
    Control,
    Depth,
    FrameReport,
    Image,
    Imu,
    KnownVictims,
    LinkTableMsg,
    LocalMap,
    Odom,
    PolicyGoal,
    PolicyObs,
    PoseEstimate,
    RadioPacket,
    Scan,
    StartPose,
    Status,
    ThermalDetections,
    TruthPoses,
    WorldStats,
    pack_layer,
)

SCHEMA_REASONS = {"malformed", "dtype", "shape", "size", "nonfinite", "range", "value"}
HUGE = 2**62


def valid_samples(robot: str = "r1", peer: str = "r2") -> dict[str, Any]:
    """One valid message per wire type, for ``robot`` (and a peer)."""
    z = np.zeros
    samples = [
        Clock(
            stamp=1.0,
            tick=10,
            control_dt=0.1,
            mode="lockstep",
            running=True,
            scan_seq={robot: 10},
            odom_seq={robot: 50},
            imu_seq={robot: 100},
            radio_seq={robot: {peer: 3}},
            links_seq=10,
            depth_seq={robot: 2},
        ),
        Scan(
            robot=robot,
            stamp=1.0,
            seq=10,
            ranges=np.full((16, 32), 2.0, np.float32),
            elevation=np.linspace(-0.26, 0.26, 16, dtype=np.float32),
            azimuth=np.linspace(0, 6.2, 32, dtype=np.float32),
            col_time=np.linspace(0, 0.09, 32, dtype=np.float32),
            mount=[0.1, 0.0, 0.3, 0.0, 0.0, 0.0],
            max_range=100.0,
        ),
        Odom(robot=robot, stamp=1.0, seq=50, x=0.1, y=0.0, yaw=0.0, v=0.2, w=0.0),
        Imu(robot=robot, stamp=1.0, seq=100, gyro=z(3), accel=np.array([0.0, 0.0, 9.81])),
        Image(
            robot=robot,
            stamp=1.0,
            seq=1,
            left=z((4, 6, 3), np.uint8),
            right=z((4, 6, 3), np.uint8),
            depth=z((4, 6), np.float32),
            hfov_deg=110.0,
            baseline_m=0.12,
        ),
        Depth(
            robot=robot,
            stamp=1.0,
            seq=2,
            depth=np.full((4, 6), 2.5, np.float32),
            fx=2.1,
            fy=2.9,
            cx=3.0,
            cy=2.0,
            mount=[0.25, 0.0, 0.13, 0.0, 0.0, 0.0],
            min_range=0.3,
            max_range=20.0,
        ),
        CmdVel(robot=robot, stamp=1.0, tick=10, v=0.5, w=0.1, radio_sent={peer: 3}),
        Status(
            robot=robot,
            stamp=1.0,
            state="running",
            detail={"ticks": 10, "explore": {"done": False, "goal": [1.0, 2.0]}},
        ),
        TruthPoses(stamp=1.0, names=[robot, peer], poses=z((2, 4))),
        Control(command="noop", args={"reason": "test"}),
        WorldStats(
            stamp=1.0,
            wall_s=1.0,
            rtf=1.0,
            state="running",
            alive=[robot],
            expected=[robot, peer],
            duration_s=60.0,
            coverage=0.5,
        ),
        StartPose(robot=robot, x=1.0, y=2.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.5),
        PoseEstimate(
            robot=robot, stamp=1.0, x=0.0, y=0.0, z=0.0, yaw=0.0, matrix=np.eye(4), status="icp"
        ),
        LocalMap(
            robot=robot,
            stamp=1.0,
            seq=1,
            origin=[-8.0, -8.0],
            resolution=0.1,
            shape=[4, 5],
            state=pack_layer(np.zeros((4, 5), np.int8)),
            traversable=pack_layer(np.zeros((4, 5), np.int8)),
        ),
        LinkTableMsg(
            stamp=1.0,
            seq=10,
            names=[robot, peer],
            up=np.array([[False, True], [True, False]]),
            cause=np.array([[0, 0], [0, 0]], np.int8),
            causes=["ok", "range", "occlusion", "loss", "injected"],
        ),
        RadioPacket(
            src=peer,
            dst=robot,
            kind="beacon",
            seq=1,
            sent=1.0,
            deliver_at=1.01,
            table_seq=10,
            size=74,
            body=b"0123456789",
        ),
        CommStats(
            robot=robot,
            stamp=1.0,
            final=False,
            radio={"tx": {"sent_packets": 3, "dropped_packets": {"range": 1}}, "in_flight": 0},
            exchange={"counts": {"beacons_sent": 3}},
        ),
        FrameReport(
            robot=robot,
            stamp=1.0,
            a=[robot],
            b=[peer],
            xyyaw=np.array([[1.0, 2.0, 0.5]]),
            confidence=np.array([0.8]),
            accepted_at=np.array([1.0]),
        ),
        PolicyObs(
            robot=robot,
            stamp=1.0,
            episode=0,
            decision=1,
            reason="start",
            pose=[0.0, 0.0, 0.0],
            cell_m=1.0,
            origin=[-8.0, -8.0],
            channels=z((4, 16, 16), np.uint8),
            teammate_detected=False,
            teammates=[{"robot": peer, "known": False, "pose": None}],
            explored_m2=1.0,
            candidates=z((4, 4), np.float32),
            n_candidates=2,
            reward={"new_m2": 1.0, "min_teammate_m": None},
            done=False,
        ),
        PolicyGoal(
            robot=robot, episode=0, decision=1, candidate=0, x=0.0, y=0.0, yaw=None, hold_s=0.0
        ),
        MapDelta(
            sender=peer,
            stamp=1.0,
            grid_id="g",
            sources=[peer],
            source_index=np.zeros(2, np.uint16),
            tiles=np.array([0, 1], np.int32),
            versions=np.array([1, 1], np.int64),
            data=[b"a", b"b"],
        ),
        PeerBeacon(
            robot=peer,
            stamp=1.0,
            pose=[0.0, 0.0, 0.0],
            goal=[1.0, 1.0],
            prev_goal=None,
            grid_id="g",
            have_sources=[peer],
            have=b"x",
        ),
        ThermalDetections(
            robot=robot,
            stamp=1.0,
            seq=1,
            xy=np.array([[2.0, 0.5]], np.float32),
            share=np.array([0.6], np.float32),
        ),
        KnownVictims(
            robot=robot,
            stamp=1.0,
            ids=[f"{peer}#1"],
            xy=np.array([[1.0, 2.0]]),
            first_seen=np.array([0.5]),
            versions=np.array([2], np.int64),
            hits=np.array([3], np.int64),
        ),
    ]
    out = {type(m)._wire_name: m for m in samples}  # type: ignore[attr-defined]
    assert set(out) == set(_REGISTRY), set(_REGISTRY) ^ set(out)
    return out


def _bad_values(value: Any) -> list[Any]:
    """Values of the field's own basic type that break its schema."""
    if isinstance(value, bool):
        return []
    if isinstance(value, float):
        return [math.nan, math.inf, -math.inf, -1e300, 1e300]
    if isinstance(value, int):
        return [-1, HUGE, 2**64 - 1, -(2**63)]
    if isinstance(value, str):
        return ["", "x" * 1000]
    if isinstance(value, bytes):
        return []
    if isinstance(value, np.ndarray):
        out: list[Any] = [
            np.zeros((*value.shape, 2), value.dtype),  # one rank too many
            np.zeros(tuple(n + 1 for n in value.shape), value.dtype),  # lengths off by one
            np.full(value.shape, "ab", dtype="<U2"),  # a string dtype
        ]
        if value.dtype.kind == "f":
            out += [np.full(value.shape, np.nan, value.dtype), np.full(value.shape, 1e30)]
        else:
            out += [np.full(value.shape, -5, np.int64), np.full(value.shape, HUGE, np.int64)]
        return out
    if isinstance(value, list):
        return [[], [math.nan] * max(len(value), 1), ["a"] * 5000]
    if isinstance(value, dict):
        deep: dict = {}
        node = deep
        for _ in range(20):
            node["d"] = {}
            node = node["d"]
        return [{"a": math.nan}, {"a": {"b": math.inf}}, deep, {"k": HUGE}, {"explore": [1, 2]}]
    return []


def mutants(msg: Any) -> Iterator[tuple[str, Any]]:
    """(field, message) pairs: ``msg`` with that one field replaced by a bad value."""
    for f in dataclasses.fields(msg):
        for bad in _bad_values(getattr(msg, f.name)):
            yield f.name, dataclasses.replace(msg, **{f.name: bad})
