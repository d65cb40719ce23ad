"""Where a robot's sensors sit: 4x4 transforms of (x, y, z, roll, pitch, yaw) mounts, and the
stereo cameras' mounts read from the robot model's URDF (its fixed joints)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from usar_swarm.base.config import Config, robot_model


def mount_matrix(mount: list | tuple) -> np.ndarray:
    x, y, z, roll, pitch, yaw = (float(v) for v in mount)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    m = np.eye(4)
    m[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    m[:3, 3] = [x, y, z]
    return m


def urdf_mount(urdf: Path, base: str, link: str) -> tuple[float, ...] | None:
    """(x, y, z, roll, pitch, yaw) of ``link`` in ``base`` along the URDF's fixed joints."""
    joints: dict[str, tuple[str, tuple[float, ...]]] = {}  # child -> (parent, its mount)
    for joint in ET.parse(urdf).getroot().iter("joint"):
        child, parent = joint.find("child"), joint.find("parent")
        if child is None or parent is None:
            continue
        origin = joint.find("origin")
        xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
        rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
        mount = tuple(float(v) for v in f"{xyz} {rpy}".split())
        joints[child.get("link", "")] = (parent.get("link", ""), mount)
    m, name = np.eye(4), link
    while name != base:
        if name not in joints:
            return None
        name, mount = joints[name]
        m = mount_matrix(mount) @ m
    roll = math.atan2(m[2, 1], m[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, m[2, 0])))
    yaw = math.atan2(m[1, 0], m[0, 0])
    return (*m[:3, 3].tolist(), roll, pitch, yaw)


def camera_mounts(config: Config) -> dict[str, tuple[float, ...]]:
    """``left``/``right`` -> the stereo cameras' mounts in ``base_link`` (empty: no camera)."""
    from world_server.robot.urdf import resolve_urdf

    model = robot_model(config)
    if model.camera_link is None:
        return {}
    urdf = resolve_urdf(model.urdf)
    out = {}
    for side, link in (
        ("left", model.camera_link),
        ("right", model.camera_link.replace("left", "right")),
    ):
        mount = urdf_mount(urdf, "base_link", link)
        if mount is not None:
            out[side] = mount
    return out
