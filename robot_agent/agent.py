"""The robot agent process: a thin shell that moves messages between Zenoh and the pipeline.

All callbacks push into one FIFO queue and the main thread does all the work, in arrival
order: Zenoh delivers one session's messages in order, so the scan of a tick is processed
before that tick's clock, which is what makes lockstep runs reproducible.
"""

from __future__ import annotations

import contextlib
import math
import queue
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from robot_agent.behaviours import Behaviour, BehaviourContext, Observation, make_behaviour
from robot_agent.behaviours.team import CommTeamView
from robot_agent.comm_node import CommNode
from robot_agent.gate import SensorGate, stamp_ahead_s
from robot_agent.mapping import OccupancyGrid
from robot_agent.mapping.export import save_map_server
from robot_agent.mapping.teammates import TeammateDiscs
from robot_agent.perception import Perception, mapping_config
from robot_agent.radio_node import radio_log_path
from robot_agent.victims import VictimBook
from robot_agent.warmup import warm_up_kernels
from usar_swarm.base import atomic, keys
from usar_swarm.base.codec import DropCounter, decode, decode_strict, encode
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.geometry import pose_matrix
from usar_swarm.base.messages import (
    Clock,
    CmdVel,
    Depth,
    Imu,
    LocalMap,
    Odom,
    PolicyGoal,
    PolicyObs,
    PoseEstimate,
    Scan,
    StartPose,
    Status,
    ThermalDetections,
    pack_layer,
)
from usar_swarm.base.rates import SimRate
from usar_swarm.base.stageclock import StageClock
from usar_swarm.base.transport import guard, reliable

WORLD_LOST = "<world lost>"  # the inbox's key for the world's liveliness token going away
# Keys whose messages are handled as they come; the rest wait for the next of them
WAKE_TOPICS = ("/clock", "/goal")
EXIT_WORLD_SILENT = 4  # no message from the world for silence_timeout_s
EXIT_WORLD_LOST = 5  # the world's process went away before it ended the run


@dataclass
class AgentStats:
    ticks: int = 0
    scans: int = 0
    late_scans: int = 0
    skipped_scans: int = 0
    late_radio: int = 0  # lockstep ticks served before every peer packet had arrived


