"""Perception of one robot: wheel odometry buffer, KISS-ICP lidar odometry, occupancy mapping.

Pure computation over decoded messages (no Zenoh): the agent feeds it odometry and scans and
reads back the pose estimate and the grid, so it can be tested and benchmarked alone.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from robot_agent.mapping import OccupancyGrid
from robot_agent.mapping.camera import camera_points
from robot_agent.mapping.teammates import TeammateDiscs
from robot_agent.slam import LidarOdometry
from robot_agent.slam.gravity import GravityEstimator
from robot_agent.slam.odometry import OdometryResult
from usar_swarm.base.config import Config
from usar_swarm.base.config.mapping import MappingConfig, map_extent_m
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.geometry import planar_pose_matrix, pose_matrix
from usar_swarm.base.messages import Depth, Imu, LocalMap, Odom, Scan, unpack_layer


def scan_points(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    """(points [N, 3] float64 in the sensor frame, firing time [N] within the sweep) of the
    cells with a return: ``usar_swarm.base.geometry.scan_to_points`` to the bit (the same
    sines and cosines, the same products in the same precision), in one compiled pass instead
    of a mask applied four times."""
    ce = np.cos(scan.elevation)[:, None]
    ca, sa = np.cos(scan.azimuth)[None, :], np.sin(scan.azimuth)[None, :]
    ranges = np.ascontiguousarray(scan.ranges)
    return _returns(
        ranges,
        np.ascontiguousarray(ce * ca),
        np.ascontiguousarray(ce * sa),
        np.ascontiguousarray(np.sin(scan.elevation)),
        np.ascontiguousarray(scan.col_time),
        ranges.dtype.type(0.0),
    )


@njit(cache=True)
def _returns(
    ranges: np.ndarray,
    ce_ca: np.ndarray,
    ce_sa: np.ndarray,
    se: np.ndarray,
    col_time: np.ndarray,
    threshold: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Ring-major points and times of the cells whose range exceeds ``threshold``: the range
    in float64 times the direction's factors (computed in the scan's precision)."""
    rings, cols = ranges.shape
    n = 0
    for i in range(rings):
        for j in range(cols):
            n += ranges[i, j] > threshold
    pts = np.empty((n, 3))
    times = np.empty(n)
    k = 0
    for i in range(rings):
        for j in range(cols):
            if ranges[i, j] > threshold:
                r = np.float64(ranges[i, j])
                pts[k, 0] = r * np.float64(ce_ca[i, j])
                pts[k, 1] = r * np.float64(ce_sa[i, j])
                pts[k, 2] = r * np.float64(se[i])
                times[k] = np.float64(col_time[j])
                k += 1
    return pts, times


class OdomBuffer:
    """Wheel-odometry poses by time, interpolated, for the motion between two scans."""

    def __init__(self, horizon_s: float = 5.0) -> None:
        self.horizon_s = horizon_s
        self.t: list[float] = []
        self.xyyaw: list[tuple[float, float, float]] = []

    def add(self, msg: Odom) -> None:
        if self.t and msg.stamp <= self.t[-1]:
            return  # duplicate or out of order: odometry is monotonic in time
        if self.xyyaw:  # unwrap yaw so interpolation never crosses the +-pi seam
            prev = self.xyyaw[-1][2]
            yaw = prev + math.remainder(msg.yaw - prev, 2 * math.pi)
        else:
            yaw = msg.yaw
        self.t.append(msg.stamp)
        self.xyyaw.append((msg.x, msg.y, yaw))
        cut = bisect.bisect_left(self.t, msg.stamp - self.horizon_s)
        if cut > 0:
            del self.t[:cut]
            del self.xyyaw[:cut]

    def pose_at(self, t: float) -> np.ndarray | None:
        """4x4 odom-frame base pose at ``t`` (clamped to the buffer's ends)."""
        if not self.t:
            return None
        i = bisect.bisect_left(self.t, t)
        if i <= 0:
            x, y, yaw = self.xyyaw[0]
        elif i >= len(self.t):
            x, y, yaw = self.xyyaw[-1]
        else:
            t0, t1 = self.t[i - 1], self.t[i]
            a = (t - t0) / (t1 - t0)
            p0, p1 = self.xyyaw[i - 1], self.xyyaw[i]
            x, y, yaw = (p0[k] + a * (p1[k] - p0[k]) for k in range(3))
        return planar_pose_matrix(x, y, yaw)


