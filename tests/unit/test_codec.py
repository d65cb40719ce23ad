"""The message codec: round trips, zero-copy arrays, and bad input counted and dropped."""

from __future__ import annotations

import msgpack
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from usar_swarm.base.codec import SCHEMA_VERSION, DropCounter, decode, encode
from usar_swarm.base.messages import CmdVel, Imu, Scan


def test_round_trip_with_arrays() -> None:
    ranges = np.arange(16 * 8, dtype=np.float32).reshape(16, 8)
    scan = Scan(
        robot="r1",
        stamp=1.5,
        seq=3,
        ranges=ranges,
        elevation=np.zeros(16, np.float32),
        azimuth=np.zeros(8, np.float32),
        col_time=np.zeros(8, np.float32),
        mount=[0.12, 0, 0.05, 0, 0, 0],
        max_range=100.0,
    )
    out = decode(encode(scan), Scan)
    assert out is not None
    np.testing.assert_array_equal(out.ranges, ranges)
    assert out.ranges.dtype == np.float32 and out.ranges.shape == (16, 8)
    assert out.mount == [0.12, 0, 0.05, 0, 0, 0]


def test_wrong_version_is_counted() -> None:
    drops = DropCounter()
    raw = msgpack.packb(
        {
            "_t": "cmd_vel",
            "_v": SCHEMA_VERSION + 1,
            "robot": "r1",
            "stamp": 0.0,
            "tick": 1,
            "v": 0.0,
            "w": 0.0,
        }
    )
    assert decode(raw, CmdVel, drops) is None
    assert drops.as_dict() == {"version": 1}


def test_wrong_type_and_wrong_field_types_are_counted() -> None:
    drops = DropCounter()
    imu = encode(Imu(robot="r1", stamp=0.0, seq=1, gyro=np.zeros(3), accel=np.zeros(3)))
    assert decode(imu, CmdVel, drops) is None
    bad = encode(
        CmdVel(robot="r1", stamp="soon", tick=1, v=0.0, w=0.0)
    )  # a string where a float belongs
    assert decode(bad, CmdVel, drops) is None
    missing = msgpack.packb({"_t": "cmd_vel", "_v": SCHEMA_VERSION, "robot": "r1"})
    assert decode(missing, CmdVel, drops) is None
    assert drops.as_dict() == {"type": 1, "malformed": 2}


@given(st.binary(max_size=200))
def test_garbage_never_raises(data: bytes) -> None:
    drops = DropCounter()
    result = decode(data, CmdVel, drops)
    assert result is None or isinstance(result, CmdVel)
    assert drops.total == (0 if result is not None else 1)
