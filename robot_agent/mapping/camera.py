"""Depth images into the occupancy grid: pixels to map-frame points, within the camera's range.

A depth image is one more scan from one origin (the camera): each valid pixel is the point
``depth * (1, -(u + 0.5 - cx) / fx, -(v + 0.5 - cy) / fy)`` in the camera frame, and
``OccupancyGrid.integrate`` classifies it against the local ground and traces its beam from
the camera. Every beam runs from the camera's origin through its own pixel, so the free space
the image clears lies inside the camera's frustum (its ground-plane footprint in 2-D), and
nowhere else. Hits and ground count within the camera's own range limit
(``camera_max_range_m``, RTAB-Map's ``Grid/RangeMax``), free space up to it. An invalid pixel
(no surface within the camera's range) becomes a no-return beam: it clears the band up to
``camera_no_return_range_m`` when it points level or up, as the lidar's no-returns do.

With ``camera_voxel_m`` the points are first thinned to one per voxel, returns and no-returns
apart, as RTAB-Map filters a depth cloud at its cell size before it segments and ray-traces it
(``Grid/PreVoxelFiltering``): near the camera a 5 cm voxel holds tens of pixels, whose beams
would all clear the same cells.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from robot_agent.mapping.occupancy import SourceLimits
from usar_swarm.base.config.mapping import MappingConfig
from usar_swarm.base.geometry import pinhole_rays


def camera_limits(cfg: MappingConfig, *, sensor_height_m: float) -> SourceLimits:
    """The camera's range limits, and its height above the ground at rest."""
    return SourceLimits(
        min_range_m=cfg.min_range_m,
        max_range_m=cfg.camera_max_range_m,
        no_return_range_m=cfg.camera_no_return_range_m,
        sensor_height_m=sensor_height_m,
    )


@lru_cache(maxsize=8)
def _camera_rays(
    w: int, h: int, fx: float, fy: float, cx: float, cy: float
) -> tuple[np.ndarray, np.ndarray]:
    """A camera's pixel rays (x = 1) and the inverses of their lengths, made once (read-only)."""
    rays = pinhole_rays(w, h, fx=fx, fy=fy, cx=cx, cy=cy)
    inv_norm = 1.0 / np.linalg.norm(rays, axis=1)
    rays.flags.writeable = inv_norm.flags.writeable = False
    return rays, inv_norm


def depth_points(
    depth: np.ndarray,
    *,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    camera_map: np.ndarray,
    no_return_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) map-frame points of a depth image seen from the 4x4 camera pose ``camera_map``,
    and (N,) bool no-return marks: valid pixels at their depth, invalid ones (0) as virtual
    points ``no_return_m`` along their ray."""
    h, w = depth.shape
    rays, inv_norm = _camera_rays(w, h, fx, fy, cx, cy)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    invalid = z <= 0.0
    # Valid pixels at their depth along x; invalid ones no_return_m along their unit ray
    scale = np.where(invalid, no_return_m * inv_norm, z)
    pts_cam = rays * scale[:, None]
    pts_map = pts_cam @ camera_map[:3, :3].T + camera_map[:3, 3]
    return pts_map, invalid


def voxel_thin(
    points: np.ndarray, no_return: np.ndarray, voxel_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The first point (in image order) in each voxel of side ``voxel_m``, returns and
    no-return points apart, and their no-return marks."""
    if len(points) == 0:
        return points, no_return
    first = _first_per_voxel(points, no_return, 1.0 / voxel_m)
    return points[first], no_return[first]


@njit(cache=True)
def _first_per_voxel(points: np.ndarray, no_return: np.ndarray, inv_voxel: float) -> np.ndarray:
    """Indices of the first point in each voxel (a no-return point's voxel apart from a
    return's), in order: one pass over an open-addressing hash set of packed voxel keys."""
    n = points.shape[0]
    cells = np.empty((n, 3), dtype=np.int64)
    lo = np.full(3, np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)
    for i in range(n):
        for a in range(3):
            c = np.int64(np.floor(points[i, a] * inv_voxel))
            cells[i, a] = c
            lo[a] = min(lo[a], c)
            hi[a] = max(hi[a], c)
    sy, sz = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    size = 1
    while size < 2 * n:
        size *= 2
    mask = size - 1
    table = np.full(size, -1, dtype=np.int64)
    out = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        k = ((cells[i, 0] - lo[0]) * sy + cells[i, 1] - lo[1]) * sz + cells[i, 2] - lo[2]
        k = 2 * k + (1 if no_return[i] else 0)
        h = (k * 0x9E3779B1) & mask
        while table[h] != -1 and table[h] != k:
            h = (h + 1) & mask
        if table[h] == -1:
            table[h] = k
            out[m] = i
            m += 1
    return out[:m]


def camera_points(
    config: MappingConfig,
    depth: np.ndarray,
    *,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    camera_map: np.ndarray,
    sensor_height_m: float,
) -> tuple[np.ndarray, np.ndarray, SourceLimits]:
    """One depth image, taken from the 4x4 camera pose ``camera_map``, as the grid takes it:
    map-frame points, their no-return flags (thinned when ``camera_voxel_m`` is set), and the
    camera's range limits."""
    limits = camera_limits(config, sensor_height_m=sensor_height_m)
    far = max(limits.max_range_m, limits.no_return_range_m) + 1.0  # beyond both limits
    pts, no_return = depth_points(
        depth, fx=fx, fy=fy, cx=cx, cy=cy, camera_map=camera_map, no_return_m=far
    )
    if config.camera_voxel_m > 0.0:
        pts, no_return = voxel_thin(pts, no_return, config.camera_voxel_m)
    return pts, no_return, limits
