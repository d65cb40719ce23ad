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
"""

from __future__ import annotations

import numpy as np

from robot_agent.mapping.occupancy import OccupancyGrid, ScanStats, SourceLimits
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
    rays = pinhole_rays(w, h, fx=fx, fy=fy, cx=cx, cy=cy)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    invalid = z <= 0.0
    # Valid pixels at their depth along x; invalid ones no_return_m along their unit ray
    scale = np.where(invalid, no_return_m / np.linalg.norm(rays, axis=1), z)
    pts_cam = rays * scale[:, None]
    pts_map = pts_cam @ camera_map[:3, :3].T + camera_map[:3, 3]
    return pts_map, invalid


def integrate_depth(
    grid: OccupancyGrid,
    depth: np.ndarray,
    *,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    camera_map: np.ndarray,
    sensor_height_m: float,
) -> ScanStats:
    """Add one depth image, taken from the 4x4 camera pose ``camera_map``, to ``grid``."""
    cfg = grid.config
    limits = camera_limits(cfg, sensor_height_m=sensor_height_m)
    far = max(limits.max_range_m, limits.no_return_range_m) + 1.0  # beyond both limits
    pts, no_return = depth_points(
        depth, fx=fx, fy=fy, cx=cx, cy=cy, camera_map=camera_map, no_return_m=far
    )
    return grid.integrate(pts, camera_map[:3, 3], no_return=no_return, source=limits)
