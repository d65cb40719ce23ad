"""The world server: the Zenoh shell around one world's simulation core (``world_server.sim``).

It runs a Zenoh session in router mode; agents connect to it as peers. Per control tick it
applies the robots' commands, steps the :class:`~world_server.sim.Sim` (physics, lidar columns,
odometry, IMU, camera, contacts) and publishes what it sensed, the link table and the clock; in
``lockstep`` mode the tick completes only when every live agent has answered it, so a run is
reproducible from its seed.

A run is one or more episodes (``world_server.episodes``). A query on ``usar/<w>/ctl/reset``
starts the next one in place, between two ticks, without restarting any process: a new world
(the next default seed, or the one asked for) replaces the scene, the robots go back to the
start layout, the clock, the comm service, the coverage monitor and the metrics start over,
and the agents re-join through the tick-0 handshake before the reply goes out. Every message
of an episode carries its number, so whatever was still in flight from the previous one is
dropped, not merged. At the end the result files are written (``world_server.results``).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from usar_swarm.base import access, atomic, keys
from usar_swarm.base import credentials as credentials_mod
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.config import Config, dump_config
from usar_swarm.base.eventlog import EventLog
from usar_swarm.base.messages import (
    Clock,
    CmdVel,
    Control,
    FrameReport,
    KnownVictims,
    LocalMap,
    PoseEstimate,
    StartPose,
    Status,
    WorldStats,
)
from usar_swarm.base.rates import SimRate
from usar_swarm.base.stageclock import StageClock
from usar_swarm.base.transport import ZenohOptions, guard, open_session, reliable
from usar_swarm.base.victims import reports_of
from world_server import frames, results
from world_server.comm_service import CommService, antenna_positions
from world_server.coverage import CoverageMonitor
from world_server.episodes import Episodes
from world_server.processes import ProcessLog
from world_server.sim import Sim
from world_server.victims import VictimScore
from world_server.world import TruthGrid, truth_grid
from world_server.world.victims import victims_of

SENSOR_TOPICS = ("scan", "odom", "imu", "camera/stereo", "camera/depth", "thermal")


@dataclass
class ResetRequest:
    """A reset query the world answers once the new episode is ready."""

    query: zenoh.Query
    seed: int | None
    received: float  # time.monotonic() at arrival


class WorldServer:
    def __init__(self, config: Config, *, run_dir: Path, zenoh_opts: ZenohOptions | None = None):
        self.cfg = config
        self.run_dir = run_dir
        self.world = config.run.world_name
        self.events = EventLog(run_dir / "events.jsonl")
        self.drops = DropCounter(label="world")
        self.stop_reason: str | None = None
        self._lock = threading.Lock()
        self._tick_answered = threading.Condition(self._lock)
        # The coverage monitor takes each map as it arrives, on the subscriber's thread
        # (decompressing a map releases the GIL), and the loop samples it
        self._coverage_lock = threading.Lock()
        self._pending_cmds: dict[str, CmdVel] = {}
        self._radio_sent: dict[str, dict] = {}  # robot -> its radio's packets per receiver
        self.alive: set[str] = set()
        self.tick = 0
        # Each robot's agent process: joins, leaves, and the deaths and restarts the launcher
        # reports (summary.json's processes)
        self.processes = ProcessLog(config.robots.robot_names(), events=self.events)
        self._left_since_map: set[str] = set()  # agents gone since their last map (restarts)
        self._restarting: dict[str, float] = {}  # lockstep: robot -> monotonic time to give up
        self._joined_since_clock: set[str] = set()  # agents that have not heard this tick's clock
        self._tick_clock = b""  # this tick's clock, for them
        # The main thread's CPU by stage, over every episode's sim time (summary.json)
        self.stages = StageClock()
        self.stage_sim_s = 0.0

        # The session, and each robot's sensor keys
        self.session = open_session(
            zenoh_opts
            or ZenohOptions(mode="router", listen=config.zenoh.listen, connect=config.zenoh.connect)
        )
        try:
            self._set_up(config, run_dir)
        except BaseException:
            # A world that cannot be built exits with its error instead of hanging on the
            # session's threads
            self.session.close()
            raise

    def _set_up(self, config: Config, run_dir: Path) -> None:
        """The sim core, episodes, Zenoh entities, comm model and coverage of the world."""
        names = config.robots.robot_names()
        self.pubs = {
            name: {
                topic: reliable(self.session, keys.robot(self.world, name, topic))
                for topic in SENSOR_TOPICS
            }
            for name in names
        }
        # The simulation core: physics, robots and sensors; what it senses goes out on Zenoh
        self.sim = Sim.from_config(
            config, publish=self._publish, laps=self.stages, events=self.events
        )
        self.sim.spec.save(run_dir / "world.json")
        self.model = self.sim.model

        # Episodes: 0 is the config's world; each reset starts the next one in place
        spec_seed = self.sim.spec.seed
        self.episodes = Episodes(
            config,
            model=self.model,
            first_world_seed=spec_seed if spec_seed is not None else config.world_seed,
        )
        self._reset_req: ResetRequest | None = None
        self._finished = False

        # Zenoh entities of the world itself
        self.pub_clock = reliable(self.session, keys.clock(self.world))
        self.pub_truth = reliable(self.session, keys.truth(self.world, "poses"))
        self.pub_stats = self.session.declare_publisher(keys.metrics(self.world))
        self._config_yaml = dump_config(config).encode()
        # Every callback guarded: a handler's exception is counted, never fatal
        sub, query = self._subscribe, self._queryable
        self._subs = [
            sub(keys.robot_any(self.world, "cmd_vel"), "cmd_vel", self._on_cmd),
            sub(keys.ctl(self.world, "*"), "ctl", self._on_ctl),
            self.session.liveliness().declare_subscriber(
                keys.alive_any(self.world), guard("alive", self._on_alive, self.drops), history=True
            ),
        ]
        self._token = self.session.liveliness().declare_token(keys.world_alive(self.world))
        self._queryables = [
            query(keys.config(self.world), "config", self._on_query),
            query(keys.robot_any(self.world, "start"), "start", self._on_start),
            query(keys.ctl(self.world, "reset"), "reset", self._on_reset),
            query(keys.robot_any(self.world, "last_map"), "last_map", self._on_last_map),
        ]
        self.estimates: dict[str, list[tuple[float, np.ndarray, str]]] = {n: [] for n in names}
        self.maps: dict[str, LocalMap] = {}  # in the world frame, for the metrics
        self.resume_maps: dict[str, LocalMap] = {}  # as sent, in the robot's frame
        self.final_status: dict[str, Status] = {}
        self._subs += [
            sub(keys.robot_any(self.world, "pose"), "pose", self._on_pose),
            sub(keys.robot_any(self.world, "map"), "map", self._on_map),
            sub(keys.robot_any(self.world, "status"), "status", self._on_status),
            sub(keys.robot_any(self.world, "victims"), "victims", self._on_victims),
            sub(keys.robot_any(self.world, "frames"), "frames", self._on_frames),
        ]
        self.victims = self._make_victim_score()
        self.frame_scores = self._make_frame_scores()
        # Communication model: link tables, scenario and run-time injection
        self.comm = self._make_comm()
        # Coverage of the reachable free floor, on the agents' map lattice
        self.coverage = self._make_coverage(
            truth_grid(
                self.sim.spec, resolution=config.agent.mapping.resolution_m, robot=self.model
            )
        )

    @property
    def t(self) -> float:
        """Sim time of the current episode."""
        return self.sim.t

    @property
    def episode(self) -> int:
        return self.episodes.number

    # ------------------------------------------------------------------ setup helpers

    def _subscribe(self, key: str, name: str, handler: object) -> zenoh.Subscriber:
        return self.session.declare_subscriber(key, guard(name, handler, self.drops))  # type: ignore[arg-type]

    def _queryable(self, key: str, name: str, handler: object) -> zenoh.Queryable:
        return self.session.declare_queryable(key, guard(name, handler, self.drops))  # type: ignore[arg-type]

    def _own_robot(self, sample: zenoh.Sample, robot: str) -> bool:
        """A robot's message on its own key, of a robot of this world; else counted."""
        key = str(sample.key_expr)
        if robot in self.sim.robots and keys.robot_name_of(key) == robot:
            return True
        self.drops.add("unknown_robot", key=key)
        return False

    def _publish(self, robot: str, topic: str, msg: object) -> None:
        """The sim's readings go out on the robot's own keys."""
        self.pubs[robot][topic].put(encode(msg))

    def _make_comm(self) -> CommService:
        return CommService(
            self.cfg,
            session=self.session,
            client=self.sim.client,
            classify=self.sim.scene.classify,
            positions=antenna_positions(self.sim.robots),
            events=self.events,
        )

    def _make_victim_score(self) -> VictimScore:
        """This episode's victims, scored from the agents' lists."""
        truth = {v.id: v.xy for v in victims_of(self.sim.spec)}
        radius = self.cfg.agent.victims.merge_radius_m
        return VictimScore(truth, list(self.sim.robots), merge_radius_m=radius)

    def _believed_start(self, name: str) -> frames.Pose6:
        start = self.sim.robots[name].start
        return frames.believed_start(self.cfg, name, start, episode=self.episode)

    def _world_from_frame(self, name: str) -> np.ndarray | None:
        """``T_world_frame`` of a robot that maps in its own frame (None: the world's)."""
        if not self.cfg.robots.own_frames:
            return None
        return frames.world_from_frame(self.sim.robots[name].start, self._believed_start(name))

    def _make_frame_scores(self) -> frames.FrameScores:
        found = {n: self._world_from_frame(n) for n in self.sim.robots}
        return frames.FrameScores({n: t for n, t in found.items() if t is not None})

    def _make_coverage(self, cover: TruthGrid) -> CoverageMonitor:
        return CoverageMonitor(
            occupied=cover.occupied,
            traversable=cover.traversable,
            origin=cover.origin,
            resolution=cover.resolution,
            starts_xy=[(r.start[0], r.start[1]) for r in self.sim.robots.values()],
            robot_radius_m=self.model.radius_m,
            robots=list(self.sim.robots),
            target=self.cfg.run.until_coverage,
        )

    # ------------------------------------------------------------------ zenoh callbacks

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = decode(sample.payload.to_bytes(), CmdVel, self.drops, key=key)
        if msg is None or not self._own_robot(sample, msg.robot):
            return
        with self._lock:
            if msg.episode != self.episode:  # an answer to the previous episode's clock
                self.drops.add("stale_episode", key=key)
                return
            if msg.tick > self.tick:  # answers a tick that was never published
                self.drops.add("seq_window", key=key)
                return
            self._pending_cmds[msg.robot] = msg
            if isinstance(msg.radio_sent, dict):  # lockstep: peers' packets, for the next clock
                self._radio_sent[msg.robot] = msg.radio_sent
            self._tick_answered.notify_all()

    def _on_ctl(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = decode(sample.payload.to_bytes(), Control, self.drops, key=key)
        if msg is None:
            return
        if msg.command == "stop":
            with self._lock:
                self.stop_reason = self.stop_reason or str(msg.args.get("reason", "stop requested"))
                self._tick_answered.notify_all()
        elif msg.command == "process":  # the launcher saw an agent's process die or restart
            with self._lock:
                error = self.processes.report(self.t, msg.args)
                robot, event = str(msg.args.get("robot", "")), msg.args.get("event")
                if error is None and self.cfg.run.mode == "lockstep":
                    if event == "restarted":  # the clock waits for it to rejoin
                        self._restarting[robot] = time.monotonic() + self.cfg.run.startup_timeout_s
                    elif event == "given_up":
                        self._restarting.pop(robot, None)
                self._tick_answered.notify_all()
            if error is not None:
                self.drops.add("bad_process_report", key=key)
        else:
            self.drops.add("unknown_command", key=key)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if name not in self.sim.robots:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(name)
                self._restarting.pop(name, None)
                self._joined_since_clock.add(name)
                self.events.add(self.t, "agent_joined", robot=name)
                self.processes.joined(name)
            else:
                # Not waited for from now on: lockstep goes on without it (its robot stops on
                # the command watchdog) until it rejoins
                self.alive.discard(name)
                self._left_since_map.add(name)
                self.events.add(self.t, "agent_left", robot=name)
                self.processes.left(name)
            self._tick_answered.notify_all()

    def _on_query(self, query: zenoh.Query) -> None:
        query.reply(keys.config(self.world), self._config_yaml)

    def _on_start(self, query: zenoh.Query) -> None:
        """The robot's start pose; once the clock runs (an agent that rejoins after its process
        was restarted) also its true pose at the last trajectory sample."""
        name = keys.robot_name_of(str(query.key_expr))
        robot = self.sim.robots.get(name)
        if robot is None or not robot.start:
            return
        x, y, z, roll, pitch, yaw = self._believed_start(name)
        with self._lock:
            rejoin = self.tick > 0 and bool(robot.trajectory)
            current = None
            if rejoin:
                _, cx, cy, cyaw, cz, croll, cpitch = robot.trajectory[-1]
                pose: frames.Pose6 = (cx, cy, cz, croll, cpitch, cyaw)
                t_w_f = self._world_from_frame(name)
                if t_w_f is not None:  # in the robot's own frame, as its start is
                    pose = frames.pose_in_frame(pose, t_w_f)
                current = [float(v) for v in pose]
            episode = self.episode
        msg = StartPose(
            robot=name,
            x=x,
            y=y,
            z=z,
            roll=roll,
            pitch=pitch,
            yaw=yaw,
            episode=episode,
            rejoin=rejoin,
            current=current,
        )
        query.reply(keys.robot(self.world, name, "start"), encode(msg))

    def _on_last_map(self, query: zenoh.Query) -> None:
        """The robot's last map of this episode, for an agent that resumes from it; no reply
        when it sent none."""
        name = keys.robot_name_of(str(query.key_expr))
        with self._lock:
            last = self.resume_maps.get(name)
        if last is not None:
            query.reply(keys.robot(self.world, name, "last_map"), encode(last))

    def _on_reset(self, query: zenoh.Query) -> None:
        """Queue a reset for the loop; the reply waits until the new episode is ready."""
        payload = query.payload.to_bytes() if query.payload is not None else b""
        msg = decode(payload, Control, self.drops, key=keys.ctl(self.world, "reset"))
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
                self.episodes.resets["accepted"] += 1
                self._tick_answered.notify_all()
                return
        self._reject_reset(query, error)

    def _reject_reset(self, query: zenoh.Query, error: str) -> None:
        self.episodes.resets["rejected"] += 1
        self.events.add(self.t, "reset_rejected", error=error)
        reply = Control(command="reset_rejected", args={"error": error})
        query.reply(keys.ctl(self.world, "reset"), encode(reply))
        query.drop()

    def _on_pose(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), PoseEstimate, self.drops, key=str(sample.key_expr))
        if msg is None or not self._own_robot(sample, msg.robot):
            return
        t_w_f = self._world_from_frame(msg.robot)
        if t_w_f is not None:  # the robot's own frame, re-expressed in the world's
            msg = frames.pose_to_world(msg, t_w_f)
        with self._lock:
            if not self._stale(msg.episode):
                self.estimates[msg.robot].append((msg.stamp, msg.matrix.copy(), msg.status))

    def _on_frames(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), FrameReport, self.drops, key=str(sample.key_expr))
        if msg is None or not self._own_robot(sample, msg.robot):
            return
        with self._lock:
            self.frame_scores.absorb(msg)

    def _on_map(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), LocalMap, self.drops, key=str(sample.key_expr))
        if msg is None or not self._own_robot(sample, msg.robot):
            return
        sent = msg  # in the robot's own frame: what it resumes from if its agent restarts
        t_w_f = self._world_from_frame(msg.robot)
        if t_w_f is not None:  # the robot's own frame, re-expressed on the world's lattice
            cov = self.coverage
            msg = frames.map_to_world(
                msg, t_w_f, world_origin=cov.origin, world_shape=cov.reachable.shape
            )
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
                self.resume_maps[msg.robot] = sent
                self._left_since_map.discard(msg.robot)
                self._tick_answered.notify_all()  # coverage may be waiting for it

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Status, self.drops, key=str(sample.key_expr))
        if msg is not None and self._own_robot(sample, msg.robot):
            with self._lock:
                if self._stale(msg.episode):
                    return
                self.final_status[msg.robot] = msg
                self._tick_answered.notify_all()

    def _on_victims(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = decode(sample.payload.to_bytes(), KnownVictims, self.drops, key=key)
        if msg is None or not self._own_robot(sample, msg.robot):
            return
        with self._lock:
            if not self._stale(msg.episode):
                self.victims.observe(msg.robot, msg.stamp, reports_of(msg))

    def _stale(self, episode: int) -> bool:
        """A message of another episode (in flight across a reset): count it and drop it.

        Call with ``self._lock`` held: the reset moves the episode on under the same lock."""
        if episode == self.episode:
            return False
        self.drops.add("stale_episode")
        return True

    # ------------------------------------------------------------------ the loop

    # ------------------------------------------------------------------ the loop

    def wait_for_agents(self) -> bool:
        if not self.cfg.run.wait_for_agents:
            return True
        deadline = time.monotonic() + self.cfg.run.startup_timeout_s
        expected = set(self.sim.robots)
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
        warm_up_s = self.sim.warm_up_caster()
        if warm_up_s is not None:
            self.events.add(0.0, "caster_warm_up", wall_s=round(warm_up_s, 3))
        joined = self.wait_for_agents()
        self.events.add(0.0, "start", mode=cfg.mode, robots=sorted(self.sim.robots), joined=joined)
        if not joined:
            self.stop_reason = self.stop_reason or "agents did not join"
        # No prefetch yet: most runs are one episode, and building a world in a thread costs
        # seconds of CPU and the GIL while the robots start; every reset starts the next one
        wall0 = last_stats = time.monotonic()
        traj_rate = SimRate(cfg.trajectory_rate_hz)
        coverage_rate = SimRate(1.0)  # one coverage sample per sim second
        flush_rate = SimRate(1.0 / cfg.flush_interval_s, start=cfg.flush_interval_s)
        self._record(traj_rate)
        self.stages.restart()
        try:
            while self.stop_reason is None and self.tick < total_ticks:
                if self._reset_req is not None:  # the next episode, between ticks
                    if not self._reset_episode(wall0):
                        break
                    wall0 = last_stats = time.monotonic()
                    traj_rate = SimRate(cfg.trajectory_rate_hz)
                    coverage_rate = SimRate(1.0)
                    flush_rate = SimRate(1.0 / cfg.flush_interval_s, start=cfg.flush_interval_s)
                    self._record(traj_rate)
                    self.stages.restart()
                    continue
                # Commands, physics and sensing
                self._apply_commands()
                self.stages.lap("commands")
                for _ in range(steps_per_tick):
                    self.sim.step()
                    self._record(traj_rate)
                    self.stages.lap("trajectory")
                self.tick += 1
                self.stage_sim_s += cfg.control_dt_s
                # The link table, then the tick's clock
                self.comm.step(self.t)
                self.stages.lap("comm")
                self._publish_tick()
                self.stages.lap("clock")
                # Lockstep: the agents' answers; realtime: the wall clock
                if cfg.mode == "lockstep":
                    self._await_answers()
                elif cfg.mode == "realtime":
                    ahead = self.t - (time.monotonic() - wall0)
                    if ahead > 0:
                        time.sleep(ahead)
                self.stages.lap("waits")
                # Coverage and statistics
                self._sample_coverage(coverage_rate)
                self.stages.lap("coverage")
                now = time.monotonic()
                if now - last_stats >= 1.0:
                    self._publish_stats("running", now - wall0)
                    last_stats = now
                self.stages.lap("stats")
                # What was recorded so far, on disk: a world that dies leaves it behind
                if flush_rate.due(self.t):
                    results.write_tracks(self.run_dir, self.sim.robots, compress=False)
                    self.stages.lap("flush")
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

    def _apply_commands(self) -> None:
        """Apply the newest command of each robot, stamped with the world's sim time."""
        with self._lock:
            cmds, self._pending_cmds = self._pending_cmds, {}
        for name, cmd in cmds.items():
            self.sim.command(name, v=cmd.v, w=cmd.w, tick=cmd.tick)

    def _record(self, rate: SimRate) -> None:
        """The true poses, at the trajectory rate: recorded and published."""
        if rate.due(self.t):
            self.pub_truth.put(encode(self.sim.record_truth()))

    def _publish_tick(self) -> None:
        robots = self.sim.robots
        scans = {n: r.scan_seq for n, r in robots.items()}
        odoms = {n: r.odom_seq for n, r in robots.items()}
        # Receiver -> {sender: packets sent to it}, as the senders' last answers said
        radio = {
            dst: {src: int(sent.get(dst, 0)) for src, sent in self._radio_sent.items()}
            for dst in robots
        }
        imu_on = self.cfg.sensors.imu.enabled
        imus = {n: r.imu_seq for n, r in robots.items()} if imu_on else None
        depth_on = self.cfg.sensors.depth_camera.enabled
        depths = {n: r.depth_seq for n, r in robots.items()} if depth_on else None
        with self._lock:
            self._joined_since_clock.clear()
        self._tick_clock = encode(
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
                links_seq=self.comm.seq,
                depth_seq=depths,
                thermal_seq=dict(self.sim.thermal.seq) if self.sim.thermal else None,
            )
        )
        self.pub_clock.put(self._tick_clock)

    def _await_answers(self) -> None:
        """Lockstep: wait until every live agent has answered this tick (or times out), and
        every agent the launcher is restarting has rejoined (or its ``run.startup_timeout_s``
        ran out): the team loses no sim time to a restart. A reset request ends the wait, as
        the tick's answers no longer matter."""
        deadline = time.monotonic() + self.cfg.run.lockstep_timeout_s
        next_resend = 0.0
        with self._lock:
            while self.stop_reason is None and self._reset_req is None:
                waiting = [
                    n
                    for n in self.alive
                    if (c := self._pending_cmds.get(n)) is None or c.tick < self.tick
                ]
                now = time.monotonic()
                if self._joined_since_clock & set(waiting) and now >= next_resend:
                    # An agent that rejoined after this tick's clock went out: it again, as the
                    # start-up handshake repeats tick 0 (the others drop a tick they answered)
                    next_resend = now + 0.2
                    self.pub_clock.put(self._tick_clock)
                for name, until in list(self._restarting.items()):
                    if now > until:
                        self.events.add(self.t, "rejoin_timeout", robot=name)
                        del self._restarting[name]
                if not waiting and not self._restarting:
                    return
                left = min(deadline if waiting else math.inf, *self._restarting.values(), math.inf)
                left -= now
                if waiting and deadline - now <= 0:
                    self.events.add(self.t, "lockstep_timeout", robots=sorted(waiting))
                    return
                self._tick_answered.wait(timeout=max(0.0, min(left, 0.5)))

    def _sample_coverage(self, rate: SimRate) -> None:
        """Coverage each sim second; stop at the target, or when all robots are done."""
        if not rate.due(self.t):
            return
        with self._lock:
            if self.cfg.run.mode == "lockstep":
                self._await_maps()
            maps, statuses = dict(self.maps), dict(self.final_status)
        with self._coverage_lock:
            value = self.coverage.sample(self.t, maps)
        target = self.cfg.run.until_coverage
        done = set(self.sim.robots) <= {
            n for n, st in statuses.items() if (st.detail.get("explore") or {}).get("done")
        }
        with self._lock:
            if self.stop_reason is not None:
                return
            seen = self.sim.thermal.first_seen if self.sim.thermal is not None else {}
            found, want = self.victims.found(seen), self.cfg.run.until_victims
            if target is not None and value >= target:
                self.stop_reason = f"coverage {value:.3f} reached the target {target}"
            elif want is not None and found >= want:
                self.stop_reason = f"{found} victims found (the target: {want})"
            elif self.cfg.run.stop_when_done and done:
                self.stop_reason = f"every robot reports exploration done (coverage {value:.3f})"

    def _await_maps(self) -> None:
        """Lockstep: every live agent's map of this tick before coverage is sampled (with the
        lock held). An agent publishes its map before it answers the tick, but a map is large
        and its decoding can end after the answer arrived; waiting for it keeps the sample
        independent of the machine's timing. Robots that never sent a map are not waited
        for, nor a restarted agent before its first map (its scans start again)."""
        period = 1.0 / self.cfg.agent.map_rate_hz
        due = math.floor(self.t / period + 1e-6) * period - 1e-6
        deadline = time.monotonic() + self.cfg.run.lockstep_timeout_s
        while True:
            late = [
                n
                for n in self.alive
                if n in self.maps and n not in self._left_since_map and self.maps[n].stamp < due
            ]
            left = deadline - time.monotonic()
            if not late or left <= 0:
                if late:
                    self.events.add(self.t, "map_timeout", robots=sorted(late))
                return
            self._tick_answered.wait(timeout=min(left, 0.05))

    def _latest_coverage(self) -> float | None:
        """The last coverage sample of this episode (None before the first)."""
        if not self.coverage.tracker.curve.size:
            return None
        return self.coverage.tracker.latest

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
                    expected=sorted(self.sim.robots),
                    duration_s=self.cfg.run.duration_s,
                    episode=self.episode,
                    coverage=self._latest_coverage(),
                )
            )
        )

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

    # ------------------------------------------------------------------ episodes

    def _reset_episode(self, wall0: float) -> bool:
        """Start the next episode in place; False when the agents did not re-join."""
        req = self._reset_req
        assert req is not None
        times: dict[str, float] = {}
        t0 = time.perf_counter()

        # The new world first: a world that cannot be built leaves this episode running
        try:
            plan = self.episodes.take_plan(req.seed)
        except Exception as exc:  # a bad seed or world file: answered, never a crash
            with self._lock:
                self._reset_req = None
            self._reject_reset(req.query, f"cannot build the world: {exc}")
            self.episodes.start_prefetch()
            return True
        times["world_s"] = time.perf_counter() - t0

        # Close the ending episode: its record goes to summary.json and the event log
        self._sample_final_coverage()
        record = self._episode_record("reset", self.coverage.summary(), time.monotonic() - wall0)
        self.episodes.records.append(record)
        self.events.add(self.t, "episode_end", **record)

        # Scene, robots back at the start layout with fresh sensor models, the caster
        t1 = time.perf_counter()
        self.sim.load_scene(plan.spec)
        plan.spec.save(self.run_dir / "world.json")
        with self._lock:  # the episode moves on: from now on older messages are stale
            self.episodes.advance(plan)
            self.sim.t, self.tick = 0.0, 0
            self._pending_cmds.clear()
            self.maps.clear()
            self.resume_maps.clear()
            self.final_status.clear()
            self.estimates = {n: [] for n in self.sim.robots}
        self.events.add(0.0, "episode_start", episode=self.episode, world_seed=plan.seed)
        self.sim.place_robots(plan.poses, episode=self.episode)
        with self._lock:
            self.frame_scores = self._make_frame_scores()
        times["scene_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()  # same robots: only the static scene is re-read
        self.sim.sync_caster()
        times["caster_s"] = time.perf_counter() - t2

        # Comm service and coverage monitor start over
        t3 = time.perf_counter()
        self.comm.close()
        self.comm = self._make_comm()
        self._radio_sent = {}  # the agents' radios restart their counts
        self.coverage = self._make_coverage(plan.cover)
        with self._lock:
            self.victims = self._make_victim_score()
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
            world_seed=self.episodes.world_seed,
            wall_s=round(wall, 4),
            joined=joined,
            **{k: round(v, 4) for k, v in times.items()},
        )
        if not joined:
            with self._lock:
                self.stop_reason = self.stop_reason or "agents did not re-join after a reset"
            self._reject_reset(req.query, self.stop_reason)
            return False
        self.episodes.resets["done"] += 1
        done = {"episode": self.episode, "world_seed": self.episodes.world_seed, "wall_s": wall}
        req.query.reply(
            keys.ctl(self.world, "reset"), encode(Control(command="reset_done", args=done))
        )
        req.query.drop()  # the reply is final: the caller's get returns now
        self.episodes.start_prefetch()
        return True

    def _episode_record(self, reason: str, cov: dict, wall_s: float) -> dict:
        return self.episodes.record(
            reason=reason, sim_t=self.t, ticks=self.tick, coverage=cov, wall_s=wall_s
        )

    def _sample_final_coverage(self) -> None:
        """One last coverage sample, from the newest maps."""
        with self._lock:
            maps = dict(self.maps)
        with self._coverage_lock:
            self.coverage.sample(self.t, maps)

    # ------------------------------------------------------------------ results

    def _finish(self, wall: float, reason: str, joined: bool) -> dict:
        """Write the run's result files (``world_server.results``); the summary."""
        robots = self.sim.robots
        label = f"{self.world}: {len(robots)} robots"
        trajectories = results.write_tracks(self.run_dir, robots)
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
            "robots": results.robot_entries(robots),
            "dropped_messages": self.drops.as_dict(),
            "dropped_by_key": self.drops.by_key_dict(),
            "handler_errors": self.drops.errors_dict(),
            "comm": self.comm.summary(self.t),
            "world_cpu_ms_per_sim_s": self.stages.per_sim_s(self.stage_sim_s),
            "processes": self.processes.summary(),
        }
        with self._lock:
            estimates = {n: list(v) for n, v in self.estimates.items()}
            maps = dict(self.maps)
            statuses = dict(self.final_status)
        if self.cfg.robots.own_frames:
            with self._lock:
                summary["frames"] = self.frame_scores.summary(self.cfg)
        results.add_agent_metrics(
            summary,
            trajectories,
            estimates=estimates,
            maps=maps,
            statuses=statuses,
            spec=self.sim.spec,
            model=self.model,
            drops=self.drops,
        )
        self._sample_final_coverage()
        with self._lock:
            victims = self._victim_summary()
        if victims is not None:
            summary["victims"] = victims
        results.add_coverage(
            summary,
            trajectories,
            coverage=self.coverage,
            spec=self.sim.spec,
            run_dir=self.run_dir,
            events_path=self.events.path,
            label=label,
            sim_t=self.t,
            victims=victims,
        )
        record = self._episode_record(reason, summary, wall)
        self.events.add(self.t, "episode_end", **record)
        summary.update(
            episode=self.episode,
            world_seed=self.episodes.world_seed,
            episodes=[*self.episodes.records, record],
            resets=dict(self.episodes.resets),
        )
        results.write_summary(self.run_dir, summary)
        mode, seed = self.cfg.run.mode, self.episodes.world_seed
        results.draw_world_png(
            self.run_dir,
            spec=self.sim.spec,
            model=self.model,
            trajectories=trajectories,
            robots=robots,
            title=f"{label}, {self.t:.0f} s sim "
            f"({mode}, world seed {seed}, episode {self.episode})",
        )
        return summary

    def _victim_summary(self) -> dict | None:
        """The victims' figures (None for a world without victims)."""
        if not self.victims.truth:
            return None
        rig = self.sim.thermal
        return self.victims.summary(
            first_detected=rig.first_seen if rig is not None else {},
            sensor_false_positives=rig.false_positives if rig is not None else 0,
            sensor_error_m=rig.sensor_error_m() if rig is not None else None,
        )

    def close(self) -> None:
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()
        for q in self._queryables:
            q.undeclare()
        self.comm.close()
        self.session.close()
        self.sim.close()
        self.events.close()


