"""A robot in the PyBullet world: loaded from any URDF, driven as a skid-steer vehicle.

The robot model YAML names the drive joints and sensor links; nothing here is specific to
the Jackal. Poses are those of URDF link frames (PyBullet itself reports centre-of-mass
frames, which differ whenever a link's inertial origin is offset).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p

from usar_swarm.base.config.models import RobotModelConfig
from world_server.robot.contacts import contacts
from world_server.robot.drive import CommandShaper, SkidSteerKinematics
from world_server.robot.urdf import (
    RobotModelError,
    joint_indices,
    link_indices,
    lookup,
    resolve_urdf,
)

Pose6 = tuple[float, float, float, float, float, float]

# PyBullet's default "implicit cone" friction makes a skid-steer turn at a rate that depends
# on the robot's heading in the world (0.3x to 0.9x of the command for the Jackal); the
# pyramid approximation is far closer to isotropic. The setting is global to the physics
# client, so spawning a robot applies it.
PHYSICS_PARAMETERS: dict[str, float] = {"enableConeFriction": 0}


@dataclass(frozen=True)
class WheelContact:
    """How the wheels touch the ground; tuned for skid-steer turning on flat ground.

    ``lateral_scale`` scales the friction along the wheel axle (anisotropic friction). With
    isotropic wheel friction, Bullet's world-aligned friction pyramid makes the turn rate
    depend on the heading by +-13 %; halving the axle-direction friction cuts that to +-8 %
    (0.4: +-4 %, 0.3: +-3 %) while keeping side grip for a 26 degree cross slope at friction
    1. Stiffness and damping make the contact slightly soft (1.4 mm at rest for the Jackal),
    so that all four wheels carry load instead of the rigid chassis rocking on two diagonal
    wheels. Measured figures are in the robot tests and the package report.
    """

    lateral_scale: float = 0.5
    stiffness: float = 3.0e4
    damping: float = 1.0e3


def _matrix(quat: tuple[float, ...]) -> np.ndarray:
    return np.asarray(p.getMatrixFromQuaternion(quat)).reshape(3, 3)


def _pose6(pos: tuple[float, ...], quat: tuple[float, ...]) -> Pose6:
    roll, pitch, yaw = p.getEulerFromQuaternion(quat)
    return (pos[0], pos[1], pos[2], roll, pitch, yaw)


@dataclass
class Robot:
    """One spawned robot. Create with ``Robot.spawn``; call ``step`` before every physics step."""

    client_id: int
    body_id: int
    name: str
    model: RobotModelConfig
    urdf_path: Path
    left_joints: list[int]
    right_joints: list[int]
    links: dict[str, int]
    kinematics: SkidSteerKinematics
    shaper: CommandShaper
    _mounts: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=dict)
    _base_inertial: tuple[tuple[float, ...], tuple[float, ...]] = ((0.0,) * 3, (0.0,) * 4)
    _com_to_base: tuple[tuple[float, ...], tuple[float, ...]] = ((0.0,) * 3, (0.0,) * 4)
    _wheel_targets: tuple[float, float] | None = None
    # The base's acceleration is differentiated at every step for the IMU; a world without
    # IMUs turns it off (two PyBullet queries per robot and step)
    track_acceleration: bool = True
    _last_velocity: np.ndarray | None = None
    _acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))

    # ------------------------------------------------------------------ creation

    @classmethod
    def spawn(
        cls,
        client_id: int,
        model: RobotModelConfig,
        *,
        name: str,
        x: float,
        y: float,
        yaw: float,
        ground_z: float = 0.0,
        watchdog_s: float = 0.5,
        wheel_contact: WheelContact = WheelContact(),
    ) -> Robot:
        """Load ``model.urdf`` with its base frame at (x, y, ground_z + spawn_z_m, yaw).

        Raises ``RobotModelError`` naming any drive joint or sensor link missing from the URDF.
        """
        urdf = resolve_urdf(model.urdf)
        p.setPhysicsEngineParameter(**PHYSICS_PARAMETERS, physicsClientId=client_id)
        body = p.loadURDF(
            str(urdf),
            basePosition=(x, y, ground_z + model.spawn_z_m),
            baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw)),
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client_id,
        )
        try:
            joints = joint_indices(body, client_id)
            left = [lookup(joints, j, kind="joint", urdf=urdf) for j in model.left_wheels]
            right = [lookup(joints, j, kind="joint", urdf=urdf) for j in model.right_wheels]
            for j in left + right:
                info = p.getJointInfo(body, j, physicsClientId=client_id)
                if info[2] != p.JOINT_REVOLUTE:
                    raise RobotModelError(
                        f"{urdf.name}: drive joint '{info[1].decode()}' must be continuous or "
                        "revolute"
                    )
            links = link_indices(body, client_id)
            for link in (model.lidar_link, model.camera_link):
                if link is not None:
                    lookup(links, link, kind="link", urdf=urdf)
        except Exception:
            p.removeBody(body, physicsClientId=client_id)
            raise
        robot = cls(
            client_id=client_id,
            body_id=body,
            name=name,
            model=model,
            urdf_path=urdf,
            left_joints=left,
            right_joints=right,
            links=links,
            kinematics=SkidSteerKinematics.for_model(model),
            shaper=CommandShaper(
                max_speed_mps=model.max_speed_mps,
                max_yaw_rate_rps=model.max_yaw_rate_rps,
                max_accel_mps2=model.max_accel_mps2,
                max_yaw_accel_rps2=model.max_yaw_accel_rps2,
                watchdog_s=watchdog_s,
            ),
        )
        robot._setup_dynamics(wheel_contact)
        return robot

    def _setup_dynamics(self, contact: WheelContact) -> None:
        c, b = self.client_id, self.body_id
        info = p.getDynamicsInfo(b, -1, physicsClientId=c)
        self._base_inertial = (info[3], info[4])
        self._com_to_base = p.invertTransform(info[3], info[4])
        # Wheel contact: friction from the model, less of it along the axle, soft contact
        for j in self.left_joints + self.right_joints:
            p.changeDynamics(
                b,
                j,
                lateralFriction=self.model.wheel_friction,
                anisotropicFriction=(1.0, contact.lateral_scale, 1.0),
                rollingFriction=0.0,
                spinningFriction=0.0,
                contactStiffness=contact.stiffness,
                contactDamping=contact.damping,
                physicsClientId=c,
            )
        # Static mounts: every link's pose in the base frame, as loaded (all joints at zero)
        inv_base = p.invertTransform(*self._link_frame(-1))
        for link, index in self.links.items():
            self._mounts[link] = p.multiplyTransforms(*inv_base, *self._link_frame(index))
        self._hold_wheels()

    def _hold_wheels(self) -> None:
        self._drive(0.0, 0.0)

    def remove(self) -> None:
        p.removeBody(self.body_id, physicsClientId=self.client_id)

    def reset_pose(self, x: float, y: float, yaw: float, *, ground_z: float = 0.0) -> None:
        """Teleport the base frame to (x, y, ground_z + spawn_z_m, yaw), at rest."""
        c, b = self.client_id, self.body_id
        quat = p.getQuaternionFromEuler((0.0, 0.0, yaw))
        com_pos, com_quat = p.multiplyTransforms(
            (x, y, ground_z + self.model.spawn_z_m), quat, *self._base_inertial
        )
        p.resetBasePositionAndOrientation(b, com_pos, com_quat, physicsClientId=c)
        p.resetBaseVelocity(b, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        for j in range(p.getNumJoints(b, physicsClientId=c)):
            p.resetJointState(b, j, 0.0, 0.0, physicsClientId=c)
        self.shaper.reset()
        self._last_velocity, self._acceleration = None, np.zeros(3)
        self._wheel_targets = None
        self._hold_wheels()

    # ------------------------------------------------------------------ control

    def set_command(self, v: float, w: float, stamp: float) -> None:
        """Latest velocity command (m/s, rad/s) and the time it was sent."""
        self.shaper.set_command(v, w, stamp)

    def step(
        self, dt: float, now: float, *, watchdog_s: float | None = None
    ) -> tuple[float, float]:
        """Apply the command for the next physics step of ``dt``; returns the shaped (v, w).

        ``watchdog_s``, when given, replaces the watchdog set at spawn. Also differentiates
        the base velocity since the previous call, for the IMU (``track_acceleration``).
        """
        if watchdog_s is not None:
            self.shaper.watchdog_s = watchdog_s
        if self.track_acceleration:
            velocity = self.body_twist()[0]
            if self._last_velocity is not None and dt > 0:
                self._acceleration = (velocity - self._last_velocity) / dt
            self._last_velocity = velocity
        # Shape the command and drive the wheels
        v, w = self.shaper.step(dt, now)
        self._drive(v, w)
        return v, w

    def _drive(self, v: float, w: float) -> None:
        left, right = self.kinematics.wheel_speeds(v, w)
        if self._wheel_targets == (left, right):
            return  # motor targets persist in PyBullet until changed
        self._wheel_targets = (left, right)
        joints = self.left_joints + self.right_joints
        targets = [left] * len(self.left_joints) + [right] * len(self.right_joints)
        p.setJointMotorControlArray(
            self.body_id,
            joints,
            p.VELOCITY_CONTROL,
            targetVelocities=targets,
            forces=[self.model.max_wheel_torque_nm] * len(joints),
            physicsClientId=self.client_id,
        )

    # ------------------------------------------------------------------ state

    def _base_frame(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        com_pos, com_quat = p.getBasePositionAndOrientation(
            self.body_id, physicsClientId=self.client_id
        )
        return p.multiplyTransforms(com_pos, com_quat, *self._com_to_base)

    def pose(self) -> Pose6:
        """(x, y, z, roll, pitch, yaw) of the base link frame in the world."""
        return _pose6(*self._base_frame())

    def _link_frame(self, index: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(position, quaternion) of a URDF link frame; index -1 is the base."""
        if index == -1:
            return self._base_frame()
        state = p.getLinkState(
            self.body_id, index, computeForwardKinematics=True, physicsClientId=self.client_id
        )
        return state[4], state[5]

    def link_pose(self, link_name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation matrix (3, 3)) of a link frame in the world."""
        pos, quat = self._link_frame(self._link(link_name))
        return np.asarray(pos, dtype=float), _matrix(quat)

    def mount(self, link_name: str) -> Pose6:
        """(x, y, z, roll, pitch, yaw) of a link relative to the base, as built from the URDF."""
        self._link(link_name)
        return _pose6(*self._mounts[link_name])

    def mount_matrix(self, link_name: str) -> np.ndarray:
        """4x4 transform base <- link."""
        self._link(link_name)
        pos, quat = self._mounts[link_name]
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = _matrix(quat), pos
        return t

    def _link(self, link_name: str) -> int:
        return lookup(self.links, link_name, kind="link", urdf=self.urdf_path)

    def body_twist(self) -> tuple[np.ndarray, np.ndarray]:
        """(linear velocity of the base frame origin, angular velocity), both world frame."""
        c, b = self.client_id, self.body_id
        lin, ang = p.getBaseVelocity(b, physicsClientId=c)
        com_pos, com_quat = p.getBasePositionAndOrientation(b, physicsClientId=c)
        origin = p.multiplyTransforms(com_pos, com_quat, *self._com_to_base)[0]
        # Velocity of the frame origin = COM velocity + omega x (origin - COM)
        rx, ry, rz = (origin[i] - com_pos[i] for i in range(3))
        wx, wy, wz = ang
        lin_v = np.array(
            (lin[0] + wy * rz - wz * ry, lin[1] + wz * rx - wx * rz, lin[2] + wx * ry - wy * rx)
        )
        return lin_v, np.array(ang)

    def rotation(self) -> np.ndarray:
        """World <- base rotation matrix."""
        return _matrix(self._base_frame()[1])

    def planar_velocity(self) -> tuple[float, float]:
        """Ground truth (forward speed along the base x axis, yaw rate about the base z axis)."""
        lin, ang = self.body_twist()
        rot = self.rotation()
        return float(lin @ rot[:, 0]), float(ang @ rot[:, 2])

    def linear_acceleration(self) -> np.ndarray:
        """World-frame acceleration of the base origin over the last physics step."""
        if not self.track_acceleration:
            raise RuntimeError(f"{self.name}: acceleration is not tracked (track_acceleration)")
        return self._acceleration.copy()

    def wheel_speeds(self) -> tuple[float, float]:
        """Measured mean (left, right) wheel angular speeds in rad/s, from the joint encoders."""
        states = p.getJointStates(
            self.body_id, self.left_joints + self.right_joints, physicsClientId=self.client_id
        )
        speeds = [s[1] for s in states]
        n = len(self.left_joints)
        # Plain floats: np.mean on a 2-element list costs more than the joint query
        return sum(speeds[:n]) / n, sum(speeds[n:]) / (len(speeds) - n)

    def contacts(self, *, exclude_body_ids: Iterable[int] = ()) -> list[int]:
        """Bodies touching this robot now; see ``world_server.robot.contacts``."""
        return contacts(self, exclude_body_ids)

    def total_mass(self) -> float:
        return sum(
            p.getDynamicsInfo(self.body_id, i, physicsClientId=self.client_id)[0]
            for i in self.links.values()
        )

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounds of all collision shapes (includes Bullet's small margin)."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for index in self.links.values():
            a, b = p.getAABB(self.body_id, index, physicsClientId=self.client_id)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        return lo, hi