@dataclass
class StageTimes:
    """Milliseconds spent per stage, summed, with a count (for the eval and status).

    Wall time and the calling thread's CPU time: both stages run on the agent's main thread
    (KISS-ICP with one thread), so on a shared machine the CPU time is the stage's own cost
    while the wall time also holds the time other processes had the core.
    """

    icp_ms: float = 0.0
    mapping_ms: float = 0.0
    icp_cpu_ms: float = 0.0
    mapping_cpu_ms: float = 0.0
    scans: int = 0
    fallbacks: int = 0
    fallback_causes: dict[str, int] = field(default_factory=dict)
    held: int = 0  # ICP scans with a direction held to the wheels (a corridor)
    depth_images: int = 0  # mapped (mapping source camera)
    depth_ms: float = 0.0
    depth_cpu_ms: float = 0.0
    teammate_points: int = 0  # points left out of the map as a teammate's body

    def as_dict(self) -> dict[str, float]:
        n = max(self.scans, 1)
        return {
            "scans": self.scans,
            "fallbacks": self.fallbacks,
            **{f"fallbacks_{k}": v for k, v in sorted(self.fallback_causes.items())},
            "icp_held": self.held,
            "icp_ms_per_scan": round(self.icp_ms / n, 3),
            "mapping_ms_per_scan": round(self.mapping_ms / n, 3),
            "icp_cpu_ms_per_scan": round(self.icp_cpu_ms / n, 3),
            "mapping_cpu_ms_per_scan": round(self.mapping_cpu_ms / n, 3),
            "depth_images": self.depth_images,
            "depth_cpu_ms_per_image": round(self.depth_cpu_ms / max(self.depth_images, 1), 3),
            "teammate_points": self.teammate_points,
        }


def mapping_config(config: Config, model: RobotModelConfig, mount_z: float) -> MappingConfig:
    """The robot's mapper config: the world's bounds, its limits, the user's overrides.

    The agent receives the effective config with every field written out, so "set by the
    user" means "differs from the default" here.
    """
    defaults = MappingConfig().model_dump()
    overrides = {k: v for k, v in config.agent.mapping.model_dump().items() if v != defaults[k]}
    # In its own frame a robot's map reaches across the world from its start, whichever way
    world = config.world.model_copy(update={"size_m": map_extent_m(config)})
    return MappingConfig.for_robot(
        model, world=world, sensor_height_m=model.spawn_z_m + mount_z, **overrides
    )


def apply_prior_map(grid: OccupancyGrid, yaml_path: Path | str) -> int:
    """Load a map_server map into ``grid`` as evidence: free cells at ``l_min``, occupied at
    ``l_max``; returns the number of known cells taken.

    Known-map navigation (nav2's static map): the robot plans on the map from the start while
    its scans keep updating it, so what the map lacks (a teammate, a moved obstacle) still
    appears. The map is resampled onto the grid's lattice (nearest cell).
    """
    from robot_agent.mapping.export import load_map_server

    ros = load_map_server(Path(yaml_path))
    return apply_map_state(grid, ros.state(), origin=ros.origin[:2], resolution=ros.resolution)


def apply_map_state(
    grid: OccupancyGrid,
    state: np.ndarray,
    *,
    origin: tuple[float, float] | np.ndarray,
    resolution: float,
) -> int:
    """Take a tri-state map (-1 unknown, 0 free, 1 occupied) into ``grid`` as evidence, as
    :func:`apply_prior_map` does; returns the number of known cells taken. An agent that
    rejoins a run resumes from its last published map this way (``run.restart.resume``)."""
    from robot_agent.mapping.grid import GridGeometry
    from usar_swarm.base.metrics.coverage import resample_nearest

    x0, y0 = (float(v) for v in origin)
    src = GridGeometry((x0, y0), float(resolution), (state.shape[0], state.shape[1]))
    grid.ensure_covers(src.bounds)
    state = resample_nearest(
        state,
        src_origin=src.origin,
        src_resolution=src.resolution,
        dst_shape=grid.shape,
        dst_origin=grid.origin,
        dst_resolution=grid.resolution,
        fill=-1,
    )
    cfg = grid.config
    delta = np.where(state == 1, cfg.l_max, np.where(state == 0, cfg.l_min, 0.0))
    grid.add_log_odds(delta.astype(np.float32), grid.geometry)
    return int((state != -1).sum())


