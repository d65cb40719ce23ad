"""The simulation core: one world's PyBullet physics, robots and sensors, without any transport.

``Sim`` sets the world up (the scene, the robots at their start poses, their sensor models,
the ray caster) and advances it one physics step at a time: the robots' drives, PyBullet, the
lidar columns due (a rolling shutter, as a spinning VLP-16 fires them), odometry, IMU and
camera at their own rates, and the contact count. Every message it makes goes to a
``publish(robot, topic, message)`` callable; the world server puts it on Zenoh, the bench
encodes it and keeps it. Both drive this one class, so the bench measures the code that runs.

``laps.lap(stage)`` is called after each stage of a step (``drive``, ``physics``,
``caster_sync``, ``lidar``, ``sensors``, ``contacts``): the caller's clock books the time
since its previous lap to that stage.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Protocol

import numpy as np
import pybullet as p

from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.messages import Depth, Image, Imu, Odom, Scan, TruthPoses
from usar_swarm.base.rates import SimRate
from world_server.robot import ImuModel, Robot, WheelOdometry
from world_server.sensors.camera import StereoCamera
from world_server.sensors.casters import RayCaster, make_caster
from world_server.sensors.depth_camera import DepthCamera, fire_depth_cameras
from world_server.sensors.lidar import LidarSweep, SweepScan
from world_server.sensors.lidar_batch import fire_lidars
from world_server.sensors.thermal import CameraPose, ThermalRig, victim_targets
from world_server.world import WorldSpec, height_at, start_poses, world_from_config
from world_server.world.scene import build_scene
from world_server.world.victims import victims_of

Pose2 = tuple[float, float, float]  # x, y, yaw
Publish = Callable[[str, str, Any], None]  # robot, topic ("scan", "odom", ...), message


class Laps(Protocol):
    """A clock that books the time since its previous lap to ``stage``."""

    def lap(self, stage: str) -> None: ...


class Events(Protocol):
    """Where the sim notes what happened (the run's event log)."""

    def add(self, sim_t: float, event: str, **fields: Any) -> None: ...


@dataclass
class SimRobot:
    """One robot of the world: its body, its sensor models and what the world counted of it."""

    name: str
    robot: Robot
    lidar: LidarSweep | None
    odom: WheelOdometry
    imu: ImuModel
    camera: StereoCamera | None
    odom_rate: SimRate
    imu_rate: SimRate
    camera_rate: SimRate | None
    depth_camera: DepthCamera | None = None
    depth_rate: SimRate | None = None
    depth_seq: int = 0
    scan_seq: int = 0
    odom_seq: int = 0
    imu_seq: int = 0
    cam_seq: int = 0
    distance_m: float = 0.0
    last_xy: tuple[float, float] | None = None
    trajectory: list[tuple[float, ...]] = field(
        default_factory=list
    )  # t, x, y, yaw, z, roll, pitch
    touching: set[int] = field(default_factory=set)
    collisions: dict[str, int] = field(default_factory=lambda: {"obstacle": 0, "robot": 0})
    collision_xy: list[tuple[float, float]] = field(default_factory=list)
    # The lidar's pose at the last cast, when casts span several physics steps
    lidar_pose: tuple[np.ndarray, np.ndarray] | None = None
    commands: list[tuple[float, int, float, float]] = field(default_factory=list)
    start: tuple[float, ...] = ()


class Sim:
    """One world in its own PyBullet client: set-up, ``step()``, sensing and contacts."""

    def __init__(
        self,
        config: Config,
        *,
        spec: WorldSpec,
        poses: Sequence[Pose2],
        publish: Publish,
        laps: Laps,
        events: Events | None = None,
    ) -> None:
        self.cfg = config
        self.model = robot_model(config)
        self.publish = publish
        self.laps = laps
        self.events = events
        self.t = 0.0
        self.episode = 0

        # Physics
        self.client = p.connect(p.DIRECT)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setPhysicsEngineParameter(
            fixedTimeStep=config.run.physics_dt_s, physicsClientId=self.client
        )
        self.spec = spec
        self.scene = build_scene(self.client, spec)

        # Robots, their sensors and the one caster for lidars and line-of-sight tests
        self.robots: dict[str, SimRobot] = {}
        names = config.robots.robot_names()
        for i, (name, (x, y, yaw)) in enumerate(zip(names, poses, strict=True)):
            robot = Robot.spawn(
                self.client,
                self.model,
                name=name,
                x=x,
                y=y,
                yaw=yaw,
                ground_z=float(height_at(spec, x, y)),
            )
            robot.track_acceleration = config.sensors.imu.enabled
            self.robots[name] = self._fresh_robot(i, name, robot)
        self.robot_body = {r.robot.body_id: n for n, r in self.robots.items()}
        self.caster = self.make_caster(
            config.sensors.lidar.backend,
            num_threads=config.sensors.lidar.caster_thread_count(),
        )
        self._note_starts()
        self.thermal = self._make_thermal()

    @classmethod
    def from_config(
        cls, config: Config, *, publish: Publish, laps: Laps, events: Events | None = None
    ) -> Sim:
        """The config's own world (generated from its seed, or its world file) and start layout."""
        radius = robot_model(config).radius_m
        spec = world_from_config(config.world, seed=config.run.seed, robot_radius_m=radius)
        poses = start_poses(config.robots, spec, robot_radius_m=radius)
        return cls(config, spec=spec, poses=poses, publish=publish, laps=laps, events=events)

    # ------------------------------------------------------------------ set-up

    def make_caster(self, backend: str, *, num_threads: int | None = None) -> RayCaster:
        """A caster of ``backend`` over this world's scene and robots."""
        options: dict[str, Any] = self.caster_options(backend)
        if num_threads is not None:
            options["num_threads"] = num_threads
        robots = [r.robot for r in self.robots.values()]
        return make_caster(backend, self.client, robots=robots, **options)

    def caster_options(self, backend: str) -> dict[str, Any]:
        """Embree cannot read heightfields back from PyBullet: hand it the terrain."""
        terrain = self.spec.terrain
        if backend != "embree" or terrain is None:
            return {}
        from world_server.sensors.casters.bullet_scene import Heightfield

        ny, nx = terrain.heights.shape
        dx, dy = terrain.spacing
        hf = Heightfield(
            self.scene.ground_id, terrain.heights.astype(np.float64).ravel(), nx, ny, (dx, dy, 1.0)
        )
        return {"heightfields": [hf]}

    def _fresh_robot(self, index: int, name: str, robot: Robot) -> SimRobot:
        """New sensor models, their noise streams seeded per robot and episode."""
        sensors = self.cfg.sensors
        seed = (self.cfg.run.seed + 7919 * self.episode) * 1009 + index
        lidar = (
            LidarSweep(sensors.lidar, rng=np.random.default_rng(seed + 1))
            if sensors.lidar.enabled
            else None
        )
        camera = (
            StereoCamera(sensors.camera, client_id=self.client)
            if (sensors.camera.enabled and self.model.camera_link)
            else None
        )
        depth = (
            DepthCamera(sensors.depth_camera, rng=np.random.default_rng(seed + 4))
            if (sensors.depth_camera.enabled and self.model.camera_link)
            else None
        )
        return SimRobot(
            name=name,
            robot=robot,
            lidar=lidar,
            odom=WheelOdometry(sensors.odom, self.model, rng=np.random.default_rng(seed + 2)),
            imu=ImuModel(sensors.imu, rng=np.random.default_rng(seed + 3)),
            camera=camera,
            odom_rate=SimRate(sensors.odom.rate_hz),
            imu_rate=SimRate(sensors.imu.rate_hz),
            camera_rate=SimRate(sensors.camera.rate_hz) if camera else None,
            depth_camera=depth,
            depth_rate=SimRate(sensors.depth_camera.rate_hz) if depth else None,
        )

    def _make_thermal(self) -> ThermalRig | None:
        """The robots' thermal cameras over this episode's victims (None: nothing to see)."""
        cfg = self.cfg.sensors.thermal
        victims = victims_of(self.spec)
        if not cfg.enabled or not victims:
            return None
        targets = victim_targets(victims, samples_per_m=cfg.samples_per_m)
        seed = (self.cfg.run.seed + 7919 * self.episode) * 1009 + 17
        return ThermalRig(cfg, targets, seed)

    def _sense_thermal(self, rig: ThermalRig) -> None:
        """Every robot's thermal frame, when one is due."""
        link = self.model.camera_link or self.model.lidar_link
        cams = {
            n: CameraPose(
                partial(r.robot.link_pose, link),
                partial(_planar_pose, r.robot),
                r.robot.body_id,
            )
            for n, r in self.robots.items()
        }
        for name, msg in rig.step(self.t, cams, self.caster, episode=self.episode):
            self.publish(name, "thermal", msg)

    def _note_starts(self) -> None:
        """Each robot's spawned pose is its known start pose."""
        for name, r in self.robots.items():
            r.start = tuple(r.robot.pose())
            x, y, _, _, _, yaw = r.start
            self._event("spawn", robot=name, x=round(x, 3), y=round(y, 3), yaw=round(yaw, 3))

    def load_scene(self, spec: WorldSpec) -> None:
        """Replace the static scene by ``spec``'s; the robots stay where they are."""
        self.scene.remove()
        self.spec = spec
        self.scene = build_scene(self.client, spec)

    def place_robots(self, poses: Sequence[Pose2], *, episode: int) -> None:
        """Every robot back at ``poses`` with fresh sensor models and counts, for ``episode``."""
        self.episode = episode
        for i, (name, (x, y, yaw)) in enumerate(zip(list(self.robots), poses, strict=True)):
            robot = self.robots[name].robot
            robot.reset_pose(x, y, yaw, ground_z=float(height_at(self.spec, x, y)))
            self.robots[name] = self._fresh_robot(i, name, robot)
        self._note_starts()
        self.thermal = self._make_thermal()

    def sync_caster(self) -> None:
        """The caster re-reads the static scene (after ``load_scene``); robot meshes are kept."""
        self.caster.sync_static(**self.caster_options(self.cfg.sensors.lidar.backend))

    def warm_up_caster(self) -> float | None:
        """Cast one beam per lidar the way a step does and throw it away: the caster's numba
        kernels compile on their first call, which belongs to the start-up, not to the first
        tick. The wall seconds it took (None without lidars)."""
        lidars = [r for r in self.robots.values() if r.lidar is not None]
        if not lidars:
            return None
        t0 = time.monotonic()
        poses = [r.robot.link_pose(self.model.lidar_link) for r in lidars]
        origins = np.array([pos for pos, _ in poses], dtype=np.float64)
        dirs = np.array([rot[:, 0] for _, rot in poses], dtype=np.float64)
        max_range = self.cfg.sensors.lidar.max_range_m
        bodies = [r.robot.body_id for r in lidars]
        self.caster.update_dynamic()
        self.caster.cast_fans(origins, dirs, [1] * len(lidars), max_range, exclude_robots=bodies)
        self.caster.cast(origins[:1], dirs[:1], max_range, exclude_robot=bodies[0])
        return time.monotonic() - t0

    def close(self) -> None:
        p.disconnect(physicsClientId=self.client)

    # ------------------------------------------------------------------ one step

    def command(self, name: str, *, v: float, w: float, tick: int) -> None:
        """Robot ``name`` drives at (v, w) from now, answering control tick ``tick``."""
        r = self.robots[name]
        r.robot.set_command(v, w, self.t)
        r.commands.append((self.t, tick, v, w))

    def step(self) -> None:
        """One physics step, and every sensor reading and contact due in it."""
        dt = self.cfg.run.physics_dt_s
        # Drive and physics
        for r in self.robots.values():
            r.robot.step(dt, now=self.t, watchdog_s=self.cfg.run.watchdog_s)
        self.laps.lap("drive")
        p.stepSimulation(physicsClientId=self.client)
        self.laps.lap("physics")
        self.t += dt
        # The lidar columns due since the last cast, every cast_every_steps physics steps
        every = self.cfg.sensors.lidar.cast_every_steps
        steps = round(self.t / dt)
        if steps % every == 0:
            self.caster.update_dynamic()
            self.laps.lap("caster_sync")
            self._fire_lidars((steps - every) * dt, every * dt)
            self.laps.lap("lidar")
        # Odometry, IMU and camera at their own rates
        for r in self.robots.values():
            self._sense(r)
        self._fire_depth_cameras(synced=steps % every == 0)
        if self.thermal is not None:
            self._sense_thermal(self.thermal)
        self.laps.lap("sensors")
        # Contacts
        if steps % self.cfg.run.contact_every_steps == 0:
            for r in self.robots.values():
                self._count_contacts(r)
            self.laps.lap("contacts")

    def _fire_lidars(self, t0: float, dt: float) -> None:
        """Every robot's lidar columns due in [t0, t0 + dt), from its pose now, in one cast
        (``fire_lidars``); completed sweeps are published. A cast that spans several physics
        steps turns each column to the heading of its firing time, from the previous cast's
        pose."""
        lidars = [r for r in self.robots.values() if r.lidar is not None]
        if not lidars:
            return
        poses = [r.robot.link_pose(self.model.lidar_link) for r in lidars]
        previous = None
        if self.cfg.sensors.lidar.cast_every_steps > 1:
            previous = [r.lidar_pose or pose for r, pose in zip(lidars, poses, strict=True)]
            for r, pose in zip(lidars, poses, strict=True):
                r.lidar_pose = pose
        done = fire_lidars(
            [r.lidar for r in lidars if r.lidar is not None],
            poses,
            self.caster,
            t_start=t0,
            dt=dt,
            exclude_robots=[r.robot.body_id for r in lidars],
            previous_poses=previous,
            substeps=self.cfg.sensors.lidar.cast_every_steps,
        )
        for r, scan in zip(lidars, done, strict=True):
            if scan is not None:
                self.publish(r.name, "scan", self._scan_message(r, scan))

    def _fire_depth_cameras(self, *, synced: bool) -> None:
        """The depth images due now, every robot's in one cast (``synced``: the caster has
        this step's robot poses already)."""
        due = [
            r
            for r in self.robots.values()
            if r.depth_camera is not None and r.depth_rate is not None and r.depth_rate.due(self.t)
        ]
        link = self.model.camera_link
        if not due or link is None:
            return
        if not synced:
            self.caster.update_dynamic()
        cameras = [r.depth_camera for r in due if r.depth_camera is not None]
        poses = [r.robot.link_pose(link) for r in due]
        images = fire_depth_cameras(
            cameras, poses, self.caster, exclude_robots=[r.robot.body_id for r in due]
        )
        for r, camera, image in zip(due, cameras, images, strict=True):
            r.depth_seq += 1
            msg = Depth(
                robot=r.name,
                stamp=self.t,
                seq=r.depth_seq,
                depth=image,
                fx=camera.fx,
                fy=camera.fy,
                cx=camera.cx,
                cy=camera.cy,
                mount=list(r.robot.mount(link)),
                min_range=camera.cfg.min_range_m,
                max_range=camera.cfg.max_range_m,
                episode=self.episode,
            )
            self.publish(r.name, "camera/depth", msg)

    def _scan_message(self, r: SimRobot, scan: SweepScan) -> Scan:
        assert r.lidar is not None
        r.scan_seq += 1
        return Scan(
            robot=r.name,
            stamp=scan.stamp,
            seq=r.scan_seq,
            ranges=scan.ranges,
            elevation=scan.elevation,
            azimuth=scan.azimuth,
            col_time=scan.col_time,
            mount=list(r.robot.mount(self.model.lidar_link)),
            max_range=r.lidar.cfg.max_range_m,
            episode=self.episode,
        )

    def _sense(self, r: SimRobot) -> None:
        """Odometry, IMU and camera, each at its own rate."""
        robot = r.robot
        if r.odom_rate.due(self.t):
            x, y, yaw, v, w = r.odom.update(*robot.wheel_speeds(), r.odom_rate.period)
            r.odom_seq += 1
            odom = Odom(
                robot=r.name,
                stamp=self.t,
                seq=r.odom_seq,
                x=x,
                y=y,
                yaw=yaw,
                v=v,
                w=w,
                episode=self.episode,
            )
            self.publish(r.name, "odom", odom)
        if self.cfg.sensors.imu.enabled and r.imu_rate.due(self.t):
            gyro, accel = r.imu.measure(
                rotation=robot.rotation(),
                angular_velocity_world=robot.body_twist()[1],
                linear_acceleration_world=robot.linear_acceleration(),
            )
            r.imu_seq += 1
            imu = Imu(
                robot=r.name,
                stamp=self.t,
                seq=r.imu_seq,
                gyro=gyro,
                accel=accel,
                episode=self.episode,
            )
            self.publish(r.name, "imu", imu)
        camera_link = self.model.camera_link
        if (
            r.camera is not None
            and camera_link is not None
            and r.camera_rate is not None
            and r.camera_rate.due(self.t)
        ):
            pos, rot = robot.link_pose(camera_link)
            left, right, depth = r.camera.capture(pos, rot)
            r.cam_seq += 1
            cam = self.cfg.sensors.camera
            image = Image(
                robot=r.name,
                stamp=self.t,
                seq=r.cam_seq,
                left=left,
                right=right,
                depth=depth,
                hfov_deg=cam.hfov_deg,
                baseline_m=cam.baseline_m,
                episode=self.episode,
            )
            self.publish(r.name, "camera/stereo", image)

    def _count_contacts(self, r: SimRobot) -> None:
        """A body the robot touches now and did not at the last check is one collision."""
        others = r.robot.contacts(exclude_body_ids=(self.scene.ground_id,))
        new = set(others) - r.touching
        r.touching = set(others)
        for body in new:
            kind = "robot" if body in self.robot_body else "obstacle"
            r.collisions[kind] += 1
            x, y, *_ = r.robot.pose()
            r.collision_xy.append((x, y))
            self._event(
                "collision",
                robot=r.name,
                kind=kind,
                other=self.robot_body.get(body) or str(self.scene.classify(body)),
            )

    # ------------------------------------------------------------------ ground truth

    def record_truth(self) -> TruthPoses:
        """Append every robot's true pose to its trajectory (and distance driven)."""
        names, poses = [], []
        for name, r in self.robots.items():
            x, y, z, roll, pitch, yaw = r.robot.pose()
            if r.last_xy is not None:
                r.distance_m += math.hypot(x - r.last_xy[0], y - r.last_xy[1])
            r.last_xy = (x, y)
            r.trajectory.append((self.t, x, y, yaw, z, roll, pitch))
            names.append(name)
            poses.append((x, y, z, yaw))
        return TruthPoses(stamp=self.t, names=names, poses=np.asarray(poses), episode=self.episode)

    def _event(self, event: str, **fields: Any) -> None:
        if self.events is not None:
            self.events.add(self.t, event, **fields)


def _planar_pose(robot: Robot) -> Pose2:
    """(x, y, yaw) of the robot's base."""
    x, y, _, _, _, yaw = robot.pose()
    return float(x), float(y), float(yaw)
