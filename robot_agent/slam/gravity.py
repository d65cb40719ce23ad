"""Gravity as an absolute attitude reference: the up direction from the IMU's accelerometer.

Lidar odometry knows roll and pitch only relative to its own map, so on hills their errors
accumulate, and every 0.01 rad of pitch error becomes 1 cm of height error per metre driven
(the wheel prediction moves the robot along its tilted x axis). Real ground robots level their
SLAM with gravity: an accelerometer at rest reads +g along "up" in its own frame whatever the
map thinks. A moving robot also feels its own acceleration, but a ground robot knows most of it
from its wheels: dv/dt forward and v * w sideways (centripetal). Averaged over one sweep and
with that removed, what is left is the up direction in the base frame, drift-free and noisy;
``level_toward`` then pulls the ICP attitude toward it with a small gain (a complementary
filter): ICP keeps the short-term shape, gravity removes the slow drift. Yaw is untouched,
since gravity says nothing about it.

The mean over a sweep describes the middle of the sweep, the pose its end: on a ridge taken
at 1 m/s the pitch turns 0.3 rad/s, 0.9 degrees in those 50 ms, so the mean up is carried to
the end of the window with the gyro. (The ICP prior stays the wheels' yaw-only motion: the
gyro's rotation as the prior does no better on sloped scenes.)

The IMU frame is the base frame (the world's ``ImuModel`` measures in it).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from robot_agent.slam.se3 import so3_exp

STANDARD_GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class GravityObservation:
    """The mean up direction over a time window, in the base frame."""

    up_base: np.ndarray
    """Unit vector (3,): opposite to gravity, in the base frame."""
    samples: int
    """IMU samples averaged."""
    dynamic_mps2: float
    """How far the corrected specific force is from 1 g: acceleration the wheels did not see."""


class GravityEstimator:
    """IMU accelerometer and wheel-speed samples by time; the mean up direction on request.

    Pure bookkeeping over numbers from messages; keeps only ``horizon_s`` of history.
    """

    def __init__(
        self, *, horizon_s: float = 2.0, gravity_mps2: float = STANDARD_GRAVITY_MPS2
    ) -> None:
        self.horizon_s = horizon_s
        self.gravity_mps2 = gravity_mps2
        self._imu_t: list[float] = []
        self._accel: list[np.ndarray] = []
        self._gyro: list[np.ndarray] = []
        self._wheel_t: list[float] = []
        self._vw: list[tuple[float, float]] = []

    def add_imu(self, stamp: float, accel: np.ndarray, gyro: np.ndarray | None = None) -> None:
        """One sample: specific force (m/s^2) and angular velocity (rad/s), base frame."""
        a = np.asarray(accel, dtype=np.float64).reshape(3)
        g = np.zeros(3) if gyro is None else np.asarray(gyro, dtype=np.float64).reshape(3)
        finite = np.all(np.isfinite(a)) and np.all(np.isfinite(g))
        if not finite or (self._imu_t and stamp <= self._imu_t[-1]):
            return
        self._imu_t.append(float(stamp))
        self._accel.append(a)
        self._gyro.append(g)
        cut = bisect.bisect_left(self._imu_t, stamp - self.horizon_s)
        if cut > 0:
            del self._imu_t[:cut], self._accel[:cut], self._gyro[:cut]

    def add_wheel(self, stamp: float, v: float, w: float) -> None:
        """One wheel-odometry twist: forward speed (m/s) and yaw rate (rad/s)."""
        if not (math.isfinite(v) and math.isfinite(w)) or (
            self._wheel_t and stamp <= self._wheel_t[-1]
        ):
            return
        self._wheel_t.append(float(stamp))
        self._vw.append((float(v), float(w)))
        cut = bisect.bisect_left(self._wheel_t, stamp - self.horizon_s)
        if cut > 0:
            del self._wheel_t[:cut], self._vw[:cut]

    def up_between(self, t0: float, t1: float) -> GravityObservation | None:
        """Mean up direction over [t0, t1], or None without IMU samples in it."""
        i0, i1 = bisect.bisect_left(self._imu_t, t0), bisect.bisect_right(self._imu_t, t1)
        if i1 <= i0:
            return None
        force = np.mean(self._accel[i0:i1], axis=0)
        # Remove the acceleration the wheels account for: the mean of dv/dt over the window is
        # the change of v over it; the centripetal part is the mean of v * w, to the left.
        force = force - self._wheel_acceleration(t0, t1)
        norm = float(np.linalg.norm(force))
        if norm < 1e-6:
            return None
        # Carry the mean (it describes the window's mean time) to the end of the window
        lag = t1 - float(np.mean(self._imu_t[i0:i1]))
        turn = so3_exp(np.mean(self._gyro[i0:i1], axis=0) * lag)
        return GravityObservation(
            up_base=turn.T @ (force / norm),
            samples=i1 - i0,
            dynamic_mps2=abs(norm - self.gravity_mps2),
        )

    def _wheel_acceleration(self, t0: float, t1: float) -> np.ndarray:
        if len(self._wheel_t) < 2 or t1 <= t0:
            return np.zeros(3)
        v0, _ = self._twist_at(t0)
        v1, _ = self._twist_at(t1)
        j0 = bisect.bisect_left(self._wheel_t, t0)
        j1 = bisect.bisect_right(self._wheel_t, t1)
        inside = self._vw[j0:j1] or [self._twist_at(0.5 * (t0 + t1))]
        centripetal = float(np.mean([v * w for v, w in inside]))
        return np.array([(v1 - v0) / (t1 - t0), centripetal, 0.0])

    def _twist_at(self, t: float) -> tuple[float, float]:
        """Wheel twist at ``t``, linearly interpolated, clamped to the buffer's ends."""
        i = bisect.bisect_left(self._wheel_t, t)
        if i <= 0:
            return self._vw[0]
        if i >= len(self._wheel_t):
            return self._vw[-1]
        ta, tb = self._wheel_t[i - 1], self._wheel_t[i]
        a = (t - ta) / (tb - ta)
        (va, wa), (vb, wb) = self._vw[i - 1], self._vw[i]
        return va + a * (vb - va), wa + a * (wb - wa)


def tilt_error(pose: np.ndarray, up_base: np.ndarray) -> float:
    """Angle (rad) between the pose's idea of up and the measured one."""
    up_map = pose[:3, :3] @ up_base
    return float(math.atan2(np.linalg.norm(np.cross(up_map, (0.0, 0.0, 1.0))), up_map[2]))


def level_toward(
    pose: np.ndarray, up_base: np.ndarray, *, gain: float, max_step_rad: float
) -> np.ndarray:
    """``pose`` with its orientation turned a ``gain`` share of the way to the measured up.

    The turn is about a horizontal axis through the base origin (the smallest rotation that
    brings the pose's up toward ``up_base``), so heading and position stay as ICP found them;
    ``max_step_rad`` caps one step, so a bad sample cannot throw the map.
    """
    up_map = pose[:3, :3] @ np.asarray(up_base, dtype=np.float64)
    axis = np.cross(up_map, (0.0, 0.0, 1.0))
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(up_map[2]))
    if s < 1e-12 or angle <= 0.0:
        return pose.copy()
    step = min(gain * angle, max_step_rad)
    out = pose.copy()
    out[:3, :3] = so3_exp(axis / s * step) @ pose[:3, :3]
    return out
