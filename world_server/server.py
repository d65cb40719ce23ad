"""The world server: PyBullet physics, sensors, the sim clock and ground truth for one world.

It runs a Zenoh session in router mode; agents connect to it as peers. Per physics step it
applies the robots' commands, steps physics, fires the lidar columns due in that step (a
rolling shutter, as a spinning VLP-16 does) and the other sensors at their own rates. Per
control tick it publishes the clock; in ``lockstep`` mode the tick completes only when every
live agent has answered it, so a run is reproducible from its seed.

A run is one or more episodes. A query on ``usar/<w>/ctl/reset`` starts the next one in place,
between two ticks, without restarting any process: a new world (the next default seed, or the
one asked for) replaces the scene, the robots go back to the start layout, the clock, the comm
service, the coverage monitor and the metrics start over, and the agents re-join through the
tick-0 handshake before the reply goes out. Every message of an episode carries its number,
so whatever was still in flight from the previous one is dropped, not merged. The next
default world is generated in a background thread while the current episode runs, which
keeps a reset well under the time a world takes to generate.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import zenoh

from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.config import Config, dump_config, robot_model
from usar_swarm.base.eventlog import EventLog, read_events
from usar_swarm.base.messages import (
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
from usar_swarm.base.metrics.maps import score_map
from usar_swarm.base.metrics.slam_eval import slam_metrics
from usar_swarm.base.rates import SimRate
from usar_swarm.base.reports import draw_world
from usar_swarm.base.transport import ZenohOptions, open_session, reliable
from world_server.comm_service import CommService, antenna_positions
from world_server.coverage import CoverageMonitor, draw_coverage, draw_team_map, link_event_points
from world_server.robot import ImuModel, Robot, WheelOdometry
from world_server.sensors.camera import StereoCamera
from world_server.sensors.casters import RayCaster, make_caster
from world_server.sensors.lidar import LidarSweep
from world_server.sensors.lidar_batch import fire_lidars
from world_server.stages import StageClock
from world_server.world import (
    TruthGrid,
    WorldSpec,
    feature_masks,
    generate_world,
    height_at,
    start_poses,
    truth_grid,
    world_from_config,
)
from world_server.world.scene import build_scene


def episode_world_seed(base: int, episode: int) -> int:
    """The world seed of ``episode`` when a reset names none.

    Episode 0 is the config's world seed; later ones are drawn from (base, episode), so that
    parallel worlds (``run --worlds K`` gives world k the seed + k) never share a world the
    way consecutive seeds would (world 0's episode 1 would be world 1's episode 0).
    """
    if episode == 0:
        return int(base)
    state = np.random.SeedSequence([int(base), int(episode)]).generate_state(1, np.uint32)
    return int(state[0] & 0x7FFFFFFF)


@dataclass
class WorldPlan:
    """An episode's world, ready to load: the spec, its start layout and its coverage truth."""

    spec: WorldSpec
    seed: int
    poses: list[tuple[float, float, float]]
    cover: TruthGrid


