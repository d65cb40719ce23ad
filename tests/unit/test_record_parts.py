"""The recording's pure parts: the MCAP layout, the loss check, the viewer's scene arrays,
sensor mounts and the time line across resets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from usar_swarm.apps.record.check import check_records
from usar_swarm.apps.record.mcapfile import (
    Record,
    RecordWriter,
    json_schema,
    read_records,
    type_of,
)
from usar_swarm.apps.record.mounts import camera_mounts, urdf_mount
from usar_swarm.apps.record.scene import Grid, frontier_points, merge, world_shapes
from usar_swarm.apps.record.timeline import MonotonicSim
from usar_swarm.base.codec import encode
from usar_swarm.base.config import Config
from usar_swarm.base.messages import Clock, Odom
from world_server.world.spec import Obstacle, Part, WorldSpec


def clock(tick: int, *, odom: int) -> Clock:
    return Clock(
        stamp=tick * 0.1,
        tick=tick,
        control_dt=0.1,
        mode="lockstep",
        running=True,
        scan_seq={},
        odom_seq={"r1": odom},
    )


def odom(seq: int) -> Odom:
    return Odom(robot="r1", stamp=seq * 0.02, seq=seq, x=0.0, y=0.0, yaw=0.0, v=0.0, w=0.0)


def records(msgs: list[tuple[str, object]]) -> list[Record]:
    return [Record(key, "", 0, 0, encode(m)) for key, m in msgs]


def test_the_type_tag_is_read_from_the_payload_and_garbage_has_none() -> None:
    assert type_of(encode(odom(1))) == "odom"
    assert type_of(b"\x00\x01garbage") == ""
    assert type_of(b"") == ""


def test_each_schema_lists_the_fields_of_its_type() -> None:
    schema = json_schema("odom")
    assert schema["title"] == "usar_swarm/odom"
    assert set(schema["properties"]) == {
        "_t",
        "_v",
        "robot",
        "stamp",
        "seq",
        "x",
        "y",
        "yaw",
        "v",
        "w",
        "episode",
    }
    assert "episode" not in schema["required"] and "seq" in schema["required"]
    assert schema["properties"]["seq"] == {"type": "integer"}


def test_a_written_recording_reads_back_in_arrival_order_with_schemas(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    payloads = [
        ("usar/w0/robot/r1/odom", encode(odom(1))),
        ("usar/w0/clock", encode(clock(1, odom=1))),
        ("usar/w0/x", b"junk"),
    ]
    with path.open("wb") as fh:
        writer = RecordWriter(fh, meta={"world": "w0"})
        for k, (key, data) in enumerate(payloads):
            writer.write(key, data, sim_ns=1000 - k, wall_ns=k)  # log times go backwards
        writer.finish({"written": "3"})
    back = list(read_records(path))
    assert [(r.key, r.data) for r in back] == payloads
    assert [r.type for r in back] == ["odom", "clock", ""]
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        channels = {c.topic: c.message_encoding for c in summary.channels.values()}
    assert set(schemas) == {"usar_swarm/odom", "usar_swarm/clock"}
    assert schemas["usar_swarm/clock"]["properties"]["_t"] == {"const": "clock"}
    assert set(channels.values()) == {"msgpack"}


def test_the_check_finds_a_message_missing_against_the_senders_counter() -> None:
    full = [
        ("c", clock(1, odom=2)),
        ("o", odom(1)),
        ("o", odom(2)),
        ("c", clock(2, odom=3)),
        ("o", odom(3)),
    ]
    whole = records(full)
    typed = [Record(r.key, type_of(r.data), 0, 0, r.data) for r in whole]
    assert check_records(typed).ok
    lost = [r for r in typed if r.data != encode(odom(2))]
    check = check_records(lost)
    assert not check.ok
    bad = [s for s in check.streams if not s.ok]
    assert [(s.stream, s.sent, s.recorded, s.missing) for s in bad] == [("ep0/odom/r1", 3, 2, 1)]
    # A lost clock tick is missed too
    no_tick = [r for r in typed if r.data != encode(clock(1, odom=2))]
    assert [s.stream for s in check_records(no_tick).streams if not s.ok] == ["ep0/clock"]


def test_the_time_line_goes_on_across_a_reset() -> None:
    line = MonotonicSim()
    assert [line.at(t) for t in (0.0, 1.0, 2.5, 0.0, 0.5)] == [0.0, 1.0, 2.5, 2.5, 3.0]


def test_the_team_map_is_the_union_of_the_robots_maps() -> None:
    a = Grid(np.array([[0, -1], [-1, -1]], dtype=np.int8), (0.0, 0.0), 0.5)
    b = Grid(np.array([[1, 0]], dtype=np.int8), (0.5, 0.5), 0.5)  # one row up, one column right
    team = merge([a, b])
    assert team is not None
    assert team.origin == (0.0, 0.0)
    assert team.state.shape == (2, 3)
    np.testing.assert_array_equal(team.state, [[0, -1, -1], [-1, 1, 0]])
    # Free cells next to unknown ones are frontiers: (0, 0) and (1, 2)
    np.testing.assert_allclose(frontier_points(team), [[0.25, 0.25], [1.25, 0.75]])


def test_world_shapes_place_obstacle_parts_in_the_world_frame() -> None:
    spec = WorldSpec.empty((10.0, 8.0))
    spec.obstacles.append(
        Obstacle(
            kind="x",
            x=2.0,
            y=1.0,
            yaw=np.pi / 2,
            parts=(Part.box(0.5, 0.2, 0.3, x=1.0), Part.cylinder(0.1, 0.4)),
        )
    )
    shapes = world_shapes(spec)
    assert len(shapes.box_centers) == len(spec.walls) + 1
    np.testing.assert_allclose(shapes.box_centers[-1], [2.0, 2.0, 0.3], atol=1e-6)
    assert shapes.box_yaws[-1] == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(shapes.cyl_centers, [[2.0, 1.0, 0.2]], atol=1e-6)
    np.testing.assert_allclose(shapes.cyl_lengths, [0.4])


def test_the_jackal_cameras_sit_where_its_urdf_puts_them() -> None:
    mounts = camera_mounts(Config())
    np.testing.assert_allclose(mounts["left"], (0.25, 0.06, 0.132, 0, 0, 0), atol=1e-9)
    np.testing.assert_allclose(mounts["right"], (0.25, -0.06, 0.132, 0, 0, 0), atol=1e-9)


def test_an_unknown_link_has_no_mount(tmp_path: Path) -> None:
    urdf = tmp_path / "r.urdf"
    urdf.write_text(
        '<robot name="r"><link name="base_link"/><link name="a"/>'
        '<joint name="j" type="fixed"><parent link="base_link"/><child link="a"/>'
        '<origin xyz="1 2 3" rpy="0 0 1.5"/></joint></robot>'
    )
    np.testing.assert_allclose(urdf_mount(urdf, "base_link", "a"), (1, 2, 3, 0, 0, 1.5), atol=1e-9)
    assert urdf_mount(urdf, "base_link", "b") is None
