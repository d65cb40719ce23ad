"""Robots: any URDF driven as a skid-steer vehicle, with wheel odometry and IMU models."""

from world_server.robot.contacts import contacts
from world_server.robot.drive import CommandShaper, SkidSteerKinematics
from world_server.robot.imu import ImuModel, ImuReading
from world_server.robot.odometry import OdomEstimate, WheelOdometry
from world_server.robot.robot import Robot
from world_server.robot.urdf import RobotModelError, resolve_urdf

__all__ = [
    "CommandShaper",
    "ImuModel",
    "ImuReading",
    "OdomEstimate",
    "Robot",
    "RobotModelError",
    "SkidSteerKinematics",
    "WheelOdometry",
    "contacts",
    "resolve_urdf",
]
