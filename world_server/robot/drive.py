"""Skid-steer drive: command shaping (limits, ramp, watchdog) and wheel-speed kinematics.

Pure code. A skid-steer robot turns by dragging its wheels sideways, so its yaw rate for a
given left/right speed difference is lower than a differential drive's. The usual fix,
used here both to drive and to integrate odometry, is an effective track
``track_m * skid_factor`` in place of the geometric one.
"""

from __future__ import annotations

from dataclasses import dataclass

from usar_swarm.base.config.models import RobotModelConfig


def ramp_toward(current: float, target: float, max_step: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_step``."""
    delta = target - current
    if delta > max_step:
        return current + max_step
    if delta < -max_step:
        return current - max_step
    return target


def clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


@dataclass(frozen=True)
class SkidSteerKinematics:
    """Body twist <-> wheel angular speeds for a robot with one speed per side."""

    wheel_radius_m: float
    effective_track_m: float

    @classmethod
    def for_model(cls, model: RobotModelConfig) -> SkidSteerKinematics:
        """The model's wheels with the effective track ``track_m * skid_factor``."""
        return cls(
            wheel_radius_m=model.wheel_radius_m,
            effective_track_m=model.track_m * model.skid_factor,
        )

    def wheel_speeds(self, v: float, w: float) -> tuple[float, float]:
        """(left, right) wheel angular speeds in rad/s for forward speed ``v``, yaw rate ``w``."""
        half = 0.5 * self.effective_track_m * w
        return (v - half) / self.wheel_radius_m, (v + half) / self.wheel_radius_m

    def body_twist(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """(v, w) from (left, right) wheel angular speeds; the inverse of ``wheel_speeds``."""
        vl, vr = left_rad_s * self.wheel_radius_m, right_rad_s * self.wheel_radius_m
        return 0.5 * (vl + vr), (vr - vl) / self.effective_track_m


@dataclass
class CommandShaper:
    """Turns the latest (v, w) command into the twist the wheels are asked for this step.

    The command is clamped to the speed limits, a command older than ``watchdog_s`` counts
    as zero (a robot that hears nothing stops), and the output approaches the command no
    faster than the acceleration limits allow, as a real motor controller would.
    """

    max_speed_mps: float
    max_yaw_rate_rps: float
    max_accel_mps2: float
    max_yaw_accel_rps2: float
    watchdog_s: float
    command: tuple[float, float] = (0.0, 0.0)
    command_stamp: float = float("-inf")
    v: float = 0.0
    w: float = 0.0

    def set_command(self, v: float, w: float, stamp: float) -> None:
        self.command = (float(v), float(w))
        self.command_stamp = float(stamp)

    def stale(self, now: float) -> bool:
        return now - self.command_stamp > self.watchdog_s

    def step(self, dt: float, now: float) -> tuple[float, float]:
        """Advance by ``dt`` at time ``now``; returns the shaped (v, w)."""
        # Watchdog: an old command means stop
        v_cmd, w_cmd = (0.0, 0.0) if self.stale(now) else self.command
        # Clamp to the speed limits
        v_cmd = clamp(v_cmd, self.max_speed_mps)
        w_cmd = clamp(w_cmd, self.max_yaw_rate_rps)
        # Ramp within the acceleration limits
        self.v = ramp_toward(self.v, v_cmd, self.max_accel_mps2 * dt)
        self.w = ramp_toward(self.w, w_cmd, self.max_yaw_accel_rps2 * dt)
        return self.v, self.w

    def reset(self) -> None:
        self.command, self.command_stamp, self.v, self.w = (0.0, 0.0), float("-inf"), 0.0, 0.0