class _StopOnSignal:
    """SIGINT and SIGTERM, any number of them at any moment, ask the world to stop: the run
    ends at its next look at ``stop_reason`` and writes every result file. One that arrives
    while the world is still being built is kept and asked once it is."""

    def __init__(self) -> None:
        self.server: WorldServer | None = None
        self.asked = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.asked = True
        if self.server is not None and self.server.stop_reason is None:
            self.server.stop_reason = "interrupted"  # one attribute store: safe in a handler

    def attach(self, server: WorldServer) -> None:
        self.server = server
        if self.asked:
            self._on_signal(signal.SIGINT, None)


def secure(opts: ZenohOptions, config: Config, *, cred_dir: Path) -> None:
    """``zenoh.security: auth``: as the run's router, check every link's login against
    ``cred_dir`` (written here, with fresh passwords, unless it already holds the run's
    dictionary) and enforce the run's access rules; as a peer, log in as this world."""
    world = config.run.world_name
    if opts.mode == "router":
        grants = access.grants({world: config.robots.robot_names()})
        if not credentials_mod.users_path(cred_dir).is_file():
            credentials_mod.write_credentials(cred_dir, grants)
            print(f"world {world}: credentials written to {cred_dir}", flush=True)
        opts.users_file = str(credentials_mod.users_path(cred_dir))
        opts.acl = access.acl_config(grants)
    else:
        opts.login = credentials_mod.read_login(
            credentials_mod.login_path(cred_dir, access.world_user(world))
        )


