"""``usar-swarm export ros2``: a recording as ROS 2 messages, for ``ros2 bag play`` and Foxglove.

Serialized by rosbags' ROS 2 type store (CDR, its Humble message definitions written as each
channel's ``ros2msg`` schema) into MCAP with the ``ros2`` profile. Frames follow REP-103
(x forward, y left, z up; optical frames z forward, x right, y down) and REP-105: ``map`` (the
world frame) → ``<r>/odom`` (from each SLAM estimate: map←base · (odom←base)⁻¹) →
``<r>/base_link`` (wheel odometry) → sensor frames at their mounts (``/tf_static``).

| topic | type | frame |
|---|---|---|
| ``/tf``, ``/tf_static`` | ``tf2_msgs/msg/TFMessage`` | |
| ``/<r>/odom`` | ``nav_msgs/msg/Odometry`` | ``<r>/odom`` → ``<r>/base_link`` |
| ``/<r>/pose`` (SLAM), ``/<r>/truth_pose`` | ``geometry_msgs/msg/PoseStamped`` | ``map`` |
| ``/<r>/scan`` | ``sensor_msgs/msg/PointCloud2`` (x, y, z, ring, time) | ``<r>/lidar`` |
| ``/<r>/map`` | ``nav_msgs/msg/OccupancyGrid`` (-1, 0, 100) | ``map`` |
| ``/<r>/camera/{left,right,depth}/image_raw`` | ``sensor_msgs/msg/Image`` | ``<r>/camera_*`` |

Header stamps and log times are sim time, on one time line across resets.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from usar_swarm.apps.record.mcapfile import META, Record, read_metadata, read_records
from usar_swarm.apps.record.mounts import camera_mounts, mount_matrix
from usar_swarm.apps.record.timeline import MonotonicSim
from usar_swarm.base import atomic
from usar_swarm.base.codec import decode
from usar_swarm.base.messages import (
    Image,
    LocalMap,
    Odom,
    PoseEstimate,
    Scan,
    TruthPoses,
    unpack_layer,
)

TF_STATIC_QOS = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n"
    "    nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n"
)
# Optical frame in the camera frame: z forward, x right, y down (REP-103)
OPTICAL_RPY = (-math.pi / 2, 0.0, -math.pi / 2)

T = get_typestore(Stores.ROS2_HUMBLE).types


# --------------------------------------------------------------------------- geometry


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the fixed-axis roll, then pitch, then yaw rotation."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def quaternion_of(rot: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a 3x3 rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + rot[0, 0] + rot[1, 1] + rot[2, 2])) / 2
    x = math.copysign(
        math.sqrt(max(0.0, 1.0 + rot[0, 0] - rot[1, 1] - rot[2, 2])) / 2, rot[2, 1] - rot[1, 2]
    )
    y = math.copysign(
        math.sqrt(max(0.0, 1.0 - rot[0, 0] + rot[1, 1] - rot[2, 2])) / 2, rot[0, 2] - rot[2, 0]
    )
    z = math.copysign(
        math.sqrt(max(0.0, 1.0 - rot[0, 0] - rot[1, 1] + rot[2, 2])) / 2, rot[1, 0] - rot[0, 1]
    )
    return x, y, z, w


def scan_points(scan: Scan) -> np.ndarray:
    """The organized cloud [rings, cols] of (x, y, z, ring, time); NaN where no return."""
    r = scan.ranges.astype(np.float32)
    e = scan.elevation.astype(np.float32)[:, None]
    a = scan.azimuth.astype(np.float32)[None, :]
    rings, cols = r.shape
    cloud = np.zeros(
        (rings, cols),
        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("ring", "<u2"), ("time", "<f4")],
    )
    valid = r > 0
    for name, value in (
        ("x", r * np.cos(e) * np.cos(a)),
        ("y", r * np.cos(e) * np.sin(a)),
        ("z", r * np.sin(e) * np.ones_like(a)),
    ):
        cloud[name] = np.where(valid, value, np.nan)
    cloud["ring"] = np.arange(rings, dtype=np.uint16)[:, None]
    cloud["time"] = scan.col_time.astype(np.float32)[None, :]
    return cloud


# --------------------------------------------------------------------------- messages


def stamp(t: float) -> Any:
    ns = max(0, round(t * 1e9))
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(t: float, frame: str) -> Any:
    return T["std_msgs/msg/Header"](stamp=stamp(t), frame_id=frame)


def pose_msg(x: float, y: float, z: float, q: tuple[float, float, float, float]) -> Any:
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
        orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def transform(t: float, parent: str, child: str, mount: tuple[float, ...]) -> Any:
    x, y, z, roll, pitch, yaw = mount
    q = quaternion(roll, pitch, yaw)
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(t, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def transform_of(t: float, parent: str, child: str, m: np.ndarray) -> Any:
    msg = transform(t, parent, child, (0.0,) * 6)
    q = quaternion_of(m[:3, :3])
    msg.transform.translation.x, msg.transform.translation.y = float(m[0, 3]), float(m[1, 3])
    msg.transform.translation.z = float(m[2, 3])
    rot = msg.transform.rotation
    rot.x, rot.y, rot.z, rot.w = q
    return msg


def tf_message(transforms: list[Any]) -> Any:
    return T["tf2_msgs/msg/TFMessage"](transforms=transforms)


def occupancy_grid(t: float, m: LocalMap) -> Any:
    state = unpack_layer(m.state, m.shape)
    data = np.full(state.shape, -1, dtype=np.int8)
    data[state == 0] = 0
    data[state == 1] = 100
    rows, cols = state.shape
    info = T["nav_msgs/msg/MapMetaData"](
        map_load_time=stamp(t),
        resolution=float(m.resolution),
        width=cols,
        height=rows,
        origin=pose_msg(float(m.origin[0]), float(m.origin[1]), 0.0, (0.0, 0.0, 0.0, 1.0)),
    )
    return T["nav_msgs/msg/OccupancyGrid"](
        header=header(t, "map"), info=info, data=data.reshape(-1)
    )


def point_cloud(t: float, frame: str, scan: Scan) -> Any:
    cloud = scan_points(scan)
    rings, cols = cloud.shape
    PF = T["sensor_msgs/msg/PointField"]
    uint16, float32 = 4, 7  # sensor_msgs/PointField's datatype constants
    fields = [
        PF(name="x", offset=0, datatype=float32, count=1),
        PF(name="y", offset=4, datatype=float32, count=1),
        PF(name="z", offset=8, datatype=float32, count=1),
        PF(name="ring", offset=12, datatype=uint16, count=1),
        PF(name="time", offset=14, datatype=float32, count=1),
    ]
    step = cloud.dtype.itemsize
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(t, frame),
        height=rings,
        width=cols,
        fields=fields,
        is_bigendian=False,
        point_step=step,
        row_step=step * cols,
        data=np.frombuffer(cloud.tobytes(), dtype=np.uint8),
        is_dense=False,
    )


def image(t: float, frame: str, pixels: np.ndarray, encoding: str) -> Any:
    pixels = np.ascontiguousarray(pixels)
    h, w = pixels.shape[:2]
    return T["sensor_msgs/msg/Image"](
        header=header(t, frame),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=pixels.strides[0],
        data=np.frombuffer(pixels.tobytes(), dtype=np.uint8),
    )


def odometry(t: float, robot: str, o: Odom) -> Any:
    Cov = np.zeros(36, dtype=np.float64)
    return T["nav_msgs/msg/Odometry"](
        header=header(t, f"{robot}/odom"),
        child_frame_id=f"{robot}/base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose_msg(o.x, o.y, 0.0, quaternion(0.0, 0.0, o.yaw)), covariance=Cov
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=o.v, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=o.w),
            ),
            covariance=Cov.copy(),
        ),
    )


def pose_stamped(t: float, x: float, y: float, z: float, yaw: float) -> Any:
    return T["geometry_msgs/msg/PoseStamped"](
        header=header(t, "map"), pose=pose_msg(x, y, z, quaternion(0.0, 0.0, yaw))
    )


# --------------------------------------------------------------------------- conversion


@dataclass
class _Robot:
    odom: np.ndarray = field(default_factory=lambda: np.eye(4))  # base in odom, latest


class Ros2Converter:
    """Records -> (topic, ROS type, message, log time s); keeps each robot's latest odometry."""

    def __init__(self, static_frames: dict[str, dict[str, tuple[float, ...]]]) -> None:
        self.static_frames = static_frames  # robot -> child frame -> mount in base_link
        self.robots: dict[str, _Robot] = {}
        self.timeline = MonotonicSim()

    def static(self) -> list[tuple[str, str, Any]]:
        tfs = []
        for robot, frames in sorted(self.static_frames.items()):
            for child, mount in frames.items():
                parent = f"{robot}/base_link"
                if child.endswith("_optical"):
                    parent = child.removesuffix("_optical")
                tfs.append(transform(0.0, parent, child, mount))
        return [("/tf_static", "tf2_msgs/msg/TFMessage", tf_message(tfs))] if tfs else []

    def convert(self, rec: Record) -> list[tuple[str, str, Any, float]]:
        sim = rec.sim_ns / 1e9
        t_log = self.timeline.at(sim)
        shift = t_log - sim  # this episode's start on the time line
        out: list[tuple[str, str, Any, float]] = []
        kind = rec.type
        if kind == "odom":
            o = decode(rec.data, Odom)
            if o is not None:
                t = o.stamp + shift
                self.robots.setdefault(o.robot, _Robot()).odom = mount_matrix(
                    (o.x, o.y, 0.0, 0.0, 0.0, o.yaw)
                )
                out.append(
                    (f"/{o.robot}/odom", "nav_msgs/msg/Odometry", odometry(t, o.robot, o), t_log)
                )
                tf = transform(
                    t, f"{o.robot}/odom", f"{o.robot}/base_link", (o.x, o.y, 0.0, 0.0, 0.0, o.yaw)
                )
                out.append(("/tf", "tf2_msgs/msg/TFMessage", tf_message([tf]), t_log))
        elif kind == "pose":
            p = decode(rec.data, PoseEstimate)
            if p is not None:
                t = p.stamp + shift
                out.append(
                    (
                        f"/{p.robot}/pose",
                        "geometry_msgs/msg/PoseStamped",
                        pose_stamped(t, p.x, p.y, p.z, p.yaw),
                        t_log,
                    )
                )
                odom = self.robots.setdefault(p.robot, _Robot()).odom
                map_odom = np.asarray(p.matrix, dtype=np.float64) @ np.linalg.inv(odom)
                tf = transform_of(t, "map", f"{p.robot}/odom", map_odom)
                out.append(("/tf", "tf2_msgs/msg/TFMessage", tf_message([tf]), t_log))
        elif kind == "truth_poses":
            tp = decode(rec.data, TruthPoses)
            if tp is not None:
                t = tp.stamp + shift
                for name, (x, y, z, yaw) in zip(tp.names, tp.poses.tolist(), strict=True):
                    out.append(
                        (
                            f"/{name}/truth_pose",
                            "geometry_msgs/msg/PoseStamped",
                            pose_stamped(t, x, y, z, yaw),
                            t_log,
                        )
                    )
        elif kind == "scan":
            s = decode(rec.data, Scan)
            if s is not None:
                out.append(
                    (
                        f"/{s.robot}/scan",
                        "sensor_msgs/msg/PointCloud2",
                        point_cloud(s.stamp + shift, f"{s.robot}/lidar", s),
                        t_log,
                    )
                )
        elif kind == "local_map":
            m = decode(rec.data, LocalMap)
            if m is not None:
                out.append(
                    (
                        f"/{m.robot}/map",
                        "nav_msgs/msg/OccupancyGrid",
                        occupancy_grid(m.stamp + shift, m),
                        t_log,
                    )
                )
        elif kind == "image":
            im = decode(rec.data, Image)
            if im is not None:
                t, r = im.stamp + shift, im.robot
                for side, pixels in (("left", im.left), ("right", im.right)):
                    out.append(
                        (
                            f"/{r}/camera/{side}/image_raw",
                            "sensor_msgs/msg/Image",
                            image(t, f"{r}/camera_{side}_optical", pixels, "rgb8"),
                            t_log,
                        )
                    )
                if im.depth is not None:
                    depth = im.depth.astype("<f4")
                    out.append(
                        (
                            f"/{r}/camera/depth/image_raw",
                            "sensor_msgs/msg/Image",
                            image(t, f"{r}/camera_left_optical", depth, "32FC1"),
                            t_log,
                        )
                    )
        return out