class Agent:
    def __init__(
        self,
        config: Config,
        *,
        world: str,
        name: str,
        session: zenoh.Session,
        start: StartPose,
        behaviour: str | None = None,
        silence_timeout_s: float = 30.0,
        startup_timeout_s: float = 300.0,
        run_dir: Path | None = None,
        resume: LocalMap | None = None,
    ) -> None:
        """``start``: from the world; with ``start.rejoin`` the run is under way (this robot's
        previous process died) and the agent rejoins it at ``start.episode``, from ``resume``
        (its last published map) when given."""
        self.cfg = config
        self.world = world
        self.name = name
        self.session = session
        self.model = robot_model(config)
        # Before the world's first message the wait is longer: the world compiles its kernels
        # before the first tick, which on a fresh install under load takes tens of seconds
        self.silence_timeout_s = silence_timeout_s
        self.startup_timeout_s = startup_timeout_s
        self._heard_world = False
        self.run_dir = run_dir
        self.drops = DropCounter(label=name)
        self.episode = start.episode  # the world's reset count; a new one rebuilds the state
        self._rejoining = start.rejoin  # the first clock taken sets the streams' baselines
        self.world_lost = False
        self.perception = self._make_perception(start, resume=resume)
        self.victims = self._make_victims()
        # Peer radio and map exchange; the beacons carry the behaviour's goals
        self._make_comm = lambda episode: CommNode(
            config,
            episode=episode,
            session=session,
            world=world,
            name=name,
            run_dir=run_dir,
            local_map=lambda: self.perception.grid,
            pose=lambda: self.perception.pose,
            goals=self._announced_goals,
            victims=self.victims,
        )
        self.comm = self._make_comm(self.episode)
        self._pending_scan: Scan | None = None
        self._pending_depth: list[Depth] = []  # mapped after the tick's scan
        self._scan_seq = 0
        self._odom_seq = 0
        self._imu_seq = 0
        self._depth_seq = 0
        self._thermal_seq = 0
        self._pending_thermal: list[ThermalDetections] = []
        self._map_seq = 0
        self._map_layer_updates = -1  # the grid's layer updates when the last map went out
        self._windows()
        self._map_rate = SimRate(config.agent.map_rate_hz)  # on its period's grid
        self._last_tick = 0  # the last tick answered (of this episode)
        self.stats = AgentStats()
        # CPU of this thread by stage (dispatch: decoding and checking messages)
        self.stages = StageClock()
        self.scan: Scan | None = None
        self.odom: Odom | None = None
        self.teleop: CmdVel | None = None
        self.now = 0.0
        self.behaviour_name = behaviour or config.agent.behaviour
        self.behaviour = self._make_behaviour()
        self.inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.pub_cmd = reliable(session, keys.robot(world, name, "cmd_vel"))
        self.pub_status = reliable(session, keys.robot(world, name, "status"))
        self.pub_pose = session.declare_publisher(keys.robot(world, name, "pose"))
        self.pub_map = reliable(session, keys.robot(world, name, "map"))
        self.pub_victims = reliable(session, keys.robot(world, name, "victims"))
        self.pub_obs = reliable(session, keys.policy_obs(world, name))  # decision requests
        self._unheard_request: bytes | None = None
        enqueue = guard("enqueue", self._enqueue, self.drops)
        self._subs = [
            session.declare_subscriber(keys.robot(world, name, topic), enqueue)
            for topic in ("scan", "odom", "teleop", "goal", "thermal")
        ] + [session.declare_subscriber(keys.clock(world), enqueue)]
        self._imu_subscribed = config.sensors.imu.enabled and config.agent.slam.gravity_gain > 0
        if self._imu_subscribed:  # gravity levels SLAM on slopes
            imu_key = keys.robot(world, name, "imu")
            self._subs.append(session.declare_subscriber(imu_key, enqueue))
        self._depth_subscribed = "camera" in config.agent.mapping.sources
        if self._depth_subscribed:  # the depth camera builds the grid
            depth_key = keys.robot(world, name, "camera/depth")
            self._subs.append(session.declare_subscriber(depth_key, enqueue))
        # Compile the kernels before joining, so that the first ticks run as every later one
        warm_s = warm_up_kernels(config, self.model)
        print(f"{name}: kernels warmed up in {warm_s:.2f} CPU-s", flush=True)
        self.stages.restart()  # the warm-up is no stage of a tick
        self._token = session.liveliness().declare_token(keys.alive(world, name))
        # The world's own token: its end without a last clock (the process died) is noticed
        self._subs.append(
            session.liveliness().declare_subscriber(
                keys.world_alive(world),
                guard("world_alive", self._on_world_alive, self.drops),
                history=True,
            )
        )
        self._next_status = 0.0

    def _windows(self) -> None:
        """Sequence and stamp windows of the sensor streams (they restart with an episode)."""
        run = self.cfg.run
        self.gate = SensorGate(
            robot=self.name,
            drops=self.drops,
            stamp_ahead_s=stamp_ahead_s(mode=run.mode, control_dt_s=run.control_dt_s),
        )

    def _make_perception(self, start: StartPose, *, resume: LocalMap | None = None) -> Perception:
        """Anchored at the start pose, or where the robot is now when the agent rejoins."""
        x, y, z, roll, pitch, yaw = (
            start.current
            if start.current is not None
            else (start.x, start.y, start.z, start.roll, start.pitch, start.yaw)
        )
        return Perception(
            self.cfg, self.model, pose_matrix(x, y, z, roll, pitch, yaw), resume=resume
        )

    def _make_victims(self) -> VictimBook:
        v = self.cfg.agent.victims
        return VictimBook(
            self.name,
            merge_radius_m=v.merge_radius_m,
            confirm_hits=v.confirm_hits,
            confirm_window_s=v.confirm_window_s,
            gate_sigmas=v.gate_sigmas,
            gate_slack_m=v.gate_slack_m,
        )

    def _behaviour_seed(self) -> int:
        base = self.cfg.run.seed * 7919 + zlib.crc32(self.name.encode())
        return (base + 104729 * self.episode) & 0xFFFFFFFF

    def _make_behaviour(self) -> Behaviour:
        """This episode's behaviour, on this episode's radio and seed."""
        ctx = BehaviourContext(
            config=self.cfg,
            model=self.model,
            robot=self.name,
            seed=self._behaviour_seed(),
            episode=self.episode,
            team=CommTeamView(self.comm),
            publish_obs=self._publish_policy_obs,
            victims=lambda: [(v.x, v.y) for v in self.victims.victims()],
        )
        return make_behaviour(self.behaviour_name, ctx)

    def _begin_episode(self, episode: int) -> None:
        """The world was reset. Everything the last episode built goes (perception,
        behaviour, radio and team map, pending data, counters); the robot starts again from
        its new start pose. The caller then answers the new episode's tick 0."""
        self.episode = episode
        start = fetch_start_pose(self.session, self.world, self.name, timeout_s=20.0)
        self.perception = self._make_perception(start)
        self.victims = self._make_victims()
        self.comm.close()
        log = radio_log_path(self.run_dir, self.name)
        if log is not None:  # the run folder keeps the last episode's delivery log
            log.unlink(missing_ok=True)
        self.comm = self._make_comm(episode)
        self.behaviour.close()
        self.behaviour = self._make_behaviour()
        self._pending_scan = None
        self._pending_depth.clear()
        self._scan_seq = self._odom_seq = self._imu_seq = self._map_seq = 0  # world's restart too
        self._depth_seq = 0
        self._thermal_seq = 0
        self._pending_thermal = []
        self._windows()
        self._map_rate = SimRate(self.cfg.agent.map_rate_hz)
        self._last_tick = 0
        self._next_status = 0.0
        self.stats = AgentStats()
        self.scan, self.odom, self.now = None, None, 0.0

    def _reset_while_waiting(self, key: str, payload: bytes) -> bool:
        """Take one message inside a wait. True for a newer episode's clock: the world was
        reset, so stop waiting (the old tick's answer is stale anyway); the clock goes back to
        the head of the inbox for the main loop."""
        clock = self._dispatch(key, payload)
        if clock is None:
            return False
        if clock.episode <= self.episode:
            self.drops.add("clock_while_waiting")
            return False
        rest = [(key, payload)]
        while not self.inbox.empty():
            rest.append(self.inbox.get_nowait())
        for item in rest:
            self.inbox.put(item)
        return True

    def _stale(self, episode: int) -> bool:
        """A message of an episode other than this one (in flight across a reset): dropped."""
        if episode == self.episode:
            return False
        self.drops.add("stale_episode")
        return True

    def _announced_goals(self) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """(current, previous) goal of the behaviour, for the beacons."""
        return self.behaviour.announced_goals()

    def _enqueue(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    def _on_world_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.inbox.put((WORLD_LOST, b""))

    def run(self) -> int:
        """Serve ticks until the world says the run is over; 0 on a clean end."""
        while True:
            batch, timeout = self._take_batch()
            if timeout is not None:  # what came before the silence is taken in first
                for key, payload in batch:
                    self._dispatch(key, payload)
                print(f"{self.name}: world silent for {timeout} s; saving the map, exiting")
                self._save_maps()
                return EXIT_WORLD_SILENT
            clocks: list[Clock] = []
            for key, payload in batch:
                clock = self._dispatch(key, payload)
                if clock is not None:
                    if clock.episode > self.episode:  # the world was reset
                        self._begin_episode(clock.episode)
                        clocks.clear()
                    clocks.append(clock)
            if clocks and not clocks[-1].running:  # the run is over
                self._finish(clocks[-1].stamp)
                return 0
            if self.world_lost:  # the world went away without ending the run
                print(f"{self.name}: the world went away; saving the map, exiting", flush=True)
                self._save_maps()
                return EXIT_WORLD_LOST
            if not clocks:
                continue
            clock = clocks[-1]  # answer only the newest tick
            if 0 < clock.tick == self._last_tick:  # sent again for an agent that rejoined
                self.drops.add("repeated_tick")
                continue
            if clock.mode == "lockstep":
                self._await_tick_data(clock)
            self.stages.lap("dispatch")
            self._on_tick(clock)

    def _take_batch(self) -> tuple[list[tuple[str, bytes]], float | None]:
        """The messages queued up to and including the next one that needs an answer (a
        clock, a policy goal, the world's end), in arrival order; with the silence timeout
        when the world went quiet first.

        Sensor data only change state the next tick reads, so they are handled with that
        tick's clock, one batch in a row, instead of one at a time as each wakes the thread.
        """
        batch: list[tuple[str, bytes]] = []
        seen = 0  # of the batch: none of these needs an answer
        while True:
            timeout = self.silence_timeout_s if self._heard_world else self.startup_timeout_s
            try:
                batch.append(self.inbox.get(timeout=timeout))
            except queue.Empty:
                return batch, timeout
            self._heard_world = True
            while not self.inbox.empty():  # take what is queued: a lagging agent skips ahead
                batch.append(self.inbox.get_nowait())
            if any(key.endswith(WAKE_TOPICS) or key == WORLD_LOST for key, _ in batch[seen:]):
                return batch, None
            seen = len(batch)

    def _await_tick_data(self, clock: Clock, timeout_s: float = 5.0) -> None:
        """Lockstep: wait for the scan and odometry the clock says were sent before it.

        zenoh-python runs each subscriber's callback on its own thread, so messages on
        different keys can reach the inbox out of publishing order; the clock carries the
        sequence numbers that make the tick's data complete.
        """
        want_scan = clock.scan_seq.get(self.name, 0)
        want_odom = clock.odom_seq.get(self.name, 0)
        want_imu = (
            clock.imu_seq.get(self.name, 0)
            if self._imu_subscribed and clock.imu_seq is not None
            else 0
        )
        want_depth = (
            clock.depth_seq.get(self.name, 0)
            if self._depth_subscribed and clock.depth_seq is not None
            else 0
        )
        want_thermal = (clock.thermal_seq or {}).get(self.name, 0)
        deadline = time.monotonic() + timeout_s
        while (
            self._scan_seq < want_scan
            or self._odom_seq < want_odom
            or self._imu_seq < want_imu
            or self._depth_seq < want_depth
            or self._thermal_seq < want_thermal
        ):
            left = deadline - time.monotonic()
            if left <= 0:
                self.stats.late_scans += 1
                return
            try:
                key, payload = self.inbox.get(timeout=left)
            except queue.Empty:
                continue
            if self._reset_while_waiting(key, payload):
                return
        # The peers' packets sent before this tick, and the link table it runs on
        sent = clock.radio_seq.get(self.name) if clock.radio_seq is not None else None
        links = int(clock.links_seq or 0)
        if (sent or links) and not self.comm.radio.await_sent(
            sent or {}, links, now=clock.stamp, timeout_s=max(0.0, deadline - time.monotonic())
        ):
            self.stats.late_radio += 1

    def _rejoin(self, clock: Clock) -> None:
        """The first clock of an agent that rejoins a run under way: the world's sequence
        numbers and the peers' packet counts up to this clock are this process's past (the
        streams' windows start there), so no lockstep wait is for data sent before it
        subscribed."""
        self._rejoining = False
        seqs = {"scan": clock.scan_seq, "odom": clock.odom_seq, "imu": clock.imu_seq or {}}
        for stream, sent in seqs.items():
            window = self.gate.windows[stream]
            window.last = max(window.last, int(sent.get(self.name, 0)) - 1)
        self._scan_seq = max(self._scan_seq, clock.scan_seq.get(self.name, 0))
        self._odom_seq = max(self._odom_seq, clock.odom_seq.get(self.name, 0))
        self._imu_seq = max(self._imu_seq, (clock.imu_seq or {}).get(self.name, 0))
        self.comm.radio.rejoin(clock.radio_seq or {}, int(clock.links_seq or 0))
        # Maps on the world's period grid, as if this process had run from the start
        hz = self.cfg.agent.map_rate_hz
        self._map_rate = SimRate(hz, start=math.ceil(clock.stamp * hz - 1e-6) / hz)
        print(f"{self.name}: rejoined the run at tick {clock.tick} ({clock.stamp:.1f} s)")

    def _await_decision(self) -> None:
        """Lockstep with an external policy: hold this tick's answer while the behaviour
        waits for a goal, so the world cannot run ahead of the policy; after the behaviour's
        decision timeout it asks again and the tick is answered."""
        behaviour = self.behaviour
        if not behaviour.awaiting_decision():
            return
        deadline = time.monotonic() + behaviour.decision_timeout_s
        while behaviour.awaiting_decision():
            left = deadline - time.monotonic()
            if left <= 0:
                behaviour.decision_timed_out()
                return
            self._resend_unheard_request()
            try:
                key, payload = self.inbox.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if self._dispatch(key, payload) is not None:
                # The world went on without us (a reset, its lockstep timeout, the end):
                # stop waiting and let the main loop take this clock first
                rest = [(key, payload)]
                while not self.inbox.empty():
                    rest.append(self.inbox.get_nowait())
                for item in rest:
                    self.inbox.put(item)
                return

    def _publish_policy_obs(self, msg: PolicyObs) -> None:
        self._unheard_request = None
        payload = encode(msg)
        if not self.pub_obs.matching_status.matching:  # type: ignore[attr-defined]  # stubs: bool
            self._unheard_request = payload  # no policy reachable yet: sent again once one is
        self.pub_obs.put(payload)

    def _resend_unheard_request(self) -> None:
        """A request that went out before any policy's subscription had reached this robot is
        sent again once one has (Zenoh drops a put that no known subscriber matches), so a
        policy attached a moment late still gets the decision it is asked for."""
        status = self.pub_obs.matching_status  # a MatchingStatus (the stubs say bool)
        if self._unheard_request is not None and status.matching:  # type: ignore[attr-defined]
            self.pub_obs.put(self._unheard_request)
            self._unheard_request = None

    def _dispatch(self, key: str, payload: bytes) -> Clock | None:
        """Take one message off the inbox; a handler's exception is counted, never fatal."""
        try:
            return self._handle(key, payload)
        except Exception as exc:  # a bug or a bad message the checks let through
            self.drops.add_error(key.rsplit("/", 1)[-1], exc)
            return None

    def _handle(self, key: str, payload: bytes) -> Clock | None:
        if key == WORLD_LOST:
            self.world_lost = True
            return None
        topic = key.rsplit("/", 1)[-1]
        if topic == "scan":
            msg = decode(payload, Scan, self.drops, key=key)
            if (
                msg is not None
                and not self._stale(msg.episode)
                and self.gate.take("scan", msg, key=key)
            ):
                if self._pending_scan is not None:
                    self.stats.skipped_scans += 1
                self._pending_scan = msg
                self._scan_seq = max(self._scan_seq, msg.seq)
                self.stats.scans += 1
        elif topic == "odom":
            odom = decode(payload, Odom, self.drops, key=key)
            if (
                odom is not None
                and not self._stale(odom.episode)
                and self.gate.take("odom", odom, key=key)
            ):
                self.odom = odom
                self._odom_seq = max(self._odom_seq, odom.seq)
                self.perception.add_odom(odom)
        elif topic == "imu":  # gravity levels SLAM on slopes
            imu = decode(payload, Imu, self.drops, key=key)
            if (
                imu is not None
                and not self._stale(imu.episode)
                and self.gate.take("imu", imu, key=key)
            ):
                self.perception.add_imu(imu)
                self._imu_seq = max(self._imu_seq, imu.seq)
        elif topic == "depth":  # camera/depth: the depth camera's images
            depth = decode(payload, Depth, self.drops, key=key)
            if (
                depth is not None
                and not self._stale(depth.episode)
                and self.gate.take("depth", depth, key=key)
            ):
                self._pending_depth.append(depth)
                self._depth_seq = max(self._depth_seq, depth.seq)
        elif topic == "teleop":
            teleop = decode(payload, CmdVel, self.drops, key=key)
            if teleop is not None and teleop.robot != self.name:
                self.drops.add("unknown_robot", key=key)
            elif teleop is not None:
                self.teleop = teleop
        elif topic == "goal":  # an external policy's answer
            goal = decode(payload, PolicyGoal, self.drops, key=key)
            if goal is not None and goal.robot != self.name:
                self.drops.add("unknown_robot", key=key)
            elif goal is not None:
                self.behaviour.on_goal(goal)
        elif topic == "thermal":
            frame = decode(payload, ThermalDetections, self.drops, key=key)
            if frame is not None and frame.robot != self.name:
                self.drops.add("unknown_robot", key=key)
            elif frame is not None and not self._stale(frame.episode):
                self._pending_thermal.append(frame)  # placed at the tick, with its odometry
                self._thermal_seq = max(self._thermal_seq, frame.seq)
        elif topic == "clock":
            clock = decode(payload, Clock, self.drops, key=key)
            if clock is None:
                return None
            if clock.episode < self.episode:
                self.drops.add("stale_episode", key=key)
                return None
            if clock.episode > self.episode + 1:  # a reset moves one episode at a time
                self.drops.add("episode_window", key=key)
                return None
            if clock.episode == self.episode:
                if self._rejoining:  # what was sent before this process subscribed never comes
                    self._rejoin(clock)
                self.gate.clock(clock.stamp)
            return clock
        return None

    def _take_detections(self) -> None:
        """The thermal frames that came since the last tick, in order: each detection (base
        frame) into the map frame with the pose estimate at its frame's time."""
        camera = self.cfg.sensors.thermal  # its datasheet: the error at each range
        for frame in sorted(self._pending_thermal, key=lambda f: f.seq):
            pose = self.perception.pose_at(frame.stamp)
            for fx, fy in np.asarray(frame.xy, dtype=np.float64):
                p = pose @ np.array([fx, fy, 0.0, 1.0])
                std = camera.position_std_m(math.hypot(fx, fy))
                self.victims.add_detection(float(p[0]), float(p[1]), frame.stamp, std_m=std)
        self._pending_thermal.clear()

    def _publish_victims(self) -> None:
        msg = self.victims.message(stamp=self.now, episode=self.episode)
        self.pub_victims.put(encode(msg))

    def _on_tick(self, clock: Clock) -> None:
        if clock.tick == 0:  # the world's start-up handshake: answer, do nothing else
            self.pub_cmd.put(
                encode(
                    CmdVel(
                        robot=self.name,
                        stamp=0.0,
                        tick=0,
                        v=0.0,
                        w=0.0,
                        episode=self.episode,
                        radio_sent=dict(self.comm.radio.sent_to),
                    )
                )
            )
            return
        self.now = clock.stamp
        if self._pending_scan is not None:
            self._perceive(self._pending_scan)
            self._pending_scan = None
        for depth in sorted(self._pending_depth, key=lambda m: m.seq):
            self.perception.add_depth(depth, self._teammate_discs(depth.stamp))
        self._pending_depth.clear()
        self._take_detections()
        self.stages.lap("perception")
        self.comm.step(clock.stamp)  # peer radio and map exchange
        self.stages.lap("comm")
        v, w = self.behaviour.step(
            Observation(clock.stamp, self.scan, self.odom, self.teleop, self.perception)
        )
        self.stages.lap("behaviour")
        if clock.mode == "lockstep":
            self._await_decision()  # the world waits for the policy
            self.stages.lap("dispatch")
        # The map before the answer: the world samples coverage once the tick is answered
        if self._map_rate.due(clock.stamp):
            self._publish_map(current=False)
        self.pub_cmd.put(
            encode(
                CmdVel(
                    robot=self.name,
                    stamp=clock.stamp,
                    tick=clock.tick,
                    v=v,
                    w=w,
                    episode=self.episode,
                    radio_sent=dict(self.comm.radio.sent_to),
                )
            )
        )
        self.stats.ticks += 1
        self._last_tick = clock.tick
        if clock.stamp >= self._next_status:
            self._next_status = clock.stamp + 1.0 / self.cfg.agent.status_rate_hz
            self._publish_status("running")
            self._publish_victims()
        self.stages.lap("publish")

    def _teammate_discs(self, now: float) -> TeammateDiscs | None:
        """Where the teammates heard from lately may be at ``now``, for mapping to leave their
        bodies out (``agent.mapping.teammate_filter_m``); None when that is off."""
        radius = self.cfg.agent.mapping.teammate_filter_m
        if radius <= 0.0:
            return None
        nav = self.cfg.agent.nav
        mates = CommTeamView(self.comm).teammates().values()
        return TeammateDiscs.from_beacons(
            ((m.stamp, m.pose[0], m.pose[1]) for m in mates),
            now,
            radius_m=radius,
            speed_mps=min(nav.max_speed_mps or math.inf, self.model.max_speed_mps),
            max_age_s=nav.teammate_timeout_s,
        )

    def _perceive(self, scan: Scan) -> None:
        """SLAM and mapping on the newest scan, then publish the pose estimate."""
        self.scan = scan
        result = self.perception.add_scan(scan, self._teammate_discs(scan.stamp))
        if result is None:
            return
        pose = result.pose_base_map
        yaw = float(np.arctan2(pose[1, 0], pose[0, 0]))
        self.pub_pose.put(
            encode(
                PoseEstimate(
                    robot=self.name,
                    stamp=result.time,
                    x=float(pose[0, 3]),
                    y=float(pose[1, 3]),
                    z=float(pose[2, 3]),
                    yaw=yaw,
                    matrix=pose,
                    status=result.status,
                    episode=self.episode,
                )
            )
        )

    def _publish_map(self, *, current: bool = True) -> None:
        """The local map out. Not ``current``: the traversable layer as the robot's planning
        last brought it up to date, if that was since the previous map (the layers' update is
        the costliest part of planning and would otherwise run once more for the map);
        teammates and the world's coverage read only the state, which is always current."""
        grid = self.perception.grid
        if grid is None:
            return
        fresh = current or grid.layer_updates == self._map_layer_updates
        traversable = grid.traversability(current=fresh)
        self._map_layer_updates = grid.layer_updates
        self._map_seq += 1
        msg = LocalMap(
            robot=self.name,
            stamp=self.now,
            seq=self._map_seq,
            origin=list(grid.origin),
            resolution=grid.resolution,
            shape=list(grid.shape),
            state=pack_layer(grid.state()),
            traversable=pack_layer(traversable),
            episode=self.episode,
        )
        self.pub_map.put(encode(msg))

    def _finish(self, stamp: float) -> None:
        """The run is over: last map out, map files saved, final status with the counters."""
        self.now = stamp
        if self._pending_scan is not None:
            self._perceive(self._pending_scan)
            self._pending_scan = None
        self._publish_map()
        self._save_maps()
        self._take_detections()
        self.comm.finish(stamp)  # final radio counters
        self._publish_victims()  # before "done": the world reads the last list then
        self._publish_status("done")

    def save_maps_on_stop(self) -> None:
        """The map files, when the process is stopped from outside (SIGINT, SIGTERM); a
        further signal while they are written is let through."""
        with contextlib.suppress(KeyboardInterrupt):
            self._save_maps()

    def _save_maps(self) -> None:
        """``maps/<robot>.pgm|yaml`` and ``maps/<robot>_layers.npz`` of the run folder."""
        if self.run_dir is not None:
            save_maps(self.run_dir, self.name, self.perception.grid or empty_grid(self.cfg))

    def _publish_status(self, state: str) -> None:
        detail = {
            "behaviour": self.behaviour_name,
            "ticks": self.stats.ticks,
            "scans": self.stats.scans,
            "late_scans": self.stats.late_scans,
            "skipped_scans": self.stats.skipped_scans,
            "late_radio": self.stats.late_radio,
            "dropped": self._all_drops(),
            "dropped_by_key": self._drops_by_key(),
            "handler_errors": self._handler_errors(),
            "slam": self.perception.times.as_dict(),
            "cpu_ms": {k: round(v * 1e3, 1) for k, v in sorted(self.stages.cpu_s.items())},
            "victims": {
                "detections": self.victims.detections,
                "reports": len(self.victims.reports),
                "known": len(self.victims.victims()),
            },
            **self.behaviour.status_detail(),
            "slam_status": self.perception.last_result.status
            if self.perception.last_result is not None
            else "init",
        }
        self.pub_status.put(
            encode(
                Status(
                    robot=self.name,
                    stamp=self.now,
                    state=state,
                    detail=detail,
                    episode=self.episode,
                )
            )
        )

    def _counters(self) -> list[DropCounter]:
        """The agent's own drop counter and its radio's and exchange's."""
        return [self.drops, self.comm.radio.drops, self.comm.exchange.drops]

    def _all_drops(self) -> dict[str, int]:
        total: Counter[str] = Counter()
        for drops in self._counters():
            total.update(drops.counts)
        return dict(total)

    def _drops_by_key(self) -> dict[str, dict[str, int]]:
        out: dict[str, Counter[str]] = {}
        for drops in self._counters():
            for key, counts in drops.by_key.items():
                out.setdefault(key, Counter()).update(counts)
        return {k: dict(c) for k, c in sorted(out.items())}

    def _handler_errors(self) -> dict[str, int]:
        total: Counter[str] = Counter()
        for drops in self._counters():
            total.update(drops.handler_errors)
        return dict(total)

    def close(self) -> None:
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()
        self.behaviour.close()
        self.comm.close()


def empty_grid(config: Config) -> OccupancyGrid:
    """An all-unknown map on the world's lattice: the map of a robot that never scanned."""
    return OccupancyGrid(mapping_config(config, robot_model(config), 0.0))


def save_maps(run_dir: Path, name: str, grid: OccupancyGrid) -> None:
    """``maps/<robot>.pgm|yaml`` and ``maps/<robot>_layers.npz`` of the run folder."""
    (run_dir / "maps").mkdir(parents=True, exist_ok=True)
    save_map_server(grid, run_dir / "maps" / name)
    with atomic.replacing(run_dir / "maps" / f"{name}_layers.npz") as tmp:
        np.savez_compressed(
            tmp,
            log_odds=grid.log_odds,
            state=grid.state(),
            traversability=grid.traversability(),
            origin=np.asarray(grid.origin),
            resolution=grid.resolution,
        )


def fetch_config(session: zenoh.Session, world: str, *, timeout_s: float) -> Config:
    """Ask the world server for its effective config (it answers on ``usar/<w>/config``)."""
    from usar_swarm.base.config import config_from_yaml_text

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(keys.config(world), timeout=2.0):
            if reply.ok is not None:
                return config_from_yaml_text(
                    reply.ok.payload.to_bytes().decode(), label=f"world {world} config"
                )
        time.sleep(0.2)
    raise TimeoutError(f"world {world!r} did not answer its config query in {timeout_s} s")


def fetch_start_pose(
    session: zenoh.Session, world: str, name: str, *, timeout_s: float
) -> StartPose:
    """The robot's known start pose, from the world (``usar/<w>/robot/<r>/start``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(keys.robot(world, name, "start"), timeout=2.0):
            if reply.ok is not None:
                return decode_strict(reply.ok.payload.to_bytes(), StartPose)
        time.sleep(0.2)
    raise TimeoutError(f"world {world!r} did not tell robot {name!r} its start pose")


def fetch_last_map(
    session: zenoh.Session, world: str, name: str, *, timeout_s: float
) -> LocalMap | None:
    """The robot's last published map, as the world holds it (``usar/<w>/robot/<r>/last_map``);
    None when the world has none (the robot never sent one) or does not answer in time."""
    drops = DropCounter(label=name)
    for reply in session.get(keys.robot(world, name, "last_map"), timeout=timeout_s):
        if reply.ok is not None:
            msg = decode(reply.ok.payload.to_bytes(), LocalMap, drops, key="last_map")
            if msg is not None and msg.robot == name:
                return msg
    return None


def main(
    *,
    world: str,
    name: str,
    session: zenoh.Session,
    config: Config | None,
    behaviour: str | None,
    run_dir: Path | None,
    startup_timeout_s: float = 60.0,
) -> int:
    config = config or fetch_config(session, world, timeout_s=startup_timeout_s)
    if name not in config.robots.robot_names():
        print(
            f"robot {name!r} is not in world {world!r} (robots: "
            f"{', '.join(config.robots.robot_names())})"
        )
        return 2
    if config.run.agents_batch_scheduled:
        from robot_agent.scheduling import batch_scheduling

        print(f"{name}: SCHED_BATCH on {batch_scheduling()} threads", flush=True)
    start = fetch_start_pose(session, world, name, timeout_s=startup_timeout_s)
    resume = None
    if start.rejoin and config.run.restart.resume == "map":
        resume = fetch_last_map(session, world, name, timeout_s=10.0)
        if resume is not None:
            print(f"{name}: resuming from its map of {resume.stamp:.1f} s", flush=True)
    agent = Agent(
        config,
        world=world,
        name=name,
        session=session,
        start=start,
        behaviour=behaviour,
        run_dir=run_dir,
        resume=resume,
    )
    try:
        return agent.run()
    except KeyboardInterrupt:  # stopped by the launcher: keep what this agent holds
        agent.save_maps_on_stop()
        return 0
    finally:
        agent.close()
