"""Lidar odometry: KISS-ICP seeded by wheel odometry, falling back on it when ICP is blind.

KISS-ICP predicts each pose with a constant-velocity model (``last_pose @ last_delta``). A
ground robot has something better: the wheel odometry of the very interval the scan covers.
``LidarOdometry`` composes a ``kiss_icp.KissICP`` and drives its own components (preprocessor
with deskew, voxelization, adaptive threshold, registration, voxel-hash local map) with that
prediction instead, so the local map and the adaptive threshold stay KISS-ICP's own.

Frames: KISS-ICP runs in the sensor frame; its "world" is our map frame, anchored at the
robot's known start pose, so ``KissICP.last_pose`` is the sensor pose in the map. The base
pose is ``sensor_pose @ inv(mount)``.

Gravity: with an IMU, each scan's pose (ICP's or the wheel fallback's) is turned a little
toward the accelerometer's up direction before it enters the local map (``slam/gravity.py``),
so roll and pitch cannot drift on slopes, nor height with them. The map and the threshold stay
consistent: the corrected pose is the one the scan is inserted at and the next one starts from.

Timing: KISS-ICP deskews every point to the sensor frame at the *latest* point of the sweep
(normalised stamp 1), so that is the instant each returned pose refers to (``result.time``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, TypeGuard

import numpy as np
from kiss_icp.kiss_icp import KissICP

from robot_agent.slam.degeneracy import (
    describe_direction,
    estimate_normals,
    hold_weak,
    planar_information,
    weak_directions,
)
from robot_agent.slam.deskew import deskew
from robot_agent.slam.gravity import GravityObservation, level_toward, tilt_error
from robot_agent.slam.kiss_config import to_kiss_config
from robot_agent.slam.se3 import is_rigid, se3_inv, se3_orthonormalize, se3_scale, so3_log
from usar_swarm.base.config.slam import SlamConfig

Status = Literal["init", "icp", "wheel_fallback"]
FallbackCause = Literal["", "few_points", "degenerate", "disagreement"]


@dataclass(frozen=True)
class OdometryResult:
    """What one scan did to the pose estimate."""

    pose_base_map: np.ndarray
    """4x4 base pose in the map frame at sweep time ``time``."""
    status: Status
    n_points: int
    """ICP points after voxelization (KISS-ICP's ``source``)."""
    degenerate: bool
    """The scan could not constrain the pose (few points, no geometry, ICP disagreed)."""
    reason: str
    time: float
    """Sweep time (the clock of ``times``) the pose refers to: the latest point's."""
    points_base: np.ndarray
    """Range-filtered, deskewed points in the base frame at ``time``, for the mapper."""
    planar_information: float | None = None
    """Smallest eigenvalue of the (x, y, yaw) point-to-plane information; None if unchecked."""
    sigma_m: float | None = None
    """KISS-ICP's adaptive threshold used for this scan (None if ICP did not run)."""
    tilt_error_rad: float | None = None
    """Angle between the scan's pose and gravity before levelling; None if not levelled."""
    cause: FallbackCause = ""
    """Why ICP was not used (a wheel fallback), in one word; empty otherwise."""
    held: int = 0
    """Directions of (x, y, yaw) the scan left free, kept at the wheels' prediction (ICP)."""


class LidarOdometry:
    """Wheel-seeded KISS-ICP for one robot; pure computation over numpy arrays."""

    def __init__(self, cfg: SlamConfig, *, start_pose: np.ndarray, mount: np.ndarray) -> None:
        """``start_pose``: base in map at the first scan; ``mount``: sensor in base (4x4)."""
        for name, t in (("start_pose", start_pose), ("mount", mount)):
            if not is_rigid(t):
                raise ValueError(f"{name} must be a rigid 4x4 transform")
        self.cfg = cfg
        self._mount = np.asarray(mount, dtype=np.float64).copy()
        self._mount_inv = se3_inv(self._mount)
        # A mount that does not turn the sensor moves points by its offset alone: ``p @ I.T``
        # is ``p`` but for the sign of a zero coordinate (x * 1 and y * 0 are exact, and a sum
        # with zeros is the non-zero term), which adding an offset of +0 or more settles the
        # same way in both; an offset of -0 could keep the sign, so it takes the product
        rot, shift = self._mount[:3, :3], self._mount[:3, 3]
        self._shift_only = bool(
            np.array_equal(rot, np.eye(3)) and not np.any((shift == 0.0) & np.signbit(shift))
        )
        self._kiss = KissICP(to_kiss_config(cfg))
        self._kiss.last_pose = np.asarray(start_pose, dtype=np.float64) @ self._mount
        self._kiss.last_delta = np.eye(4)
        self._first = True

    @property
    def pose(self) -> np.ndarray:
        """Current base pose in the map frame."""
        return self._kiss.last_pose @ self._mount_inv

    @property
    def sensor_pose(self) -> np.ndarray:
        """Current sensor pose in the map frame (KISS-ICP's ``last_pose``)."""
        return self._kiss.last_pose.copy()

    def local_map_points(self) -> np.ndarray:
        """Points of KISS-ICP's local voxel map, in the map frame."""
        return self._kiss.local_map.point_cloud()

    def update(
        self,
        points_sensor: np.ndarray,
        times: np.ndarray,
        wheel_delta: np.ndarray,
        *,
        dt: float | None = None,
        gravity: GravityObservation | None = None,
    ) -> OdometryResult:
        """Register one sweep.

        ``points_sensor`` [N, 3] in the sensor frame at each point's firing time ``times`` [N]
        (seconds within the sweep); ``wheel_delta`` the base motion since the previous scan
        (since ``start_pose`` for the first one) over ``dt`` seconds (default: the scan
        period), which both seeds ICP and deskews the sweep. ``gravity``: the IMU's up
        direction over the sweep, to level the pose with (None: no IMU, no levelling).
        """
        points, times = self._validate(points_sensor, times, wheel_delta)
        dt = self.cfg.scan_period_s if dt is None else float(dt)
        if dt <= 0.0:
            raise ValueError("dt must be positive")

        # Predict the sensor pose from wheel odometry
        delta_sensor = self._mount_inv @ wheel_delta @ self._mount
        prediction = self._kiss.last_pose @ delta_sensor

        # Apply motion compensation (KISS-ICP's preprocessor, also range filtering)
        frame, t_ref = self._deskew(points, times, delta_sensor, dt)

        # Voxelize
        source, frame_down = self._kiss.voxelize(frame)
        if source.shape[0] < self.cfg.min_points and self.cfg.fine_source_on_few_points:
            # Few points at ICP's voxel (a small room): register the map's finer ones instead
            source = frame_down
        n_points = int(source.shape[0])
        points_base = self._to_base(frame)

        tilt: dict[str, float] = {}

        def level(pose: np.ndarray) -> np.ndarray:
            """The pose turned toward gravity (a no-op without a usable observation)."""
            if not self._gravity_usable(gravity):
                return pose
            base = pose @ self._mount_inv
            tilt["tilt_error_rad"] = tilt_error(base, gravity.up_base)
            base = level_toward(
                base,
                gravity.up_base,
                gain=self.cfg.gravity_gain,
                max_step_rad=self.cfg.gravity_max_step_rad,
            )
            return base @ self._mount

        def result(
            status: Status, reason: str, cause: FallbackCause = "", held: int = 0, **kw: float
        ) -> OdometryResult:
            kw = {**tilt, **kw}
            return OdometryResult(
                cause=cause,
                held=held,
                pose_base_map=self.pose,
                status=status,
                n_points=n_points,
                degenerate=status == "wheel_fallback",
                reason=reason,
                time=t_ref,
                points_base=points_base,
                **kw,
            )

        # First scan (or an empty local map): anchor the map at the predicted pose
        if self._first or self._kiss.local_map.empty():
            self._commit(prediction, frame_down, deviation=None, insert=True)
            self._first = False
            return result("init", "map anchored at the start pose")

        # Degeneracy before ICP: too few points, or geometry that leaves a direction free
        if n_points < self.cfg.min_points:
            self._fallback(level(prediction), frame_down)
            return result(
                "wheel_fallback",
                f"too few points: {n_points} < {self.cfg.min_points}",
                "few_points",
            )
        normals, planar = estimate_normals(
            source, frame_down, k=self.cfg.normal_neighbors, max_planarity=self.cfg.max_planarity
        )
        info = planar_information(self._to_base(source), normals @ self._mount[:3, :3].T, planar)
        weak = weak_directions(info, self.cfg.min_planar_information)
        if weak.shape[1] == 3 or (weak.shape[1] and self.cfg.degenerate_policy == "fallback"):
            self._fallback(level(prediction), frame_down)
            return result(
                "wheel_fallback",
                f"degenerate geometry: {describe_direction(info.weakest_direction)} "
                f"unconstrained (information {info.min_eigenvalue:.4f} < "
                f"{self.cfg.min_planar_information})",
                "degenerate",
                planar_information=info.min_eigenvalue,
            )

        # Run ICP from the wheel-odometry prediction
        sigma = float(self._kiss.adaptive_threshold.get_threshold())
        new_pose = self._kiss.registration.align_points_to_map(
            points=source,
            voxel_map=self._kiss.local_map,
            initial_guess=prediction,
            max_correspondance_distance=3.0 * sigma,
            kernel=sigma,
        )

        # Check ICP against wheel odometry (in the base frame): a jump means ICP failed
        deviation = se3_inv(prediction) @ new_pose
        bad = self._disagreement(deviation)
        if bad:
            self._fallback(level(prediction), frame_down)
            return result(
                "wheel_fallback",
                bad,
                "disagreement",
                planar_information=info.min_eigenvalue,
                sigma_m=sigma,
            )

        # Hold what the scan cannot see to the wheels: ICP's correction only where it is fixed
        reason = "registered"
        if weak.shape[1]:
            deviation = self._mount_inv @ hold_weak(self._mount @ deviation @ self._mount_inv, weak)
            deviation = deviation @ self._mount
            new_pose = se3_orthonormalize(prediction @ deviation)
            reason = (
                f"registered; {describe_direction(info.weakest_direction)} held to wheel "
                f"odometry (information {info.min_eigenvalue:.4f} < "
                f"{self.cfg.min_planar_information})"
            )

        # Level with gravity, then update: threshold, local map, delta, and the last pose
        self._commit(level(new_pose), frame_down, deviation=deviation, insert=True)
        return result(
            "icp",
            reason,
            held=weak.shape[1],
            planar_information=info.min_eigenvalue,
            sigma_m=sigma,
        )

    # ------------------------------------------------------------------ steps

    def _validate(
        self, points: np.ndarray, times: np.ndarray, wheel_delta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        points = np.asarray(points, dtype=np.float64)
        times = np.asarray(times, dtype=np.float64).ravel()
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points_sensor must be [N, 3], got {points.shape}")
        if times.shape[0] != points.shape[0]:
            raise ValueError(f"times has {times.shape[0]} entries for {points.shape[0]} points")
        if not is_rigid(wheel_delta, atol=1e-5):
            raise ValueError("wheel_delta must be a finite rigid 4x4 transform")
        # NaN/inf points or stamps would abort inside the C++ core: drop them here (one
        # pass over the whole arrays finds a sweep without any, which needs no copy)
        if np.isfinite(points).all() and np.isfinite(times).all():
            return np.ascontiguousarray(points), times
        keep = np.isfinite(points).all(axis=1) & np.isfinite(times)
        return np.ascontiguousarray(points[keep]), times[keep]

    def _deskew(
        self, points: np.ndarray, times: np.ndarray, delta_sensor: np.ndarray, dt: float
    ) -> tuple[np.ndarray, float]:
        """Points in the sensor frame at the latest stamp, and that stamp.

        KISS-ICP normalises the stamps to [0, 1] by their own min and max, then moves a point
        stamped ``s`` by ``exp((s - 1) log(motion))``: ``motion`` must be the motion over the
        span the stamps cover, not over the whole scan period, hence the scaling.
        """
        if points.shape[0] == 0:
            return np.empty((0, 3)), 0.0
        t0, t1 = float(times.min()), float(times.max())
        span = t1 - t0
        if not self.cfg.deskew or span <= 1e-9:
            # Sophus aborts the process on a zero span (0/0 stamps): do not deskew then.
            frame = self._kiss.preprocessor.preprocess(points, np.empty(0), np.eye(4))
            return frame.reshape(-1, 3), (t1 if self.cfg.deskew else 0.5 * (t0 + t1))
        motion = se3_scale(delta_sensor, span / dt)
        # KISS-ICP's preprocessor to the bit, with one SE(3) exponential per column's stamp
        # instead of one per point (``slam/deskew.py``)
        data = self._kiss.config.data
        frame = deskew(points, np.ascontiguousarray(times), motion, data.min_range, data.max_range)
        return frame, t1

    def _gravity_usable(self, gravity: GravityObservation | None) -> TypeGuard[GravityObservation]:
        """An IMU reading to level with: levelling on, samples in it, no unexplained motion."""
        return (
            gravity is not None
            and self.cfg.gravity_gain > 0.0
            and gravity.samples > 0
            and gravity.dynamic_mps2 <= self.cfg.gravity_max_dynamic_mps2
        )

    def _disagreement(self, deviation_sensor: np.ndarray) -> str:
        """Why ICP's delta cannot be right, or '' if it agrees with wheel odometry."""
        dev = self._mount @ deviation_sensor @ self._mount_inv
        if not np.all(np.isfinite(dev)):
            return "ICP returned a non-finite pose"
        dist = float(np.linalg.norm(dev[:3, 3]))
        ang = float(np.linalg.norm(so3_log(dev[:3, :3])))  # the rotation part of se3_log
        if dist > self.cfg.max_wheel_disagreement_m:
            return (
                f"ICP disagrees with wheel odometry by {dist:.2f} m "
                f"(> {self.cfg.max_wheel_disagreement_m} m)"
            )
        if ang > self.cfg.max_wheel_disagreement_rad:
            return (
                f"ICP disagrees with wheel odometry by {ang:.2f} rad "
                f"(> {self.cfg.max_wheel_disagreement_rad} rad)"
            )
        return ""

    def _fallback(self, prediction: np.ndarray, frame_down: np.ndarray) -> None:
        """Take the wheel prediction; the threshold learns nothing from a scan ICP skipped."""
        self._commit(prediction, frame_down, deviation=None, insert=self.cfg.map_on_fallback)

    def _commit(
        self,
        new_pose: np.ndarray,
        frame_down: np.ndarray,
        *,
        deviation: np.ndarray | None,
        insert: bool,
    ) -> None:
        if deviation is not None:
            self._kiss.adaptive_threshold.update_model_deviation(deviation)
        if insert and frame_down.shape[0] > 0:
            self._kiss.local_map.update(frame_down, new_pose)
        self._kiss.last_delta = se3_inv(self._kiss.last_pose) @ new_pose
        self._kiss.last_pose = new_pose

    def _to_base(self, points_sensor: np.ndarray) -> np.ndarray:
        """Sensor-frame points (finite) in the base frame."""
        if self._shift_only:
            return points_sensor + self._mount[:3, 3]
        return points_sensor @ self._mount[:3, :3].T + self._mount[:3, 3]
