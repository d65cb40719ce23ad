"""The ZED2's depth image, cast with the ray caster the lidar uses.

A pinhole camera at the camera link: pixel ``(u, v)`` looks along
``(1, -(u + 0.5 - cx) / fx, -(v + 0.5 - cy) / fy)`` in the link frame (x forward, y left,
z up, as the URDF mounts it), with ``fx, fy`` from the horizontal and vertical fields of view.
A depth is the distance along the optical axis (x), as the ZED SDK reports it, not along the
ray. Stereo matching errs by about ``sigma_d`` pixels of disparity, so the depth error grows
with the square of the depth: ``sigma_z = z^2 sigma_d / (f B)`` (``f`` the focal length in the
pixels ``sigma_d`` is given in, ``B`` the baseline). Pixels with no surface within the depth
range, or closer than its minimum, read 0 (invalid), as the ZED SDK's NaN / +-inf holes.

``DepthCamera`` holds one robot's model (its rays, its noise stream); ``fire_depth_cameras``
casts every due camera of a physics step in one ``cast_fans`` call, as the lidars are cast.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from usar_swarm.base.config.models import DepthCameraConfig
from usar_swarm.base.geometry import pinhole_rays
from world_server.sensors.casters.base import RayCaster


def intrinsics(
    cfg: DepthCameraConfig, *, principal_point: tuple[float, float] | None = None
) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) in pixels of the cast image; the principal point defaults to the
    image centre."""
    fx = 0.5 * cfg.width / math.tan(math.radians(cfg.hfov_deg) / 2)
    fy = 0.5 * cfg.height / math.tan(math.radians(cfg.vfov_deg) / 2)
    cx, cy = principal_point or (0.5 * cfg.width, 0.5 * cfg.height)
    return fx, fy, cx, cy


def pixel_rays(
    cfg: DepthCameraConfig, *, principal_point: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions (H * W, 3) in the camera link frame, row by row, through the pixel
    centres, and the cosine of each ray to the optical axis (H * W,): depth = range * cosine."""
    fx, fy, cx, cy = intrinsics(cfg, principal_point=principal_point)
    rays = pinhole_rays(cfg.width, cfg.height, fx=fx, fy=fy, cx=cx, cy=cy)
    norm = np.linalg.norm(rays, axis=1)
    return rays / norm[:, None], 1.0 / norm


def noise_focal_px(cfg: DepthCameraConfig) -> float:
    """Focal length in pixels of ``disparity_width_px``, the ``f`` of the noise model."""
    return 0.5 * cfg.disparity_width_px / math.tan(math.radians(cfg.hfov_deg) / 2)


def depth_sigma(cfg: DepthCameraConfig, z: np.ndarray | float) -> np.ndarray:
    """Stereo depth error sigma_z = z^2 sigma_d / (f B) at depth ``z`` (metres)."""
    z = np.asarray(z, dtype=np.float64)
    return z * z * (cfg.disparity_noise_px / (noise_focal_px(cfg) * cfg.baseline_m))


def depth_from_ranges(
    cfg: DepthCameraConfig,
    ranges: np.ndarray,
    cosines: np.ndarray,
    rng: np.random.Generator | None,
) -> np.ndarray:
    """(H, W) float32 depth image from the cast ranges (``inf``: no hit): optical-axis depth,
    stereo noise (none without ``rng``), 0 outside [min_range_m, max_range_m]."""
    z = np.asarray(ranges, dtype=np.float64) * cosines
    hit = np.isfinite(z)
    z = np.where(hit, z, 0.0)
    if rng is not None and cfg.disparity_noise_px > 0:
        z = z + rng.standard_normal(z.shape) * depth_sigma(cfg, z)
    valid = hit & (z >= cfg.min_range_m) & (z <= cfg.max_range_m)
    return np.where(valid, z, 0.0).astype(np.float32).reshape(cfg.height, cfg.width)


class DepthCamera:
    """One robot's depth camera: its rays in the link frame and its noise stream (None: no
    noise)."""

    def __init__(
        self,
        cfg: DepthCameraConfig,
        *,
        rng: np.random.Generator | None,
        principal_point: tuple[float, float] | None = None,
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.rays, self.cosines = pixel_rays(cfg, principal_point=principal_point)
        self.fx, self.fy, self.cx, self.cy = intrinsics(cfg, principal_point=principal_point)

    @property
    def cast_range(self) -> float:
        """How far rays are cast: the furthest depth any pixel can report, plus noise room."""
        return self.cfg.max_range_m / float(self.cosines.min()) + 1.0

    def world_rays(self, rotation: np.ndarray) -> np.ndarray:
        """(H * W, 3) ray directions in the world for the camera link's ``rotation``."""
        return self.rays @ np.asarray(rotation, dtype=np.float64).T

    def depth(self, ranges: np.ndarray) -> np.ndarray:
        """The (H, W) depth image of one cast (``ranges`` along ``world_rays``)."""
        return depth_from_ranges(self.cfg, ranges, self.cosines, self.rng)


def fire_depth_cameras(
    cameras: Sequence[DepthCamera],
    poses: Sequence[tuple[np.ndarray, np.ndarray]],
    caster: RayCaster,
    *,
    exclude_robots: Sequence[int | None],
) -> list[np.ndarray]:
    """Depth images of ``cameras`` at their link ``poses`` (position, rotation), in one cast;
    camera ``k`` cannot see body ``exclude_robots[k]`` (its own robot)."""
    if not cameras:
        return []
    cast_range = max(c.cast_range for c in cameras)
    dirs = np.concatenate([c.world_rays(rot) for c, (_, rot) in zip(cameras, poses, strict=True)])
    origins = np.array([pos for pos, _ in poses], dtype=np.float64)
    counts = [len(c.rays) for c in cameras]
    dist = caster.cast_fans(origins, dirs, counts, cast_range, exclude_robots=exclude_robots)
    images, s = [], 0
    for camera, n in zip(cameras, counts, strict=True):
        images.append(camera.depth(dist[s : s + n]))
        s += n
    return images
