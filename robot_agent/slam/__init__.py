"""Lidar odometry for one robot: KISS-ICP seeded by wheel odometry, with a degeneracy fallback."""

from robot_agent.slam.odometry import LidarOdometry, OdometryResult
from usar_swarm.base.config.slam import SlamConfig

__all__ = ["LidarOdometry", "OdometryResult", "SlamConfig"]
