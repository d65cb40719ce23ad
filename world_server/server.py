"""The world server: PyBullet physics, sensors, the sim clock and ground truth for one world.

It runs a Zenoh session in router mode; agents connect to it as peers. Per physics step it
applies the robots' commands, steps physics, fires the lidar columns due in that step (a
rolling shutter, as a spinning VLP-16 does) and the other sensors at their own rates. Per
control tick it publishes the clock; in ``lockstep`` mode the tick completes only when every
live agent has answered it, so a run is reproducible from its seed.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import zenoh

from usar_swarm import keys
from usar_swarm.codec import DropCounter, decode, encode
from usar_swarm.config import Config, dump_config, robot_model
from usar_swarm.eventlog import EventLog, read_events
from usar_swarm.messages import (
    Clock,
    CmdVel,
    Control,
    Image,
    Imu,
    LocalMap,
    Odom,
    PoseEstimate,
    Scan,
    StartPose,
    Status,
    TruthPoses,
    WorldStats,
    unpack_layer,
)
from usar_swarm.metrics.maps import score_map
from usar_swarm.metrics.slam_eval import slam_metrics
from usar_swarm.reports import draw_world
from usar_swarm.transport import ZenohOptions, open_session, reliable
from world_server.comm_service import CommService, antenna_positions
from world_server.coverage import CoverageMonitor, draw_coverage, draw_team_map, link_event_points
from world_server.robot import ImuModel, Robot, WheelOdometry
from world_server.sensors.camera import StereoCamera
from world_server.sensors.casters import make_caster
from world_server.sensors.lidar import LidarSweep
from world_server.world import (
    WorldSpec,
    height_at,
    start_poses,
    truth_grid,
    world_from_config,
)
from world_server.world.scene import build_scene


class Rate:
    """Fires every ``period`` of sim time, without drift."""

    def __init__(self, hz: float, start: float = 0.0) -> None:
        self.period = 1.0 / hz
        self.next = start

    def due(self, t: float) -> bool:
        if t + 1e-9 >= self.next:
            self.next += self.period
            if self.next <= t:  # fell behind (period shorter than the step)
                self.next = t + self.period
            return True
        return False


@dataclass
class RobotSlot:
    """Everything the world keeps for one robot."""

    name: str
    robot: Robot
    lidar: LidarSweep | None
    odom: WheelOdometry
    imu: ImuModel
    camera: StereoCamera | None
    odom_rate: Rate
    imu_rate: Rate
    camera_rate: Rate | None
    pubs: dict[str, zenoh.Publisher]
    scan_seq: int = 0
    odom_seq: int = 0
    imu_seq: int = 0
    cam_seq: int = 0
    distance_m: float = 0.0
    last_xy: tuple[float, float] | None = None
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)
    touching: set[int] = field(default_factory=set)
    collisions: dict[str, int] = field(default_factory=lambda: {"obstacle": 0, "robot": 0})
    collision_xy: list[tuple[float, float]] = field(default_factory=list)
    answered_tick: int = -1
    commands: list[tuple[float, int, float, float]] = field(default_factory=list)
    start: tuple[float, ...] = ()


class WorldServer:
    def __init__(self, config: Config, *, run_dir: Path, zenoh_opts: ZenohOptions | None = None):
        self.cfg = config
        self.run_dir = run_dir
        self.world = config.run.world_name
        self.model = robot_model(config)
        self.events = EventLog(run_dir / "events.jsonl")
        self.drops = DropCounter()
        self.stop_reason: str | None = None
        self._lock = threading.Lock()
        self._tick_answered = threading.Condition(self._lock)
        self._pending_cmds: dict[str, CmdVel] = {}
        self.alive: set[str] = set()
        self.t = 0.0
        self.tick = 0

        # Physics
        self.client = p.connect(p.DIRECT)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setPhysicsEngineParameter(
            fixedTimeStep=config.run.physics_dt_s, physicsClientId=self.client
        )
        self.spec = self._world_spec()
        self.spec.save(run_dir / "world.json")
        self.scene = build_scene(self.client, self.spec)

        # Robots and sensors
        self.rng = np.random.default_rng(config.run.seed + 1000)
        names = config.robots.robot_names()
        poses = start_poses(config.robots, self.spec, robot_radius_m=self.model.radius_m)
        self.session = open_session(
            zenoh_opts
            or ZenohOptions(mode="router", listen=config.zenoh.listen, connect=config.zenoh.connect)
        )
        self.slots: dict[str, RobotSlot] = {}
        for i, (name, (x, y, yaw)) in enumerate(zip(names, poses, strict=True)):
            self.slots[name] = self._make_slot(i, name, x, y, yaw)
        self.robot_body = {s.robot.body_id: n for n, s in self.slots.items()}
        lidar_cfg = config.sensors.lidar
        # One caster for the lidars and any line-of-sight test, built even without lidar.
        self.caster = make_caster(
            lidar_cfg.backend,
            self.client,
            robots=[s.robot for s in self.slots.values()],
            **self._caster_options(lidar_cfg.backend),
        )
        for name, slot in self.slots.items():
            slot.start = tuple(slot.robot.pose())
            x, y, _, _, _, yaw = slot.start
            self.events.add(
                0.0, "spawn", robot=name, x=round(x, 3), y=round(y, 3), yaw=round(yaw, 3)
            )

        # Zenoh entities of the world itself
        self.pub_clock = reliable(self.session, keys.clock(self.world))
        self.pub_truth = reliable(self.session, keys.truth(self.world, "poses"))
        self.pub_stats = self.session.declare_publisher(keys.metrics(self.world))
        self._config_yaml = dump_config(config).encode()
        self._subs = [
            self.session.declare_subscriber(keys.robot_any(self.world, "cmd_vel"), self._on_cmd),
            self.session.declare_subscriber(keys.ctl(self.world, "*"), self._on_ctl),
            self.session.liveliness().declare_subscriber(
                keys.alive_any(self.world), self._on_alive, history=True
            ),
        ]
        self._queryables = [
            self.session.declare_queryable(keys.config(self.world), self._on_query),
            self.session.declare_queryable(keys.robot_any(self.world, "start"), self._on_start),
        ]
        self.estimates: dict[str, list[tuple[float, np.ndarray, str]]] = {n: [] for n in names}
        self.maps: dict[str, LocalMap] = {}
        self.final_status: dict[str, Status] = {}
        self._subs += [
            self.session.declare_subscriber(keys.robot_any(self.world, "pose"), self._on_pose),
            self.session.declare_subscriber(keys.robot_any(self.world, "map"), self._on_map),
            self.session.declare_subscriber(keys.robot_any(self.world, "status"), self._on_status),
        ]
        # Communication model: link tables, scenario and run-time injection (issue 5)
        self.comm = CommService(
            config,
            session=self.session,
            client=self.client,
            classify=self.scene.classify,
            positions=antenna_positions(self.slots),
            events=self.events,
        )
        # Coverage of the reachable free floor, on the agents' map lattice (issue 6)
        cover = truth_grid(
            self.spec, resolution=config.agent.mapping.resolution_m, robot=self.model
        )
        self.coverage = CoverageMonitor(
            occupied=cover.occupied,
            traversable=cover.traversable,
            origin=cover.origin,
            resolution=cover.resolution,
            starts_xy=[s.start[:2] for s in self.slots.values()],
            robot_radius_m=self.model.radius_m,
            robots=names,
            target=config.run.until_coverage,
        )

    # ------------------------------------------------------------------ setup helpers

    def _world_spec(self) -> WorldSpec:
        return world_from_config(
            self.cfg.world, seed=self.cfg.run.seed, robot_radius_m=self.model.radius_m
        )

    def _caster_options(self, backend: str) -> dict:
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

    def _make_slot(self, index: int, name: str, x: float, y: float, yaw: float) -> RobotSlot:
        sensors = self.cfg.sensors
        robot = Robot.spawn(
            self.client,
            self.model,
            name=name,
            x=x,
            y=y,
            yaw=yaw,
            ground_z=height_at(self.spec, x, y),
        )
        seed = self.cfg.run.seed * 1009 + index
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
        pubs = {
            topic: reliable(self.session, keys.robot(self.world, name, topic))
            for topic in ("scan", "odom", "imu", "camera/stereo")
        }
        return RobotSlot(
            name=name,
            robot=robot,
            lidar=lidar,
            odom=WheelOdometry(sensors.odom, self.model, rng=np.random.default_rng(seed + 2)),
            imu=ImuModel(sensors.imu, rng=np.random.default_rng(seed + 3)),
            camera=camera,
            odom_rate=Rate(sensors.odom.rate_hz),
            imu_rate=Rate(sensors.imu.rate_hz),
            camera_rate=Rate(sensors.camera.rate_hz) if camera else None,
            pubs=pubs,
        )

    # ------------------------------------------------------------------ zenoh callbacks

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), CmdVel, self.drops)
        if msg is None:
            return
        if msg.robot not in self.slots or keys.robot_name_of(str(sample.key_expr)) != msg.robot:
            self.drops.add("unknown_robot")
            return
        if not (math.isfinite(msg.v) and math.isfinite(msg.w)):
            self.drops.add("malformed")
            return
        with self._lock:
            self._pending_cmds[msg.robot] = msg
            self._tick_answered.notify_all()

    def _on_ctl(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Control, self.drops)
        if msg is None:
            return
        if msg.command == "stop":
            with self._lock:
                self.stop_reason = str(msg.args.get("reason", "stop requested"))
                self._tick_answered.notify_all()
        else:
            self.drops.add("unknown_command")

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if name not in self.slots:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(name)
                self.events.add(self.t, "agent_joined", robot=name)
            else:
                self.alive.discard(name)
                self.events.add(self.t, "agent_left", robot=name)
            self._tick_answered.notify_all()

    def _on_query(self, query: zenoh.Query) -> None:
        query.reply(keys.config(self.world), self._config_yaml)

    def _on_start(self, query: zenoh.Query) -> None:
        name = keys.robot_name_of(str(query.key_expr))
        slot = self.slots.get(name)
        if slot is None or not slot.start:
            return
        x, y, z, roll, pitch, yaw = slot.start
        query.reply(
            keys.robot(self.world, name, "start"),
            encode(StartPose(name, x, y, z, roll, pitch, yaw)),
        )

    def _on_pose(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), PoseEstimate, self.drops)
        if msg is None or msg.robot not in self.estimates:
            return
        if msg.matrix.shape != (4, 4) or not np.all(np.isfinite(msg.matrix)):
            self.drops.add("malformed")
            return
        with self._lock:
            self.estimates[msg.robot].append((msg.stamp, msg.matrix.copy(), msg.status))

    def _on_map(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), LocalMap, self.drops)
        if msg is not None and msg.robot in self.slots:
            with self._lock:
                self.maps[msg.robot] = msg

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Status, self.drops)
        if msg is not None and msg.robot in self.slots:
            with self._lock:
                self.final_status[msg.robot] = msg
                self._tick_answered.notify_all()

    # ------------------------------------------------------------------ the loop

    def wait_for_agents(self) -> bool:
        if not self.cfg.run.wait_for_agents:
            return True
        deadline = time.monotonic() + self.cfg.run.startup_timeout_s
        expected = set(self.slots)
        # Joined (liveliness), then a handshake: tick 0 is sent until every agent answers it,
        # which proves both directions of the data path are routed before sim time starts.
        answered: set[str] = set()
        next_hello = next_stats = 0.0
        with self._lock:
            while not (expected <= self.alive and expected <= answered):
                if time.monotonic() >= next_stats:  # observers see the world waiting
                    next_stats = time.monotonic() + 0.5
                    self._publish_stats("waiting", 0.0, locked=True)
                left = deadline - time.monotonic()
                if left <= 0 or self.stop_reason:
                    missing = sorted(expected - (self.alive & answered))
                    self.events.add(0.0, "startup_timeout", missing=missing)
                    return False
                if expected <= self.alive and time.monotonic() >= next_hello:
                    next_hello = time.monotonic() + 0.2
                    self.pub_clock.put(
                        encode(
                            Clock(
                                0.0, 0, self.cfg.run.control_dt_s, self.cfg.run.mode, True, {}, {}
                            )
                        )
                    )
                self._tick_answered.wait(timeout=min(left, 0.1))
                answered = {n for n, c in self._pending_cmds.items() if c.tick == 0}
            self._pending_cmds.clear()
        return True

    def run(self) -> dict:
        cfg = self.cfg.run
        steps_per_tick = round(cfg.control_dt_s / cfg.physics_dt_s)
        total_ticks = math.ceil(cfg.duration_s / cfg.control_dt_s - 1e-9)
        traj_rate = Rate(cfg.trajectory_rate_hz)
        coverage_rate = Rate(1.0)  # issue 6: one coverage sample per sim second
        self._publish_stats("waiting", 0.0)
        joined = self.wait_for_agents()
        wall0 = time.monotonic()
        last_stats = wall0
        self.events.add(0.0, "start", mode=cfg.mode, robots=sorted(self.slots), joined=joined)
        if not joined:
            self.stop_reason = "agents did not join"
        self._record(traj_rate)
        try:
            while self.stop_reason is None and self.tick < total_ticks:
                self._apply_commands()
                for _ in range(steps_per_tick):
                    self._physics_step()
                    self._record(traj_rate)
                self.tick += 1
                self.comm.step(self.t)  # link table before the tick's clock (issue 5)
                self._publish_tick()
                if cfg.mode == "lockstep":
                    self._await_answers()
                elif cfg.mode == "realtime":
                    ahead = self.t - (time.monotonic() - wall0)
                    if ahead > 0:
                        time.sleep(ahead)
                self._sample_coverage(coverage_rate)  # issue 6
                now = time.monotonic()
                if now - last_stats >= 1.0:
                    self._publish_stats("running", now - wall0)
                    last_stats = now
        except KeyboardInterrupt:
            self.stop_reason = "interrupted"
        wall = time.monotonic() - wall0
        reason = self.stop_reason or "duration reached"
        self.events.add(self.t, "stop", reason=reason)
        self.pub_clock.put(
            encode(Clock(self.t, self.tick, cfg.control_dt_s, cfg.mode, False, {}, {}))
        )
        self._await_final_status()
        self._publish_stats("done", wall)
        return self._finish(wall, reason, joined)

    def _await_final_status(self, timeout_s: float = 20.0) -> None:
        """Give live agents a moment to send their last map and a 'done' status."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while True:
                waiting = [
                    n
                    for n in self.alive
                    if (st := self.final_status.get(n)) is None or st.state != "done"
                ]
                left = deadline - time.monotonic()
                if not waiting or left <= 0:
                    return
                self._tick_answered.wait(timeout=min(left, 0.5))

    def _apply_commands(self) -> None:
        """Apply the newest command of each robot, stamped with the world's sim time."""
        with self._lock:
            cmds, self._pending_cmds = self._pending_cmds, {}
        for name, cmd in cmds.items():
            self.slots[name].robot.set_command(cmd.v, cmd.w, self.t)
            self.slots[name].answered_tick = cmd.tick
            self.slots[name].commands.append((self.t, cmd.tick, cmd.v, cmd.w))

    def _physics_step(self) -> None:
        dt = self.cfg.run.physics_dt_s
        watchdog = self.cfg.run.watchdog_s
        for slot in self.slots.values():
            slot.robot.step(dt, now=self.t, watchdog_s=watchdog)
        p.stepSimulation(physicsClientId=self.client)
        t0, self.t = self.t, self.t + dt
        self.caster.update_dynamic()
        for slot in self.slots.values():
            self._sense(slot, t0, dt)
            self._count_contacts(slot)

    def _sense(self, slot: RobotSlot, t0: float, dt: float) -> None:
        robot, model = slot.robot, self.model
        if slot.lidar is not None:
            cols = slot.lidar.due_columns(t0, dt)
            if cols.size:
                pos, rot = robot.link_pose(model.lidar_link)
                dirs = slot.lidar.directions(cols) @ rot.T
                origins = np.broadcast_to(pos, dirs.shape)
                dist = self.caster.cast(
                    origins, dirs, slot.lidar.cfg.max_range_m, exclude_robot=robot.body_id
                )
                done = slot.lidar.record(cols, dist)
                if done is not None:
                    self._publish_scan(slot, done)
        if slot.odom_rate.due(self.t):
            x, y, yaw, v, w = slot.odom.update(*robot.wheel_speeds(), slot.odom_rate.period)
            slot.odom_seq += 1
            slot.pubs["odom"].put(encode(Odom(slot.name, self.t, slot.odom_seq, x, y, yaw, v, w)))
        if self.cfg.sensors.imu.enabled and slot.imu_rate.due(self.t):
            gyro, accel = slot.imu.measure(
                rotation=robot.rotation(),
                angular_velocity_world=robot.body_twist()[1],
                linear_acceleration_world=robot.linear_acceleration(),
            )
            slot.imu_seq += 1
            slot.pubs["imu"].put(encode(Imu(slot.name, self.t, slot.imu_seq, gyro, accel)))
        if (
            slot.camera is not None
            and slot.camera_rate is not None
            and slot.camera_rate.due(self.t)
        ):
            pos, rot = robot.link_pose(model.camera_link)
            left, right, depth = slot.camera.capture(pos, rot)
            slot.cam_seq += 1
            cam = self.cfg.sensors.camera
            slot.pubs["camera/stereo"].put(
                encode(
                    Image(
                        slot.name,
                        self.t,
                        slot.cam_seq,
                        left,
                        right,
                        depth,
                        cam.hfov_deg,
                        cam.baseline_m,
                    )
                )
            )

    def _publish_scan(self, slot: RobotSlot, scan) -> None:
        slot.scan_seq += 1
        msg = Scan(
            robot=slot.name,
            stamp=scan.stamp,
            seq=slot.scan_seq,
            ranges=scan.ranges,
            elevation=scan.elevation,
            azimuth=scan.azimuth,
            col_time=scan.col_time,
            mount=list(slot.robot.mount(self.model.lidar_link)),
            max_range=slot.lidar.cfg.max_range_m,
        )
        slot.pubs["scan"].put(encode(msg))

    def _count_contacts(self, slot: RobotSlot) -> None:
        others = slot.robot.contacts(exclude_body_ids=(self.scene.ground_id,))
        new = set(others) - slot.touching
        slot.touching = set(others)
        for body in new:
            kind = "robot" if body in self.robot_body else "obstacle"
            slot.collisions[kind] += 1
            x, y, *_ = slot.robot.pose()
            slot.collision_xy.append((x, y))
            self.events.add(
                self.t,
                "collision",
                robot=slot.name,
                kind=kind,
                other=self.robot_body.get(body) or str(self.scene.classify(body)),
            )

    def _record(self, rate: Rate) -> None:
        if not rate.due(self.t):
            return
        names, poses = [], []
        for name, slot in self.slots.items():
            x, y, z, roll, pitch, yaw = slot.robot.pose()
            if slot.last_xy is not None:
                slot.distance_m += math.hypot(x - slot.last_xy[0], y - slot.last_xy[1])
            slot.last_xy = (x, y)
            slot.trajectory.append((self.t, x, y, yaw, z, roll, pitch))
            names.append(name)
            poses.append((x, y, z, yaw))
        self.pub_truth.put(encode(TruthPoses(self.t, names, np.asarray(poses))))

    def _publish_tick(self) -> None:
        scans = {n: s.scan_seq for n, s in self.slots.items()}
        odoms = {n: s.odom_seq for n, s in self.slots.items()}
        self.pub_clock.put(
            encode(
                Clock(
                    self.t,
                    self.tick,
                    self.cfg.run.control_dt_s,
                    self.cfg.run.mode,
                    True,
                    scans,
                    odoms,
                )
            )
        )

    def _await_answers(self) -> None:
        """Lockstep: wait until every live agent has answered this tick (or times out)."""
        deadline = time.monotonic() + self.cfg.run.lockstep_timeout_s
        with self._lock:
            while self.stop_reason is None:
                waiting = [
                    n
                    for n in self.alive
                    if (c := self._pending_cmds.get(n)) is None or c.tick < self.tick
                ]
                if not waiting:
                    return
                left = deadline - time.monotonic()
                if left <= 0:
                    self.events.add(self.t, "lockstep_timeout", robots=sorted(waiting))
                    return
                self._tick_answered.wait(timeout=min(left, 0.5))

    def _sample_coverage(self, rate: Rate) -> None:
        """Issue 6: coverage each sim second; stop at the target, or when all robots are done."""
        if not rate.due(self.t):
            return
        with self._lock:
            maps, statuses = dict(self.maps), dict(self.final_status)
        value = self.coverage.sample(self.t, maps)
        target = self.cfg.run.until_coverage
        done = set(self.slots) <= {
            n for n, st in statuses.items() if (st.detail.get("explore") or {}).get("done")
        }
        with self._lock:
            if self.stop_reason is not None:
                return
            if target is not None and value >= target:
                self.stop_reason = f"coverage {value:.3f} reached the target {target}"
            elif self.cfg.run.stop_when_done and done:
                self.stop_reason = f"every robot reports exploration done (coverage {value:.3f})"

    def _write_coverage(self, summary: dict, trajectories: dict[str, np.ndarray]) -> None:
        """Issue 6: last sample from the final maps, summary fields, coverage.png, team_map.png."""
        with self._lock:
            maps = dict(self.maps)
        self.coverage.sample(self.t, maps)
        cov = self.coverage.summary()
        per_robot = cov.pop("per_robot")
        summary.update(cov)
        for name, entry in summary["robots"].items():
            entry.update(per_robot.get(name, {}))
        title = (
            f"{self.world}: {len(self.slots)} robots, coverage {cov['coverage']:.1%} "
            f"at {self.t:.0f} s"
        )
        draw_coverage(
            self.run_dir / "coverage.png",
            self.coverage.tracker.curve,
            target=self.coverage.target,
            reached_at=cov["exploration_time_s"],
            title=title,
        )
        events = read_events(self.events.path) if self.events.path.exists() else []
        draw_team_map(
            self.run_dir / "team_map.png",
            state=self.coverage.team_state(),
            reachable=self.coverage.reachable,
            origin=self.coverage.origin,
            resolution=self.coverage.resolution,
            trajectories=trajectories,
            link_events=link_event_points(events, trajectories),
            title=title,
        )

    def _publish_stats(self, state: str, wall: float, *, locked: bool = False) -> None:
        """``locked``: the caller holds ``self._lock`` already."""
        if locked:
            alive = sorted(self.alive)
        else:
            with self._lock:
                alive = sorted(self.alive)
        rtf = self.t / wall if wall > 0 else 0.0
        self.pub_stats.put(
            encode(
                WorldStats(
                    self.t, wall, rtf, state, alive, sorted(self.slots), self.cfg.run.duration_s
                )
            )
        )

    # ------------------------------------------------------------------ results

    def _finish(self, wall: float, reason: str, joined: bool) -> dict:
        trajectories = {n: np.asarray(s.trajectory) for n, s in self.slots.items()}
        np.savez_compressed(self.run_dir / "trajectories.npz", **trajectories)
        np.savez_compressed(
            self.run_dir / "commands.npz",
            **{n: np.asarray(s.commands) for n, s in self.slots.items()},
        )
        summary = {
            "world": self.world,
            "seed": self.cfg.run.seed,
            "mode": self.cfg.run.mode,
            "stop_reason": reason,
            "agents_joined": joined,
            "sim_time_s": round(self.t, 6),
            "wall_time_s": round(wall, 3),
            "rtf": round(self.t / wall, 3) if wall > 0 else None,
            "ticks": self.tick,
            "robots": {
                n: {
                    "distance_m": round(s.distance_m, 3),
                    "collisions": sum(s.collisions.values()),
                    "collisions_by_kind": s.collisions,
                    "scans": s.scan_seq,
                    "start": [round(v, 3) for v in s.trajectory[0][1:]] if s.trajectory else None,
                }
                for n, s in self.slots.items()
            },
            "dropped_messages": self.drops.as_dict(),
            "comm": self.comm.summary(self.t),  # issue 5
        }
        grid = truth_grid(self.spec, resolution=0.05, robot=self.model)
        self._add_slam_metrics(summary, trajectories)
        self._write_coverage(summary, trajectories)  # issue 6
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        draw_world(
            self.run_dir / "world.png",
            occupied=grid.occupied,
            origin=grid.origin,
            resolution=grid.resolution,
            steep=~grid.traversable & ~grid.occupied,
            trajectories={n: t[:, 1:3] for n, t in trajectories.items() if t.size},
            collisions={n: s.collision_xy for n, s in self.slots.items()},
            title=f"{self.world}: {len(self.slots)} robots, {self.t:.0f} s sim "
            f"({self.cfg.run.mode}, seed {self.cfg.run.seed})",
        )
        return summary

    def _add_slam_metrics(self, summary: dict, trajectories: dict[str, np.ndarray]) -> None:
        """ATE/RPE of each agent's pose estimates and the accuracy of its last map."""
        with self._lock:
            estimates = {n: list(v) for n, v in self.estimates.items()}
            maps = dict(self.maps)
            statuses = dict(self.final_status)
        for name, entry in summary["robots"].items():
            est = estimates.get(name, [])
            truth = trajectories[name]
            if len(est) >= 2 and truth.shape[0] >= 2:
                entry["slam"] = slam_metrics(truth, est)
            if name in maps:
                entry["map"] = self._map_metrics(maps[name])
            if name in statuses:
                entry["agent"] = statuses[name].detail

    def _map_metrics(self, msg: LocalMap) -> dict:
        try:
            state = unpack_layer(msg.state, msg.shape)
            trav = unpack_layer(msg.traversable, msg.shape)
        except (ValueError, zlib.error):
            self.drops.add("malformed")
            return {}
        truth = truth_grid(self.spec, resolution=msg.resolution, robot=self.model)
        rows, cols = truth.occupied.shape
        off = np.round((np.asarray(msg.origin) - np.asarray(truth.origin)) / msg.resolution)
        r0, c0 = int(off[1]), int(off[0])
        if r0 < 0 or c0 < 0 or r0 + state.shape[0] > rows or c0 + state.shape[1] > cols:
            return {"error": "map lattice does not lie inside the world"}
        occ = truth.occupied[r0 : r0 + state.shape[0], c0 : c0 + state.shape[1]]
        score = score_map(state, occ, resolution=msg.resolution).as_dict()
        steep = ~truth.traversable[r0 : r0 + state.shape[0], c0 : c0 + state.shape[1]] & ~occ
        marked = trav == 0
        score["steep_cells_truth_seen"] = int((steep & (state != -1)).sum())
        score["steep_cells_marked"] = int((steep & marked).sum())
        score["stamp"] = msg.stamp
        return score

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for q in self._queryables:
            q.undeclare()
        self.comm.close()  # issue 5
        self.session.close()
        p.disconnect(physicsClientId=self.client)
        self.events.close()


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(config: Config, *, run_dir: Path) -> int:
    """Run one world to its end; the exit code is 0 when every agent joined."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "config.yaml").exists():
        (run_dir / "config.yaml").write_text(dump_config(config))
    signal.signal(signal.SIGTERM, _raise_interrupt)
    server = WorldServer(config, run_dir=run_dir)
    try:
        summary = server.run()
    finally:
        server.close()
    return 0 if summary["agents_joined"] else 3
