"""Lidar odometry for one robot: KISS-ICP seeded by wheel odometry, with a degeneracy fallback."""

from robot_agent.slam.config import SlamConfig
from robot_agent.slam.odometry import LidarOdometry, OdometryResult

__all__ = ["LidarOdometry", "OdometryResult", "SlamConfig"]