def static_frames(path: Path) -> dict[str, dict[str, tuple[float, ...]]]:
    """Each robot's sensor mounts in its base_link: the lidar's from its scans, the stereo
    cameras' from the robot model's URDF (when the recorded config names a camera link)."""
    frames: dict[str, dict[str, tuple[float, ...]]] = {}
    cameras = False
    for rec in read_records(path):
        if rec.type == "scan":
            s = decode(rec.data, Scan)
            if s is not None and s.robot not in frames:
                frames[s.robot] = {f"{s.robot}/lidar": tuple(float(v) for v in s.mount)}
        cameras = cameras or rec.type == "image"
    if cameras:
        for robot, mount in _camera_mounts(path, list(frames)).items():
            frames.setdefault(robot, {}).update(mount)
    return frames


def _camera_mounts(path: Path, robots: list[str]) -> dict[str, dict[str, tuple[float, ...]]]:
    from usar_swarm.base.config.loader import config_from_yaml_text

    text = read_metadata(path).get(META, {}).get("config", "")
    if not text:
        return {}
    sides = camera_mounts(config_from_yaml_text(text))
    out: dict[str, dict[str, tuple[float, ...]]] = {}
    for robot in robots:
        frames: dict[str, tuple[float, ...]] = {}
        for side, mount in sides.items():
            frames[f"{robot}/camera_{side}"] = mount
            frames[f"{robot}/camera_{side}_optical"] = (0.0, 0.0, 0.0, *OPTICAL_RPY)
        out[robot] = frames
    return out


