"""Small pure geometry helpers shared by the world, the agents and the metrics."""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll), the URDF/ROS convention."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def pose_matrix(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """4x4 homogeneous transform from a position and roll/pitch/yaw."""
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(roll, pitch, yaw)
    t[:3, 3] = (x, y, z)
    return t


def planar_pose_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    return pose_matrix(x, y, 0.0, 0.0, 0.0, yaw)


def scan_to_points(
    ranges: np.ndarray,
    elevation: np.ndarray,
    azimuth: np.ndarray,
    col_time: np.ndarray,
    *,
    min_range: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Organized scan -> (points [N, 3] float64 in the sensor frame, ring [N], time [N]).

    Returns only cells with a return (range > ``min_range``), in ring-major order.
    """
    ce, se = np.cos(elevation)[:, None], np.sin(elevation)[:, None]
    ca, sa = np.cos(azimuth)[None, :], np.sin(azimuth)[None, :]
    valid = ranges > max(min_range, 0.0)
    r = ranges[valid].astype(np.float64)
    ring_idx, col_idx = np.nonzero(valid)
    pts = np.empty((r.size, 3))
    pts[:, 0] = r * (ce * ca)[valid]
    pts[:, 1] = r * (ce * sa)[valid]
    pts[:, 2] = r * np.broadcast_to(se, ranges.shape)[valid]
    return pts, ring_idx.astype(np.uint8), col_time[col_idx].astype(np.float64)


def pinhole_rays(
    width: int, height: int, *, fx: float, fy: float, cx: float, cy: float
) -> np.ndarray:
    """(H * W, 3) rays through the pixel centres of a pinhole camera, row by row, in its frame
    (x forward, y left, z up), scaled to x = 1: pixel (u, v) (column, row from the top-left
    corner) looks along ``(1, -(u + 0.5 - cx) / fx, -(v + 0.5 - cy) / fy)``, so a depth image's
    point is ``depth * ray``."""
    u = (np.arange(width) + 0.5 - cx) / fx
    v = (np.arange(height) + 0.5 - cy) / fy
    vv, uu = np.meshgrid(v, u, indexing="ij")
    return np.stack((np.ones_like(uu), -uu, -vv), axis=-1).reshape(-1, 3)