class PlanPrefetch:
    """Builds the next default episode's :class:`WorldPlan` in a background thread.

    World generation is rejection sampling in Python (0.5 to 2.5 s for 20 to 60 m worlds);
    done while the current episode runs, a reset only loads the result.
    """

    def __init__(self, seed: int, build: Callable[[int], WorldPlan]) -> None:
        self.seed = seed
        self._build = build
        self._plan: WorldPlan | None = None
        self._error: Exception | None = None
        self._thread = threading.Thread(target=self._run, name=f"prefetch-{seed}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._plan = self._build(self.seed)
        except Exception as exc:  # handed to the reset that takes the plan
            self._error = exc

    def take(self) -> WorldPlan:
        self._thread.join()
        if self._error is not None:
            raise self._error
        assert self._plan is not None
        return self._plan


@dataclass
class ResetRequest:
    """A reset query the world answers once the new episode is ready."""

    query: zenoh.Query
    seed: int | None
    received: float  # time.monotonic() at arrival


@dataclass
class RobotSlot:
    """Everything the world keeps for one robot."""

    name: str
    robot: Robot
    lidar: LidarSweep | None
    odom: WheelOdometry
    imu: ImuModel
    camera: StereoCamera | None
    odom_rate: SimRate
    imu_rate: SimRate
    camera_rate: SimRate | None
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
    # The lidar's pose at the last cast, when casts span several physics steps
    lidar_pose: tuple[np.ndarray, np.ndarray] | None = None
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
        # The coverage monitor takes each map as it arrives, on the subscriber's thread
        # (decompressing a map releases the GIL), and the loop samples it
        self._coverage_lock = threading.Lock()
        self._pending_cmds: dict[str, CmdVel] = {}
        self._radio_sent: dict[str, dict] = {}  # robot -> its radio's packets per receiver
        self.alive: set[str] = set()
        self.t = 0.0
        self.tick = 0
        # The main thread's CPU by stage, over every episode's sim time (summary.json)
        self.stages = StageClock()
        self.stage_sim_s = 0.0

        # Physics
        self.client = p.connect(p.DIRECT)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setPhysicsEngineParameter(
            fixedTimeStep=config.run.physics_dt_s, physicsClientId=self.client
        )
        self.spec = self._world_spec()
        self.spec.save(run_dir / "world.json")
        self.scene = build_scene(self.client, self.spec)

        # Episodes: 0 is the config's world; each reset starts the next one in place
        self.episode = 0
        self.base_world_seed = config.world_seed
        self.world_seed = self.spec.seed if self.spec.seed is not None else config.world_seed
        self.episodes: list[dict] = []
        self.resets: Counter[str] = Counter()
        self._reset_req: ResetRequest | None = None
        self._prefetch: PlanPrefetch | None = None
        self._named_seed: int | None = None  # the seed the last reset asked for
        self._finished = False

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
        self.caster = self._make_caster()
        self._note_starts()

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
            self.session.declare_queryable(keys.ctl(self.world, "reset"), self._on_reset),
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
        self.comm = self._make_comm()
        # Coverage of the reachable free floor, on the agents' map lattice (issue 6)
        self.coverage = self._make_coverage(
            truth_grid(self.spec, resolution=config.agent.mapping.resolution_m, robot=self.model)
        )

    # ------------------------------------------------------------------ setup helpers

    def _make_caster(self) -> RayCaster:
        """One caster for the lidars and any line-of-sight test, built even without lidar."""
        backend = self.cfg.sensors.lidar.backend
        return make_caster(
            backend,
            self.client,
            robots=[s.robot for s in self.slots.values()],
            num_threads=self.cfg.sensors.lidar.caster_thread_count(),
            **self._caster_options(backend),
        )

    def _note_starts(self) -> None:
        """Each robot's spawned pose is its known start pose (served on ``.../start``)."""
        for name, slot in self.slots.items():
            slot.start = tuple(slot.robot.pose())
            x, y, _, _, _, yaw = slot.start
            self.events.add(
                0.0, "spawn", robot=name, x=round(x, 3), y=round(y, 3), yaw=round(yaw, 3)
            )

    def _make_comm(self) -> CommService:
        return CommService(
            self.cfg,
            session=self.session,
            client=self.client,
            classify=self.scene.classify,
            positions=antenna_positions(self.slots),
            events=self.events,
        )

    def _make_coverage(self, cover: TruthGrid) -> CoverageMonitor:
        return CoverageMonitor(
            occupied=cover.occupied,
            traversable=cover.traversable,
            origin=cover.origin,
            resolution=cover.resolution,
            starts_xy=[s.start[:2] for s in self.slots.values()],
            robot_radius_m=self.model.radius_m,
            robots=list(self.slots),
            target=self.cfg.run.until_coverage,
        )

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
        robot = Robot.spawn(
            self.client,
            self.model,
            name=name,
            x=x,
            y=y,
            yaw=yaw,
            ground_z=height_at(self.spec, x, y),
        )
        robot.track_acceleration = self.cfg.sensors.imu.enabled
        pubs = {
            topic: reliable(self.session, keys.robot(self.world, name, topic))
            for topic in ("scan", "odom", "imu", "camera/stereo")
        }
        return self._fresh_slot(index, name, robot, pubs)

    def _fresh_slot(
        self, index: int, name: str, robot: Robot, pubs: dict[str, zenoh.Publisher]
    ) -> RobotSlot:
        """A slot with new sensor models (noise streams seeded per robot and episode)."""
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
        return RobotSlot(
            name=name,
            robot=robot,
            lidar=lidar,
            odom=WheelOdometry(sensors.odom, self.model, rng=np.random.default_rng(seed + 2)),
            imu=ImuModel(sensors.imu, rng=np.random.default_rng(seed + 3)),
            camera=camera,
            odom_rate=SimRate(sensors.odom.rate_hz),
            imu_rate=SimRate(sensors.imu.rate_hz),
            camera_rate=SimRate(sensors.camera.rate_hz) if camera else None,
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
            if msg.episode != self.episode:  # an answer to the previous episode's clock
                self.drops.add("stale_episode")
                return
            self._pending_cmds[msg.robot] = msg
            if isinstance(msg.radio_sent, dict):  # lockstep: peers' packets, for the next clock
                self._radio_sent[msg.robot] = msg.radio_sent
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
            encode(StartPose(robot=name, x=x, y=y, z=z, roll=roll, pitch=pitch, yaw=yaw)),
        )

    def _on_reset(self, query: zenoh.Query) -> None:
        """Queue a reset for the loop; the reply waits until the new episode is ready."""
        payload = query.payload.to_bytes() if query.payload is not None else b""
        msg = decode(payload, Control, self.drops)
        error = None
        seed = None
        if msg is None or msg.command != "reset":
            error = "expected a ctl message with command 'reset'"
        else:
            seed = msg.args.get("seed")
            if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
                error = f"seed must be an integer or nil, got {seed!r}"
            elif seed is not None and not 0 <= seed < 2**63:
                error = f"seed must be in [0, 2**63), got {seed}"
            elif seed is not None and self.cfg.world.file is not None:
                error = "the world comes from a file (world.file): a reset cannot take a seed"
        with self._lock:
            if error is None and (self._finished or self.stop_reason is not None):
                error = "the run is over"
            if error is None and self._reset_req is not None:
                error = "a reset is already in progress"
            if error is None:
                self._reset_req = ResetRequest(query, seed, time.monotonic())
                self.resets["accepted"] += 1
                self._tick_answered.notify_all()
                return
        self._reject_reset(query, error)

    def _reject_reset(self, query: zenoh.Query, error: str) -> None:
        self.resets["rejected"] += 1
        self.events.add(self.t, "reset_rejected", error=error)
        reply = Control(command="reset_rejected", args={"error": error})
        query.reply(keys.ctl(self.world, "reset"), encode(reply))
        query.drop()

    def _on_pose(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), PoseEstimate, self.drops)
        if msg is None or msg.robot not in self.estimates:
            return
        if msg.matrix.shape != (4, 4) or not np.all(np.isfinite(msg.matrix)):
            self.drops.add("malformed")
            return
        with self._lock:
            if not self._stale(msg.episode):
                self.estimates[msg.robot].append((msg.stamp, msg.matrix.copy(), msg.status))

    def _on_map(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), LocalMap, self.drops)
        if msg is None or msg.robot not in self.slots:
            return
        with self._lock:
            if self._stale(msg.episode):
                return
            coverage = self.coverage
        # Absorbed before it is stored: a map the loop sees has been counted
        with self._coverage_lock:
            coverage.absorb({msg.robot: msg})
        with self._lock:
            if msg.episode == self.episode:
                self.maps[msg.robot] = msg
                self._tick_answered.notify_all()  # coverage may be waiting for it

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Status, self.drops)
        if msg is not None and msg.robot in self.slots:
            with self._lock:
                if self._stale(msg.episode):
                    return
                self.final_status[msg.robot] = msg
                self._tick_answered.notify_all()

    def _stale(self, episode: int) -> bool:
        """A message of another episode (in flight across a reset): count it and drop it.

        Call with ``self._lock`` held: the reset moves the episode on under the same lock."""
        if episode == self.episode:
            return False
        self.drops.add("stale_episode")
        return True

    # ------------------------------------------------------------------ the loop

    def wait_for_agents(self) -> bool:
        if not self.cfg.run.wait_for_agents:
            return True
        deadline = time.monotonic() + self.cfg.run.startup_timeout_s
        expected = set(self.slots)
        # Joined (liveliness), then a handshake: tick 0 is sent until every agent answers it,
        # which proves both directions of the data path are routed before sim time starts.
        # After a reset the same handshake tells the agents a new episode has begun.
        answered: set[str] = set()
        next_hello = next_stats = 0.0
        hello = encode(
            Clock(
                stamp=0.0,
                tick=0,
                control_dt=self.cfg.run.control_dt_s,
                mode=self.cfg.run.mode,
                running=True,
                scan_seq={},
                odom_seq={},
                episode=self.episode,
            )
        )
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
                    self.pub_clock.put(hello)
                self._tick_answered.wait(timeout=min(left, 0.1))
                answered = {n for n, c in self._pending_cmds.items() if c.tick == 0}
            self._pending_cmds.clear()
        return True

    def run(self) -> dict:
        cfg = self.cfg.run
        steps_per_tick = round(cfg.control_dt_s / cfg.physics_dt_s)
        total_ticks = math.ceil(cfg.duration_s / cfg.control_dt_s - 1e-9)
        self._publish_stats("waiting", 0.0)
        self._warm_up_caster()
        joined = self.wait_for_agents()
        self.events.add(0.0, "start", mode=cfg.mode, robots=sorted(self.slots), joined=joined)
        if not joined:
            self.stop_reason = "agents did not join"
        # No prefetch yet: most runs are one episode, and building a world in a thread costs
        # seconds of CPU and the GIL while the robots start; every reset starts the next one
        wall0 = last_stats = time.monotonic()
        traj_rate = SimRate(cfg.trajectory_rate_hz)
        coverage_rate = SimRate(1.0)  # issue 6: one coverage sample per sim second
        self._record(traj_rate)
        self.stages.restart()
        try:
            while self.stop_reason is None and self.tick < total_ticks:
                if self._reset_req is not None:  # issue 7: the next episode, between ticks
                    if not self._reset_episode(wall0):
                        break
                    wall0 = last_stats = time.monotonic()
                    traj_rate = SimRate(cfg.trajectory_rate_hz)
                    coverage_rate = SimRate(1.0)
                    self._record(traj_rate)
                    self.stages.restart()
                    continue
                self._apply_commands()
                self.stages.lap("commands")
                for _ in range(steps_per_tick):
                    self._physics_step()
                    self._record(traj_rate)
                    self.stages.lap("trajectory")
                self.tick += 1
                self.stage_sim_s += cfg.control_dt_s
                self.comm.step(self.t)  # link table before the tick's clock (issue 5)
                self.stages.lap("comm")
                self._publish_tick()
                self.stages.lap("clock")
                if cfg.mode == "lockstep":
                    self._await_answers()
                elif cfg.mode == "realtime":
                    ahead = self.t - (time.monotonic() - wall0)
                    if ahead > 0:
                        time.sleep(ahead)
                self.stages.lap("waits")
                self._sample_coverage(coverage_rate)  # issue 6
                self.stages.lap("coverage")
                now = time.monotonic()
                if now - last_stats >= 1.0:
                    self._publish_stats("running", now - wall0)
                    last_stats = now
                self.stages.lap("stats")
        except KeyboardInterrupt:
            self.stop_reason = "interrupted"
        wall = time.monotonic() - wall0
        with self._lock:
            reason = self.stop_reason = self.stop_reason or "duration reached"
            self._finished = True
            pending, self._reset_req = self._reset_req, None
        if pending is not None:
            self._reject_reset(pending.query, f"the run is over ({reason})")
        self.events.add(self.t, "stop", reason=reason)
        self.pub_clock.put(
            encode(
                Clock(
                    stamp=self.t,
                    tick=self.tick,
                    control_dt=cfg.control_dt_s,
                    mode=cfg.mode,
                    running=False,
                    scan_seq={},
                    odom_seq={},
                    episode=self.episode,
                )
            )
        )
        self._await_final_status()
        self._publish_stats("done", wall)
        return self._finish(wall, reason, joined)

    # ------------------------------------------------------------------ episodes (issue 7)

    def _plan(self, seed: int) -> WorldPlan:
        """The world of an episode: generated from ``seed`` (or the world file), its starts
        and the truth lattice coverage is measured on. Pure computation: runs in a thread."""
        if self.cfg.world.file is not None:
            spec = WorldSpec.load(self.cfg.world.file)
            seed = spec.seed if spec.seed is not None else self.base_world_seed
        else:
            spec = generate_world(self.cfg.world, seed=seed, robot_radius_m=self.model.radius_m)
        poses = start_poses(self.cfg.robots, spec, robot_radius_m=self.model.radius_m)
        cover = truth_grid(spec, resolution=self.cfg.agent.mapping.resolution_m, robot=self.model)
        return WorldPlan(spec, int(seed), poses, cover)

    def _start_prefetch(self) -> None:
        """Build the world the next reset most likely asks for while this episode runs: the
        next default one, or after a reset that named seed S, the world of S + 1 (clients that
        count their seeds up). Called after each reset only, never in the first episode: a run
        that resets once has shown it will reset again, one that never does pays nothing."""
        guess = (
            episode_world_seed(self.base_world_seed, self.episode + 1)
            if self._named_seed is None
            else self._named_seed + 1
        )
        self._prefetch = PlanPrefetch(guess, self._plan)

    def _take_plan(self, seed: int | None) -> WorldPlan:
        self._named_seed = seed
        if seed is None:
            seed = episode_world_seed(self.base_world_seed, self.episode + 1)
        prefetch, self._prefetch = self._prefetch, None
        if prefetch is not None and prefetch.seed == seed:
            return prefetch.take()
        return self._plan(seed)

    def _episode_record(self, reason: str, cov: dict, wall_s: float) -> dict:
        return {
            "episode": self.episode,
            "world_seed": self.world_seed,
            "sim_time_s": round(self.t, 6),
            "ticks": self.tick,
            "coverage": cov["coverage"],
            "exploration_time_s": cov["exploration_time_s"],
            "stop_reason": reason,
            "wall_time_s": round(wall_s, 3),
        }

    def _reset_episode(self, wall0: float) -> bool:
        """Start the next episode in place; False when the agents did not re-join."""
        req = self._reset_req
        assert req is not None
        times: dict[str, float] = {}
        t0 = time.perf_counter()

        # The new world first: a world that cannot be built leaves this episode running
        try:
            plan = self._take_plan(req.seed)
        except Exception as exc:  # a bad seed or world file: answered, never a crash
            with self._lock:
                self._reset_req = None
            self._reject_reset(req.query, f"cannot build the world: {exc}")
            self._start_prefetch()
            return True
        times["world_s"] = time.perf_counter() - t0

        # Close the ending episode: its record goes to summary.json and the event log
        with self._lock:
            maps = dict(self.maps)
        with self._coverage_lock:
            self.coverage.sample(self.t, maps)
        record = self._episode_record("reset", self.coverage.summary(), time.monotonic() - wall0)
        self.episodes.append(record)
        self.events.add(self.t, "episode_end", **record)

        # Scene, robots back at the start layout with fresh sensor models, the caster
        t1 = time.perf_counter()
        self.scene.remove()
        self.spec = plan.spec
        self.spec.save(self.run_dir / "world.json")
        self.scene = build_scene(self.client, self.spec)
        with self._lock:  # the episode moves on: from now on older messages are stale
            self.episode += 1
            self.world_seed = plan.seed
            self.t, self.tick = 0.0, 0
            self._pending_cmds.clear()
            self.maps.clear()
            self.final_status.clear()
            self.estimates = {n: [] for n in self.slots}
        for i, (name, (x, y, yaw)) in enumerate(zip(list(self.slots), plan.poses, strict=True)):
            old = self.slots[name]
            old.robot.reset_pose(x, y, yaw, ground_z=height_at(self.spec, x, y))
            self.slots[name] = self._fresh_slot(i, name, old.robot, old.pubs)
        self.events.add(0.0, "episode_start", episode=self.episode, world_seed=self.world_seed)
        self._note_starts()
        times["scene_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()  # same robots: only the static scene is re-read
        self.caster.sync_static(**self._caster_options(self.cfg.sensors.lidar.backend))
        times["caster_s"] = time.perf_counter() - t2

        # Comm service and coverage monitor start over
        t3 = time.perf_counter()
        self.comm.close()
        self.comm = self._make_comm()
        self._radio_sent = {}  # the agents' radios restart their counts
        self.coverage = self._make_coverage(plan.cover)
        times["metrics_s"] = time.perf_counter() - t3

        # The agents re-join through the tick-0 handshake; then the reply
        t4 = time.perf_counter()
        joined = self.wait_for_agents()
        times["handshake_s"] = time.perf_counter() - t4
        wall = time.monotonic() - req.received
        with self._lock:
            self._reset_req = None
        self.events.add(
            0.0,
            "reset",
            episode=self.episode,
            world_seed=self.world_seed,
            wall_s=round(wall, 4),
            joined=joined,
            **{k: round(v, 4) for k, v in times.items()},
        )
        if not joined:
            with self._lock:
                self.stop_reason = self.stop_reason or "agents did not re-join after a reset"
            self._reject_reset(req.query, self.stop_reason)
            return False
        self.resets["done"] += 1
        done = {"episode": self.episode, "world_seed": self.world_seed, "wall_s": wall}
        req.query.reply(
            keys.ctl(self.world, "reset"), encode(Control(command="reset_done", args=done))
        )
        req.query.drop()  # the reply is final: the caller's get returns now
        self._start_prefetch()
        return True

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
        self.stages.lap("drive")
        p.stepSimulation(physicsClientId=self.client)
        self.stages.lap("physics")
        self.t += dt
        # The columns due since the last cast, every cast_every_steps physics steps
        every = self.cfg.sensors.lidar.cast_every_steps
        steps = round(self.t / dt)
        cast = steps % every == 0
        if cast:
            self.caster.update_dynamic()
            self.stages.lap("caster_sync")
            self._fire_lidars((steps - every) * dt, every * dt)
            self.stages.lap("lidar")
        for slot in self.slots.values():
            self._sense(slot)
        self.stages.lap("sensors")
        if steps % self.cfg.run.contact_every_steps == 0:
            for slot in self.slots.values():
                self._count_contacts(slot)
            self.stages.lap("contacts")

    def _warm_up_caster(self) -> None:
        """Cast one beam per lidar the way a physics step does, and throw it away: on a fresh
        install the caster's numba kernels compile on their first call (about 13 CPU-s), and
        that belongs to the start-up, while the agents start too, not to the first tick, where
        an agent waiting out a 30 s tick on a loaded machine took the world for dead."""
        slots = [s for s in self.slots.values() if s.lidar is not None]
        if not slots:
            return
        t0 = time.monotonic()
        poses = [s.robot.link_pose(self.model.lidar_link) for s in slots]
        origins = np.array([pos for pos, _ in poses], dtype=np.float64)
        dirs = np.array([rot[:, 0] for _, rot in poses], dtype=np.float64)
        max_range = slots[0].lidar.cfg.max_range_m
        bodies = [s.robot.body_id for s in slots]
        self.caster.update_dynamic()
        self.caster.cast_fans(origins, dirs, [1] * len(slots), max_range, exclude_robots=bodies)
        self.caster.cast(origins[:1], dirs[:1], max_range, exclude_robot=bodies[0])
        self.events.add(0.0, "caster_warm_up", wall_s=round(time.monotonic() - t0, 3))

    def _fire_lidars(self, t0: float, dt: float) -> None:
        """Every robot's lidar columns due in [t0, t0 + dt), from its pose now, in one cast
        (``fire_lidars``); completed sweeps are published. A cast that spans several physics
        steps turns each column to the heading of its firing time, from the previous cast's
        pose."""
        slots = [s for s in self.slots.values() if s.lidar is not None]
        if not slots:
            return
        lidar_link = self.model.lidar_link
        poses = [s.robot.link_pose(lidar_link) for s in slots]
        previous = None
        if self.cfg.sensors.lidar.cast_every_steps > 1:
            previous = [s.lidar_pose or pose for s, pose in zip(slots, poses, strict=True)]
            for slot, pose in zip(slots, poses, strict=True):
                slot.lidar_pose = pose
        done = fire_lidars(
            [s.lidar for s in slots],
            poses,
            self.caster,
            t_start=t0,
            dt=dt,
            exclude_robots=[s.robot.body_id for s in slots],
            previous_poses=previous,
            substeps=self.cfg.sensors.lidar.cast_every_steps,
        )
        for slot, scan in zip(slots, done, strict=True):
            if scan is not None:
                self._publish_scan(slot, scan)

    def _sense(self, slot: RobotSlot) -> None:
        """Odometry, IMU and camera, each at its own rate."""
        robot, model = slot.robot, self.model
        if slot.odom_rate.due(self.t):
            x, y, yaw, v, w = slot.odom.update(*robot.wheel_speeds(), slot.odom_rate.period)
            slot.odom_seq += 1
            slot.pubs["odom"].put(
                encode(
                    Odom(
                        robot=slot.name,
                        stamp=self.t,
                        seq=slot.odom_seq,
                        x=x,
                        y=y,
                        yaw=yaw,
                        v=v,
                        w=w,
                        episode=self.episode,
                    )
                )
            )
        if self.cfg.sensors.imu.enabled and slot.imu_rate.due(self.t):
            gyro, accel = slot.imu.measure(
                rotation=robot.rotation(),
                angular_velocity_world=robot.body_twist()[1],
                linear_acceleration_world=robot.linear_acceleration(),
            )
            slot.imu_seq += 1
            slot.pubs["imu"].put(
                encode(
                    Imu(
                        robot=slot.name,
                        stamp=self.t,
                        seq=slot.imu_seq,
                        gyro=gyro,
                        accel=accel,
                        episode=self.episode,
                    )
                )
            )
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
                        robot=slot.name,
                        stamp=self.t,
                        seq=slot.cam_seq,
                        left=left,
                        right=right,
                        depth=depth,
                        hfov_deg=cam.hfov_deg,
                        baseline_m=cam.baseline_m,
                        episode=self.episode,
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
            episode=self.episode,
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

    def _record(self, rate: SimRate) -> None:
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
        self.pub_truth.put(
            encode(
                TruthPoses(stamp=self.t, names=names, poses=np.asarray(poses), episode=self.episode)
            )
        )

    def _publish_tick(self) -> None:
        scans = {n: s.scan_seq for n, s in self.slots.items()}
        odoms = {n: s.odom_seq for n, s in self.slots.items()}
        # Receiver -> {sender: packets sent to it}, as the senders' last answers said
        radio = {
            dst: {src: int(sent.get(dst, 0)) for src, sent in self._radio_sent.items()}
            for dst in self.slots
        }
        imu_on = self.cfg.sensors.imu.enabled
        imus = {n: s.imu_seq for n, s in self.slots.items()} if imu_on else None
        self.pub_clock.put(
            encode(
                Clock(
                    stamp=self.t,
                    tick=self.tick,
                    control_dt=self.cfg.run.control_dt_s,
                    mode=self.cfg.run.mode,
                    running=True,
                    scan_seq=scans,
                    odom_seq=odoms,
                    episode=self.episode,
                    imu_seq=imus,
                    radio_seq=radio,
                    links_seq=self._links_seq(),
                )
            )
        )

    def _await_answers(self) -> None:
        """Lockstep: wait until every live agent has answered this tick (or times out); a
        reset request ends the wait, as the tick's answers no longer matter."""
        deadline = time.monotonic() + self.cfg.run.lockstep_timeout_s
        with self._lock:
            while self.stop_reason is None and self._reset_req is None:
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

    def _sample_coverage(self, rate: SimRate) -> None:
        """Issue 6: coverage each sim second; stop at the target, or when all robots are done."""
        if not rate.due(self.t):
            return
        with self._lock:
            if self.cfg.run.mode == "lockstep":
                self._await_maps()
            maps, statuses = dict(self.maps), dict(self.final_status)
        with self._coverage_lock:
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

    def _await_maps(self) -> None:
        """Lockstep: every live agent's map of this tick before coverage is sampled (with the
        lock held). An agent publishes its map before it answers the tick, but a map is large
        and its decoding can end after the answer arrived; the sample then depended on the
        machine's timing, and the first run of a fresh install reached 95 % a second earlier
        than every later one. Robots that never sent a map are not waited for."""
        period = 1.0 / self.cfg.agent.map_rate_hz
        due = math.floor(self.t / period + 1e-6) * period - 1e-6
        deadline = time.monotonic() + self.cfg.run.lockstep_timeout_s
        while True:
            late = [n for n in self.alive if n in self.maps and self.maps[n].stamp < due]
            left = deadline - time.monotonic()
            if not late or left <= 0:
                if late:
                    self.events.add(self.t, "map_timeout", robots=sorted(late))
                return
            self._tick_answered.wait(timeout=min(left, 0.05))

    def _write_coverage(self, summary: dict, trajectories: dict[str, np.ndarray]) -> None:
        """Issue 6: last sample from the final maps, summary fields, coverage.png, team_map.png."""
        with self._lock:
            maps = dict(self.maps)
        with self._coverage_lock:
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
        starts = [k for k, ev in enumerate(events) if ev.get("event") == "episode_start"]
        events = events[starts[-1] :] if starts else events  # this episode's only
        draw_team_map(
            self.run_dir / "team_map.png",
            state=self.coverage.team_state(),
            reachable=self.coverage.reachable,
            origin=self.coverage.origin,
            resolution=self.coverage.resolution,
            trajectories=trajectories,
            link_events=link_event_points(events, trajectories),
            title=title,
            features=feature_masks(
                self.spec,
                shape=self.coverage.reachable.shape,
                origin=self.coverage.origin,
                resolution=self.coverage.resolution,
            ),
        )

    def _links_seq(self) -> int:
        """Seq of the last link table the comm service published (0: none yet)."""
        service = getattr(self, "comm", None)
        return int(getattr(service, "seq", 0)) if service is not None else 0

    def _latest_coverage(self) -> float | None:
        """The last coverage sample of this episode (None before the first)."""
        monitor = getattr(self, "coverage", None)
        if monitor is None or not monitor.tracker.curve.size:
            return None
        return monitor.tracker.latest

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
                    stamp=self.t,
                    wall_s=wall,
                    rtf=rtf,
                    state=state,
                    alive=alive,
                    expected=sorted(self.slots),
                    duration_s=self.cfg.run.duration_s,
                    episode=self.episode,
                    coverage=self._latest_coverage(),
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
            "world_cpu_ms_per_sim_s": self.stages.per_sim_s(self.stage_sim_s),
        }
        grid = truth_grid(self.spec, resolution=0.05, robot=self.model)
        self._add_slam_metrics(summary, trajectories)
        self._write_coverage(summary, trajectories)  # issue 6
        # Issue 7: the files are the last episode's; every episode has its record
        record = self._episode_record(reason, summary, wall)
        self.events.add(self.t, "episode_end", **record)
        summary.update(
            episode=self.episode,
            world_seed=self.world_seed,
            episodes=[*self.episodes, record],
            resets=dict(self.resets),
        )
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        draw_world(
            self.run_dir / "world.png",
            occupied=grid.occupied,
            origin=grid.origin,
            resolution=grid.resolution,
            steep=~grid.traversable & ~grid.occupied,
            trajectories={n: t[:, 1:3] for n, t in trajectories.items() if t.size},
            collisions={n: s.collision_xy for n, s in self.slots.items()},
            features=feature_masks(
                self.spec, shape=grid.occupied.shape, origin=grid.origin, resolution=grid.resolution
            ),
            title=f"{self.world}: {len(self.slots)} robots, {self.t:.0f} s sim "
            f"({self.cfg.run.mode}, world seed {self.world_seed}, episode {self.episode})",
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


def main(config: Config, *, run_dir: Path, zenoh_mode: str = "router") -> int:
    """Run one world to its end; the exit code is 0 when every agent joined.

    ``zenoh_mode``: ``router`` (the run's router, the default) or ``peer`` (joins the router
    of ``zenoh.connect``: several worlds on one network)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "config.yaml").exists():
        (run_dir / "config.yaml").write_text(dump_config(config))
    signal.signal(signal.SIGTERM, _raise_interrupt)
    opts = ZenohOptions(mode=zenoh_mode, listen=config.zenoh.listen, connect=config.zenoh.connect)
    server = WorldServer(config, run_dir=run_dir, zenoh_opts=opts)
    try:
        summary = server.run()
    finally:
        server.close()
    return 0 if summary["agents_joined"] else 3