@dataclass(frozen=True)
class MappedScan:
    """The last scan the mapper integrated, with the classes the mapper gave its points.

    The local planner takes its obstacle points from here: the scan is classified once, by the
    mapper, and the planner sees exactly the obstacles the map got (same deskewed points, same
    pose). The arrays are shared with the mapper, not copied: read them, do not write them.
    """

    points_base: np.ndarray
    """(N, 3) deskewed points in the base frame at the scan's pose."""
    points_map: np.ndarray
    """(N, 3) the same points in the map frame, as integrated."""
    sensor_map: np.ndarray
    """(3,) sensor origin in the map frame."""
    classes: np.ndarray
    """(N,) uint8 ``PointClass`` of each point (``OccupancyGrid.last_classes``)."""


class Perception:
    """SLAM and mapping for one robot, anchored at its known start pose."""

    def __init__(
        self,
        config: Config,
        model: RobotModelConfig,
        start_pose: np.ndarray,
        *,
        resume: LocalMap | None = None,
    ) -> None:
        """``resume``: a map this robot published before (its agent rejoins a run), taken
        into the grid as evidence when the grid is made."""
        self.resume = resume
        self.config = config
        self.model = model
        self.start_pose = np.asarray(start_pose, dtype=np.float64)
        self.odom = OdomBuffer()
        self.gravity = GravityEstimator()  # IMU up direction for levelling SLAM on slopes
        self.slam: LidarOdometry | None = None
        self.grid: OccupancyGrid | None = None
        self.mount = np.eye(4)
        self.last_ref_time: float | None = None
        self.last_result: OdometryResult | None = None
        self.times = StageTimes()
        self.map_version = 0
        self.mapped: MappedScan | None = None  # the latest scan, if it was mapped
        self.sources = set(config.agent.mapping.sources)  # what builds the grid

    @property
    def pose(self) -> np.ndarray:
        """Latest base pose estimate in the map frame (the start pose before any scan)."""
        return self.last_result.pose_base_map if self.last_result is not None else self.start_pose

    def pose_at(self, t: float) -> np.ndarray:
        """Base pose in the map frame at ``t``: the latest estimate moved on by the wheel
        odometry since its time (a detection between two scans is placed where the robot
        was, not where it last scanned)."""
        t0 = self.last_result.time if self.last_result is not None else 0.0
        a, b = self.odom.pose_at(t0), self.odom.pose_at(t)
        if a is None or b is None:
            return self.pose
        return self.pose @ np.linalg.inv(a) @ b

    def add_odom(self, msg: Odom) -> None:
        self.odom.add(msg)
        self.gravity.add_wheel(msg.stamp, msg.v, msg.w)

    def add_imu(self, msg: Imu) -> None:
        """Accelerometer samples level the SLAM pose with gravity (none: no levelling)."""
        self.gravity.add_imu(msg.stamp, msg.accel, msg.gyro)

    def add_scan(self, scan: Scan, teammates: TeammateDiscs | None = None) -> OdometryResult | None:
        """Register the scan (KISS-ICP seeded by wheel odometry), then map it; points inside
        ``teammates`` are registered and seen by the local planner, but not mapped."""
        self.mapped = None  # until this scan is mapped
        # Points and their absolute firing times
        pts, t_rel = scan_points(scan)
        if len(pts) < 3:
            return None
        times = scan.stamp + t_rel
        ref_time = float(times.max())
        if self.slam is None:
            self.mount = pose_matrix(*scan.mount)
            self.slam = LidarOdometry(
                self.config.agent.slam, start_pose=self.start_pose, mount=self.mount
            )
            self.grid = OccupancyGrid(mapping_config(self.config, self.model, scan.mount[2]))
            if self.grid.config.prior_map is not None:  # known-map mode
                apply_prior_map(self.grid, self.grid.config.prior_map)
            if self.resume is not None:  # a rejoining agent's last published map
                apply_map_state(
                    self.grid,
                    unpack_layer(self.resume.state, self.resume.shape),
                    origin=np.asarray(self.resume.origin, dtype=float),
                    resolution=self.resume.resolution,
                )
                self.resume = None
            self.last_ref_time = 0.0  # the start pose is the pose at sim time 0

        # Wheel motion since the previous scan's reference time
        last_ref = self.last_ref_time
        assert last_ref is not None  # set with the first scan
        prev = self.odom.pose_at(last_ref)
        now = self.odom.pose_at(ref_time)
        wheel_delta = (
            np.linalg.inv(prev) @ now if prev is not None and now is not None else np.eye(4)
        )
        dt = ref_time - last_ref if last_ref else None

        # Lidar odometry
        t0, c0 = time.perf_counter(), time.thread_time()
        gravity = self.gravity.up_between(last_ref, ref_time)
        result = self.slam.update(pts, times, wheel_delta, dt=dt or None, gravity=gravity)
        t1, c1 = time.perf_counter(), time.thread_time()

        # Mapping at the new pose (deskewed points, sensor origin)
        pose = result.pose_base_map
        if len(result.points_base):
            pts_map = result.points_base @ pose[:3, :3].T + pose[:3, 3]
            origin = (pose @ self.mount)[:3, 3]
            assert self.grid is not None
            body = teammates.contains(pts_map) if teammates else None
            if "lidar" in self.sources and (body is None or not body.any()):
                self.grid.integrate(pts_map, origin)
                self.map_version += 1
                assert self.grid.last_classes is not None
                classes = self.grid.last_classes
            elif "lidar" in self.sources:
                assert body is not None
                self.grid.integrate(pts_map[~body], origin)
                self.map_version += 1
                self.times.teammate_points += int(body.sum())
                classes = self.grid.classify(pts_map, origin)  # the planner still sees them
            else:  # the local planner still avoids what the lidar sees
                classes = self.grid.classify(pts_map, origin)
            self.mapped = MappedScan(result.points_base, pts_map, origin, classes)
        t2, c2 = time.perf_counter(), time.thread_time()

        self.times.icp_ms += (t1 - t0) * 1e3
        self.times.mapping_ms += (t2 - t1) * 1e3
        self.times.icp_cpu_ms += (c1 - c0) * 1e3
        self.times.mapping_cpu_ms += (c2 - c1) * 1e3
        self.times.scans += 1
        self.times.fallbacks += result.status == "wheel_fallback"
        self.times.held += result.held > 0
        if result.cause:
            causes = self.times.fallback_causes
            causes[result.cause] = causes.get(result.cause, 0) + 1
        self.last_ref_time = ref_time
        self.last_result = result
        return result

    def add_depth(self, msg: Depth, teammates: TeammateDiscs | None = None) -> bool:
        """Map a depth image (mapping source ``camera``) from where the camera was at its
        stamp: the latest SLAM pose moved on by the wheels since that pose's scan, leaving out
        the pixels inside ``teammates``. False when it is not mapped: the camera is no source,
        or no scan has anchored the map yet."""
        if "camera" not in self.sources or self.grid is None or self.last_ref_time is None:
            return False
        t0, c0 = time.perf_counter(), time.thread_time()
        # The base at the image's stamp, then the camera on its mount
        prev = self.odom.pose_at(self.last_ref_time)
        now = self.odom.pose_at(msg.stamp)
        base = self.pose if prev is None or now is None else self.pose @ np.linalg.inv(prev) @ now
        camera = base @ pose_matrix(*msg.mount)
        pts, no_return, limits = camera_points(
            self.grid.config, msg.depth, fx=msg.fx, fy=msg.fy, cx=msg.cx, cy=msg.cy,
            camera_map=camera, sensor_height_m=self.model.spawn_z_m + msg.mount[2],
        )  # fmt: skip
        if teammates:
            body = teammates.contains(pts) & ~no_return
            if body.any():
                pts, no_return = pts[~body], no_return[~body]
                self.times.teammate_points += int(body.sum())
        self.grid.integrate(pts, camera[:3, 3], no_return=no_return, source=limits)
        self.map_version += 1
        self.times.depth_images += 1
        self.times.depth_ms += (time.perf_counter() - t0) * 1e3
        self.times.depth_cpu_ms += (time.thread_time() - c0) * 1e3
        return True
