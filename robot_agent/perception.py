"""Perception of one robot: wheel odometry buffer, KISS-ICP lidar odometry, occupancy mapping.

Pure computation over decoded messages (no Zenoh): the agent feeds it odometry and scans and
reads back the pose estimate and the grid, so it can be tested and benchmarked alone.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot_agent.mapping import OccupancyGrid
from robot_agent.slam import LidarOdometry
from robot_agent.slam.gravity import GravityEstimator
from robot_agent.slam.odometry import OdometryResult
from usar_swarm.base.config import Config
from usar_swarm.base.config.mapping import MappingConfig
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.geometry import planar_pose_matrix, pose_matrix, scan_to_points
from usar_swarm.base.messages import Imu, Odom, Scan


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

    def as_dict(self) -> dict[str, float]:
        n = max(self.scans, 1)
        return {
            "scans": self.scans,
            "fallbacks": self.fallbacks,
            "icp_ms_per_scan": round(self.icp_ms / n, 3),
            "mapping_ms_per_scan": round(self.mapping_ms / n, 3),
            "icp_cpu_ms_per_scan": round(self.icp_cpu_ms / n, 3),
            "mapping_cpu_ms_per_scan": round(self.mapping_cpu_ms / n, 3),
        }


def mapping_config(config: Config, model: RobotModelConfig, mount_z: float) -> MappingConfig:
    """The robot's mapper config: the world's bounds, its limits, the user's overrides.

    The agent receives the effective config with every field written out, so "set by the
    user" means "differs from the default" here.
    """
    defaults = MappingConfig().model_dump()
    overrides = {k: v for k, v in config.agent.mapping.model_dump().items() if v != defaults[k]}
    # In its own frame a robot's map reaches a world side from its start, wherever that is
    world = config.world
    if config.robots.own_frames:
        w, h = world.size_m
        world = world.model_copy(update={"size_m": (2 * w, 2 * h)})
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
    from robot_agent.mapping.grid import GridGeometry
    from usar_swarm.base.metrics.coverage import resample_nearest

    ros = load_map_server(Path(yaml_path))
    src = GridGeometry(ros.origin[:2], ros.resolution, (ros.height, ros.width))
    grid.ensure_covers(src.bounds)
    state = resample_nearest(
        ros.state(),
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

    def __init__(self, config: Config, model: RobotModelConfig, start_pose: np.ndarray) -> None:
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

    @property
    def pose(self) -> np.ndarray:
        """Latest base pose estimate in the map frame (the start pose before any scan)."""
        return self.last_result.pose_base_map if self.last_result is not None else self.start_pose

    def add_odom(self, msg: Odom) -> None:
        self.odom.add(msg)
        self.gravity.add_wheel(msg.stamp, msg.v, msg.w)

    def add_imu(self, msg: Imu) -> None:
        """Accelerometer samples level the SLAM pose with gravity (none: no levelling)."""
        self.gravity.add_imu(msg.stamp, msg.accel, msg.gyro)

    def add_scan(self, scan: Scan) -> OdometryResult | None:
        """Register the scan (KISS-ICP seeded by wheel odometry), then map it."""
        self.mapped = None  # until this scan is mapped
        # Points and their absolute firing times
        pts, _, t_rel = scan_to_points(scan.ranges, scan.elevation, scan.azimuth, scan.col_time)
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
            self.grid.integrate(pts_map, origin)
            self.map_version += 1
            assert self.grid.last_classes is not None
            self.mapped = MappedScan(result.points_base, pts_map, origin, self.grid.last_classes)
        t2, c2 = time.perf_counter(), time.thread_time()

        self.times.icp_ms += (t1 - t0) * 1e3
        self.times.mapping_ms += (t2 - t1) * 1e3
        self.times.icp_cpu_ms += (c1 - c0) * 1e3
        self.times.mapping_cpu_ms += (c2 - c1) * 1e3
        self.times.scans += 1
        self.times.fallbacks += result.status == "wheel_fallback"
        self.last_ref_time = ref_time
        self.last_result = result
        return result
