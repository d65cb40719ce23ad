"""Wheel odometry: wheel encoder speeds integrated into a planar pose, with slip noise.

Pure code over floats and a seeded numpy Generator. The robot reports its measured wheel
speeds; this turns them into what a real odometry node would publish, in an odom frame that
starts at zero. It uses the same skid-steer model as the drive (effective track), so its
only errors are the ones real odometry has: the model's mismatch with how the wheels
actually slipped, plus the noise below.

Noise is time-correlated rather than white, so that the drift does not depend on the update
rate (white noise at 50 Hz would average away): a first-order Gauss-Markov slip factor,
common to both sides (wheels slipping on the ground scale v and w together), with stationary
std ``slip_std``; and an additive yaw-rate error with stationary std ``yaw_rate_noise_std_rps``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from usar_swarm.base.config.models import OdomConfig, RobotModelConfig
from world_server.robot.drive import SkidSteerKinematics


class OdomEstimate(NamedTuple):
    """Pose and twist in the odom frame; unpacks as ``x, y, yaw, v, w``."""

    x: float
    y: float
    yaw: float
    v: float
    w: float


class GaussMarkov:
    """Scalar first-order Gauss-Markov process with stationary std ``std`` and time ``tau_s``."""

    def __init__(self, std: float, tau_s: float, rng: np.random.Generator) -> None:
        self.std, self.tau_s, self.rng = std, tau_s, rng
        self.value = float(rng.normal(0.0, std)) if std > 0 else 0.0

    def step(self, dt: float) -> float:
        if self.std > 0:
            a = math.exp(-dt / self.tau_s)
            self.value = a * self.value + math.sqrt(1.0 - a * a) * self.std * self.rng.normal()
        return self.value


class WheelOdometry:
    """Integrates (left, right) wheel angular speeds into (x, y, yaw, v, w)."""

    def __init__(
        self,
        config: OdomConfig,
        kinematics: SkidSteerKinematics | RobotModelConfig,
        *,
        rng: np.random.Generator,
        correlation_s: float = 1.0,
    ) -> None:
        if isinstance(kinematics, RobotModelConfig):
            kinematics = SkidSteerKinematics.for_model(kinematics)
        self.kinematics = kinematics
        self._slip = GaussMarkov(config.slip_std, correlation_s, rng)
        self._yaw_err = GaussMarkov(config.yaw_rate_noise_std_rps, correlation_s, rng)
        self.x = self.y = self.yaw = self.v = self.w = 0.0

    def reset(self) -> None:
        self.x = self.y = self.yaw = self.v = self.w = 0.0

    def update(self, left_rad_s: float, right_rad_s: float, dt: float) -> OdomEstimate:
        """Advance by ``dt`` with the wheel speeds measured over it; returns the new estimate."""
        # Body twist from the wheels, corrupted by slip and yaw-rate error
        v, w = self.kinematics.body_twist(left_rad_s, right_rad_s)
        scale = 1.0 + self._slip.step(dt)
        v, w = v * scale, w * scale + self._yaw_err.step(dt)
        # Integrate at the mid-step heading
        mid = self.yaw + 0.5 * w * dt
        self.x += v * math.cos(mid) * dt
        self.y += v * math.sin(mid) * dt
        self.yaw = math.remainder(self.yaw + w * dt, math.tau)
        self.v, self.w = v, w
        return self.estimate()

    def estimate(self) -> OdomEstimate:
        return OdomEstimate(self.x, self.y, self.yaw, self.v, self.w)
