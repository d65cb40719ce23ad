"""Validation at the door: every message type's schema, the receivers' windows, guarded
callbacks. A valid message passes; each bad one is dropped and counted with its reason."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
import zenoh

from robot_agent.exchange import GridSpec, MapExchange
from robot_agent.exchange.payloads import MapDelta
from robot_agent.exchange.tiles import encode_tile
from robot_agent.gate import SensorGate, stamp_ahead_s
from robot_agent.radio_node import RadioNode
from tests.fuzzing import SCHEMA_REASONS, mutants, valid_samples
from usar_swarm.base import keys
from usar_swarm.base.codec import MAX_KEYS, OTHER_KEY, DropCounter, decode, encode
from usar_swarm.base.config.models import CommConfig
from usar_swarm.base.schema import SeqWindow
from usar_swarm.base.transport import ZenohOptions, guard, open_session
from world_server.comm_service import event_from_args

SAMPLES = valid_samples()


def dropped(msg: object) -> dict[str, int]:
    """What decoding ``msg`` counts: {} when it passes."""
    drops = DropCounter()
    out = decode(encode(msg), type(msg), drops)
    assert (out is None) == bool(drops.counts)
    return drops.as_dict()


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_a_valid_message_of_every_type_passes(name):
    assert dropped(SAMPLES[name]) == {}


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_every_mutant_passes_or_is_dropped_with_a_schema_reason(name):
    rejected = 0
    for field, msg in mutants(SAMPLES[name]):
        counts = dropped(msg)
        assert set(counts) <= SCHEMA_REASONS, (field, counts)
        rejected += bool(counts)
    assert rejected > 0  # every type has fields whose bad values are caught


def bad(name: str, **fields: object) -> dict[str, int]:
    return dropped(dataclasses.replace(SAMPLES[name], **fields))


CASES = [
    # The cases that used to kill a process
    ("status", {"detail": {"explore": [1, 2]}}, "value"),
    ("status", {"detail": {"explore": {"done": "yes"}}}, "value"),
    ("imu", {"accel": np.zeros(4)}, "shape"),
    ("scan", {"ranges": np.zeros((16, 31), np.float32)}, "shape"),
    ("scan", {"ranges": np.zeros(16 * 32, np.float32)}, "shape"),
    ("scan", {"ranges": np.full((16, 32), "ab")}, "dtype"),
    ("radio_packet", {"size": 2**64 - 1}, "range"),
    ("ctl", {"args": {"duration_s": math.nan}}, "nonfinite"),
    # Shapes, dtypes, sizes, ranges, finite numbers, elsewhere
    ("scan", {"ranges": np.full((16, 32), np.nan, np.float32)}, "nonfinite"),
    ("scan", {"ranges": np.full((16, 32), -1.0, np.float32)}, "range"),
    ("scan", {"mount": [0.0] * 5}, "shape"),
    ("scan", {"seq": -1}, "range"),
    ("scan", {"stamp": math.inf}, "nonfinite"),
    ("scan", {"robot": "r" * 100}, "size"),
    ("clock", {"mode": "warp"}, "value"),
    ("clock", {"scan_seq": {"r1": "ten"}}, "value"),
    ("clock", {"links_seq": 2**62}, "range"),
    ("odom", {"x": math.nan}, "nonfinite"),
    ("cmd_vel", {"v": math.inf}, "nonfinite"),
    ("cmd_vel", {"radio_sent": {"r2": -3}}, "range"),
    ("pose", {"matrix": np.eye(3)}, "shape"),
    ("local_map", {"shape": [2**20, 2**20]}, "range"),
    ("local_map", {"resolution": 0.0}, "range"),
    ("link_table", {"cause": np.full((2, 2), 9, np.int8)}, "range"),
    ("link_table", {"up": np.zeros((3, 3), bool)}, "shape"),
    ("link_table", {"names": ["r1", "r1"]}, "value"),
    ("radio_packet", {"deliver_at": 0.5}, "range"),
    ("comm_stats", {"radio": {"tx": {"sent_packets": "many"}}}, "value"),
    ("truth_poses", {"poses": np.zeros((3, 4))}, "shape"),
    ("policy_goal", {"hold_s": -1.0}, "range"),
    ("policy_obs", {"n_candidates": 9}, "range"),
    ("map_delta", {"versions": np.array([1, 0], np.int64)}, "range"),
    ("map_delta", {"source_index": np.array([0, 3], np.uint16)}, "range"),
    ("map_delta", {"tiles": np.array([0], np.int32)}, "shape"),
    ("peer_beacon", {"pose": [0.0, math.nan, 0.0]}, "nonfinite"),
    ("world_stats", {"coverage": 1.5}, "range"),
    ("image", {"right": np.zeros((4, 5, 3), np.uint8)}, "shape"),
]


@pytest.mark.parametrize(("name", "fields", "reason"), CASES, ids=[f"{c[0]}-{c[2]}" for c in CASES])
def test_each_bad_message_is_dropped_with_its_reason(name, fields, reason):
    assert bad(name, **fields) == {reason: 1}


def test_an_inject_that_ends_never_is_refused_before_it_is_queued():
    with pytest.raises(ValueError, match="finite"):
        event_from_args({"kind": "blackout", "duration_s": math.inf}, now=1.0)


def test_drops_are_counted_by_key_and_logged_at_a_rate_limit(capsys):
    drops = DropCounter(label="agent", log_every_s=60.0)
    data = encode(dataclasses.replace(SAMPLES["imu"], accel=np.zeros(4)))
    for _ in range(50):
        decode(data, type(SAMPLES["imu"]), drops, key="usar/w0/robot/r1/imu")
    assert drops.as_dict() == {"shape": 50}
    assert drops.by_key_dict() == {"usar/w0/robot/r1/imu": {"shape": 50}}
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "accel" in lines[0] and "usar/w0/robot/r1/imu" in lines[0]
    # Keys an attacker makes up cannot grow the counter without bound
    for k in range(MAX_KEYS + 10):
        drops.add("unknown_robot", key=f"usar/w0/robot/x{k}/status")
    assert len(drops.by_key) == MAX_KEYS + 1 and OTHER_KEY in drops.by_key


def test_seq_window_takes_only_numbers_near_the_last():
    window = SeqWindow(ahead=10)
    assert window.take(1) and window.take(5)
    assert not window.take(5)  # not newer
    assert not window.take(2**62)  # far ahead: never shadows the real ones
    assert window.take(15) and window.last == 15
    lenient = SeqWindow(ahead=10, behind=3, start=10)
    assert lenient.accepts(8) and not lenient.accepts(7)


def test_a_guarded_handler_counts_its_exception_and_goes_on():
    drops = DropCounter()
    seen = []

    def handler(x: int) -> None:
        seen.append(x)
        if x < 0:
            raise KeyError(x)

    call = guard("status", handler, drops)
    for x in (1, -1, 2, -2):
        call(x)
    assert seen == [1, -1, 2, -2] and drops.errors_dict() == {"status": 2}


def grid_and_exchange() -> tuple[GridSpec, MapExchange]:
    grid = GridSpec.for_world((6.4, 6.4), resolution_m=0.1)
    return grid, MapExchange(robot="r1", grid=grid)


def delta(grid: GridSpec, *, tile: int, version: int) -> MapDelta:
    data = encode_tile(np.ones((grid.tile_cells, grid.tile_cells), np.int8), level=1)
    return MapDelta(
        sender="r2",
        stamp=1.0,
        grid_id=grid.grid_id,
        sources=["r2"],
        source_index=np.zeros(1, np.uint16),
        tiles=np.array([tile], np.int32),
        versions=np.array([version], np.int64),
        data=[data],
    )


def test_a_map_delta_with_a_tile_out_of_range_is_rejected_whole():
    grid, exchange = grid_and_exchange()
    assert exchange.receive_delta(delta(grid, tile=grid.n_tiles, version=1)) == 0
    assert exchange.rejected["range"] == 1 and exchange.team.sources == []
    assert exchange.receive_delta(delta(grid, tile=grid.n_tiles - 1, version=1)) == 1


def test_a_map_delta_from_the_future_cannot_pin_a_tile():
    grid, exchange = grid_and_exchange()
    assert exchange.receive_delta(delta(grid, tile=0, version=2**62), max_version=12) == 0
    assert exchange.rejected["range"] == 1
    # The real tile of that version still gets in, and a newer one replaces it
    assert exchange.receive_delta(delta(grid, tile=0, version=3), max_version=12) == 1
    assert exchange.receive_delta(delta(grid, tile=0, version=4), max_version=12) == 1
    assert exchange.team.version("r2", 0) == 4


@pytest.fixture
def session():
    s = open_session(ZenohOptions(mode="peer", listen=["tcp/127.0.0.1:0"]))
    yield s
    s.close()


def test_a_link_table_with_a_huge_seq_does_not_shadow_the_worlds(session: zenoh.Session):
    node = RadioNode(session=session, world="wv", name="r1", comm=CommConfig())
    try:
        pub = session.declare_publisher(keys.comm_links("wv"))
        table = SAMPLES["link_table"]
        for seq in (1, 10**6, 2):  # 10**6: a valid number, far beyond the last
            time.sleep(0.05)  # the subscriber is declared on the same session
            pub.put(encode(dataclasses.replace(table, seq=seq)))
        deadline = time.monotonic() + 5.0
        while node.history.latest_seq < 2 and time.monotonic() < deadline:
            node.poll(1.0)
            time.sleep(0.02)
        assert node.history.latest_seq == 2
        assert node.drops.as_dict() == {"seq_window": 1}
        assert node.drops.by_key_dict() == {keys.comm_links("wv"): {"seq_window": 1}}
    finally:
        node.close()


def test_the_sensor_gate_takes_own_data_in_sequence_and_not_from_the_future():
    drops = DropCounter()
    gate = SensorGate(robot="r1", drops=drops, stamp_ahead_s=0.1 + 1e-3)
    scan = SAMPLES["scan"]
    key = "usar/w0/robot/r1/scan"

    def take(**fields: object) -> bool:
        return gate.take("scan", dataclasses.replace(scan, **fields), key=key)

    gate.clock(1.0)
    assert take(seq=1, stamp=1.0)
    assert not take(seq=2, stamp=2.0)  # beyond the clock's next tick: from the future
    assert not take(seq=10**6, stamp=1.05)  # beyond the seq window
    assert not take(seq=1, stamp=1.05)  # not newer
    assert not take(seq=2, stamp=1.0)  # not after the last stamp taken
    assert not take(robot="r2", seq=2, stamp=1.05)
    assert take(seq=2, stamp=1.1)  # the real next one still gets in
    assert drops.as_dict() == {"stamp_window": 2, "seq_window": 2, "unknown_robot": 1}
    # Streams are independent
    assert gate.take("odom", dataclasses.replace(SAMPLES["odom"], seq=1, stamp=1.02), key=key)


def test_the_stamp_horizon_is_one_tick_in_lockstep_only():
    assert stamp_ahead_s(mode="lockstep", control_dt_s=0.1) == pytest.approx(0.101)
    assert stamp_ahead_s(mode="fast", control_dt_s=0.1) == 2.0