def main(
    config: Config,
    *,
    run_dir: Path,
    zenoh_mode: str = "router",
    early: list[int] | None = None,
    credentials: Path | None = None,
) -> int:
    """Run one world to its end; the exit code is 0 when every agent joined (or the run was
    stopped before they had).

    ``zenoh_mode``: ``router`` (the run's router, the default) or ``peer`` (joins the router
    of ``zenoh.connect``: several worlds on one network). ``early``: signals that came before
    this was called (the world then stops as soon as it is built). ``credentials``: the run's
    credentials folder (default ``<run_dir>/credentials``), used with ``zenoh.security: auth``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "config.yaml").exists():
        atomic.write_text(run_dir / "config.yaml", dump_config(config))
    stops = _StopOnSignal()
    stops.asked = bool(early)
    opts = ZenohOptions(mode=zenoh_mode, listen=config.zenoh.listen, connect=config.zenoh.connect)
    if config.zenoh.security == "auth":
        secure(opts, config, cred_dir=credentials or run_dir / credentials_mod.DIR_NAME)
    server = WorldServer(config, run_dir=run_dir, zenoh_opts=opts)
    stops.attach(server)
    try:
        summary = server.run()
    finally:
        server.close()
    stopped = server.stop_reason is not None and "did not join" not in server.stop_reason
    return 0 if summary["agents_joined"] or stopped else 3