class Ros2Writer:
    """ROS 2 messages into MCAP (profile ``ros2``, CDR, ``ros2msg`` schemas)."""

    def __init__(self, out: Any) -> None:
        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.writer = Writer(out, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library="usar-swarm (rosbags CDR)")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.counts: Counter[str] = Counter()

    def write(self, topic: str, typename: str, msg: Any, t_s: float) -> None:
        channel = self.channels.get(topic)
        if channel is None:
            sid = self.schemas.get(typename)
            if sid is None:
                text, _ = self.store.generate_msgdef(typename, ros_version=2)
                sid = self.writer.register_schema(typename, "ros2msg", text.encode())
                self.schemas[typename] = sid
            meta = {"offered_qos_profiles": TF_STATIC_QOS} if topic == "/tf_static" else {}
            channel = self.writer.register_channel(topic, "cdr", sid, meta)
            self.channels[topic] = channel
        data = self.store.serialize_cdr(msg, typename)
        ns = max(0, round(t_s * 1e9))
        self.writer.add_message(channel, log_time=ns, publish_time=ns, data=bytes(data))
        self.counts[topic] += 1

    def finish(self) -> None:
        self.writer.finish()


def export_ros2(recording: Path, out: Path) -> dict[str, int]:
    """Write ``out`` from ``recording``; messages per topic."""
    converter = Ros2Converter(static_frames(recording))
    with atomic.replacing(out) as tmp, tmp.open("wb") as fh:
        writer = Ros2Writer(fh)
        for topic, typename, msg in converter.static():
            writer.write(topic, typename, msg, 0.0)
        for rec in read_records(recording):
            for topic, typename, msg, t in converter.convert(rec):
                writer.write(topic, typename, msg, t)
        writer.finish()
    return dict(writer.counts)
