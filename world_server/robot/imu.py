"""IMU model: gyro and accelerometer readings from the true base motion.

Pure code. Each sensor reads truth + a bias + white noise. The bias is a constant per axis
drawn once from N(0, bias_std) when the IMU is made (a turn-on bias, the dominant error of a
MEMS IMU over a run of minutes); the noise std is per sample. The accelerometer measures
specific force, the acceleration minus gravity, in the body frame: at rest it reads +g up.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from usar_swarm.base.config.models import ImuConfig

GRAVITY = np.array([0.0, 0.0, -9.81])


class ImuReading(NamedTuple):
    """One sample; unpacks as ``gyro, accel``."""

    gyro: np.ndarray
    """Angular velocity in the body frame, rad/s (3,)."""
    accel: np.ndarray
    """Specific force in the body frame, m/s^2 (3,)."""


class ImuModel:
    """Seeded IMU noise model; ``measure`` is called once per IMU sample."""

    def __init__(
        self,
        config: ImuConfig,
        *,
        rng: np.random.Generator,
        gravity: np.ndarray = GRAVITY,
    ) -> None:
        self.config = config
        self.rng = rng
        self.gravity = np.asarray(gravity, dtype=float)
        self.gyro_bias = rng.normal(0.0, config.gyro_bias_std_rps, 3)
        self.accel_bias = rng.normal(0.0, config.accel_bias_std_mps2, 3)

    def measure(
        self,
        *,
        rotation: np.ndarray,
        angular_velocity_world: np.ndarray,
        linear_acceleration_world: np.ndarray,
    ) -> ImuReading:
        """One reading; ``rotation`` is world <- body, the other inputs are world-frame truth."""
        cfg = self.config
        # Rotate the truth into the body frame
        omega = rotation.T @ np.asarray(angular_velocity_world, dtype=float)
        force = rotation.T @ (np.asarray(linear_acceleration_world, dtype=float) - self.gravity)
        # Add bias and white noise
        gyro = omega + self.gyro_bias + self.rng.normal(0.0, cfg.gyro_noise_std_rps, 3)
        accel = force + self.accel_bias + self.rng.normal(0.0, cfg.accel_noise_std_mps2, 3)
        return ImuReading(gyro=gyro, accel=accel)
