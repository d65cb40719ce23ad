"""Wire messages. Each is a dataclass with a stable type tag; see docs/protocol.md.

Each message's ``validate()`` is its schema beyond the basic field types (shapes, dtypes,
sizes, ranges, finite numbers); the codec runs it on every decode and drops, by reason, what
fails (``usar_swarm.base.schema``). What only a receiver knows (the robot names of its world,
its sender's last sequence number, the current sim time) it checks itself.
"""

from __future__ import annotations

import zlib

import numpy as np

from usar_swarm.base import schema as sc
from usar_swarm.base.codec import message

MODES = ("realtime", "fast", "lockstep")
MAX_RINGS = 256  # lidar rings of a scan
MAX_COLUMNS = 2**16  # lidar columns of a scan
MAX_IMAGE_SIDE = 8192  # pixels
MAX_GRID_SIDE = 2**15  # cells of a map side
MAX_GRID_CELLS = 2**26  # cells of a map
MAX_DURATION_S = 1e6  # a period, a hold, a timeout
MAX_PACKET_BYTES = 16 * 2**20  # body of one radio packet
MAX_HEADER_BYTES = 4096  # what a packet's size may add to its body
COUNTER_PREFIXES = ("sent_", "delivered_", "received_", "dropped_", "scenario_dropped_")


@message("clock")
class Clock:
    """Published by the world once per control tick, after that tick's sensor data."""

    stamp: float
    tick: int
    control_dt: float
    mode: str
    running: bool
    scan_seq: dict
    odom_seq: dict
    episode: int = 0  # 0, 1, ...: which reset of the world this belongs to
    imu_seq: dict | None = None  # robot -> last IMU seq sent before this clock (None: no IMU)
    radio_seq: dict | None = None  # receiver -> {sender: packets sent to it}, from the cmd_vel
    links_seq: int | None = None  # seq of the last link table published before this clock
    depth_seq: dict | None = None  # robot -> last depth image seq sent (None: no depth camera)
    thermal_seq: dict | None = None  # robot -> last thermal frame seq (None: no thermal camera)

    def validate(self) -> None:
        sc.stamp("stamp", self.stamp)
        sc.integer("tick", self.tick)
        sc.number("control_dt", self.control_dt, lo=1e-6, hi=MAX_DURATION_S)
        sc.text("mode", self.mode, choices=MODES)
        sc.counts("scan_seq", self.scan_seq)
        sc.counts("odom_seq", self.odom_seq)
        sc.integer("episode", self.episode)
        sc.counts("imu_seq", self.imu_seq, nullable=True)
        sc.counts("thermal_seq", self.thermal_seq, nullable=True)
        if self.radio_seq is not None:
            if not isinstance(self.radio_seq, dict) or len(self.radio_seq) > sc.MAX_ITEMS:
                raise sc.fail("value", "radio_seq: not a map of maps")
            for dst, sent in self.radio_seq.items():
                sc.text("radio_seq key", dst)
                sc.counts(f"radio_seq[{dst}]", sent)
        if self.links_seq is not None:
            sc.integer("links_seq", self.links_seq)
        sc.counts("depth_seq", self.depth_seq, nullable=True)


@message("scan")
class Scan:
    """One VLP-16 sweep as an organized cloud: ranges[ring, column] in metres, 0 = no return.

    Column ``c`` was fired at ``stamp + col_time[c]`` along azimuth ``azimuth[c]``; ring ``r``
    points at ``elevation[r]``. ``mount`` is the sensor pose in the base frame
    (x, y, z, roll, pitch, yaw), the robot's static transform.
    """

    robot: str
    stamp: float
    seq: int
    ranges: np.ndarray
    elevation: np.ndarray
    azimuth: np.ndarray
    col_time: np.ndarray
    mount: list
    max_range: float
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        max_range = sc.number("max_range", self.max_range, lo=1e-3, hi=1e4)
        ranges = sc.array(
            "ranges",
            self.ranges,
            kind="f",
            shape=(None, None),
            max_size=MAX_RINGS * MAX_COLUMNS,
            lo=0.0,
            hi=2.0 * max_range,
        )
        rings, cols = ranges.shape
        if rings > MAX_RINGS or cols > MAX_COLUMNS:
            raise sc.fail("size", f"ranges: {rings} x {cols}")
        sc.array("elevation", self.elevation, kind="f", shape=(rings,), lo=-1.6, hi=1.6)
        sc.array("azimuth", self.azimuth, kind="f", shape=(cols,), lo=-13.0, hi=13.0)
        sc.array("col_time", self.col_time, kind="f", shape=(cols,), lo=0.0, hi=10.0)
        sc.numbers("mount", self.mount, length=6, bound=100.0)


@message("odom")
class Odom:
    """Wheel odometry in the robot's odom frame (starts at 0, 0, 0)."""

    robot: str
    stamp: float
    seq: int
    x: float
    y: float
    yaw: float
    v: float
    w: float
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        for name in ("x", "y", "yaw", "v", "w"):
            sc.number(name, getattr(self, name), lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)


@message("imu")
class Imu:
    robot: str
    stamp: float
    seq: int
    gyro: np.ndarray
    accel: np.ndarray
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        sc.array("gyro", self.gyro, kind="f", shape=(3,), lo=-1e4, hi=1e4)
        sc.array("accel", self.accel, kind="f", shape=(3,), lo=-1e5, hi=1e5)


@message("image")
class Image:
    """ZED2 stereo pair, RGB uint8 [H, W, 3]; depth float32 [H, W] metres when enabled."""

    robot: str
    stamp: float
    seq: int
    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray | None
    hfov_deg: float
    baseline_m: float
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        side = MAX_IMAGE_SIDE
        left = sc.array("left", self.left, kind="u", shape=(None, None, 3), max_size=side * side)
        h, w, _ = left.shape
        sc.array("right", self.right, kind="u", shape=(h, w, 3), max_size=side * side)
        if self.depth is not None:
            sc.array(
                "depth", self.depth, kind="f", shape=(h, w), max_size=side * side, finite=False
            )
        sc.number("hfov_deg", self.hfov_deg, lo=1e-3, hi=360.0)
        sc.number("baseline_m", self.baseline_m, lo=0.0, hi=100.0)


@message("depth")
class Depth:
    """A depth image, float32 [H, W] metres along the optical axis; 0 = invalid.

    Pinhole intrinsics ``fx, fy, cx, cy`` (pixels): pixel ``(u, v)`` (column, row) looks along
    ``(1, -(u + 0.5 - cx) / fx, -(v + 0.5 - cy) / fy)`` in the camera frame (x forward, y left,
    z up), so its point is ``depth * that``. ``mount`` is the camera pose in the base frame
    (x, y, z, roll, pitch, yaw). Invalid: no surface in [min_range, max_range], or too close.
    """

    robot: str
    stamp: float
    seq: int
    depth: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    mount: list
    min_range: float
    max_range: float
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        max_range = sc.number("max_range", self.max_range, lo=1e-3, hi=1e4)
        sc.number("min_range", self.min_range, lo=0.0, hi=max_range)
        side = MAX_IMAGE_SIDE
        depth = sc.array(
            "depth", self.depth, kind="f", shape=(None, None), max_size=side * side,
            lo=0.0, hi=2.0 * max_range,
        )  # fmt: skip
        h, w = depth.shape
        if h > side or w > side:
            raise sc.fail("size", f"depth: {h} x {w}")
        for name in ("fx", "fy"):
            sc.number(name, getattr(self, name), lo=1e-3, hi=1e7)
        sc.number("cx", self.cx, lo=-10.0 * w, hi=10.0 * w)
        sc.number("cy", self.cy, lo=-10.0 * h, hi=10.0 * h)
        sc.numbers("mount", self.mount, length=6, bound=100.0)


@message("cmd_vel")
class CmdVel:
    """Velocity command. In lockstep mode ``tick`` answers that control tick."""

    robot: str
    stamp: float
    tick: int
    v: float
    w: float
    episode: int = 0
    radio_sent: dict | None = None  # receiver -> packets this robot's radio published to it

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.stamp("stamp", self.stamp)
        sc.integer("tick", self.tick)
        sc.integer("episode", self.episode)
        sc.number("v", self.v, lo=-1e3, hi=1e3)
        sc.number("w", self.w, lo=-1e3, hi=1e3)
        sc.counts("radio_sent", self.radio_sent, nullable=True)


@message("status")
class Status:
    robot: str
    stamp: float
    state: str
    detail: dict
    episode: int = 0

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.stamp("stamp", self.stamp)
        sc.text("state", self.state)
        sc.integer("episode", self.episode)
        sc.tree("detail", self.detail)
        explore = self.detail.get("explore")
        if explore is not None:
            if not isinstance(explore, dict):
                raise sc.fail("value", f"detail.explore: {type(explore).__name__}, not a map")
            if not isinstance(explore.get("done", False), bool):
                raise sc.fail("value", "detail.explore.done: not a bool")


@message("truth_poses")
class TruthPoses:
    """Ground truth for metrics and viewers only; agents never subscribe to it."""

    stamp: float
    names: list
    poses: np.ndarray
    episode: int = 0

    def validate(self) -> None:
        sc.stamp("stamp", self.stamp)
        sc.integer("episode", self.episode)
        sc.names("names", self.names)
        sc.array(
            "poses",
            self.poses,
            kind="f",
            shape=(len(self.names), 4),
            lo=-sc.MAX_COORD_M,
            hi=sc.MAX_COORD_M,
        )


@message("ctl")
class Control:
    """A control request to the world: ``stop`` (end the run) or ``pause``/``resume``."""

    command: str
    args: dict

    def validate(self) -> None:
        sc.text("command", self.command)
        sc.tree("args", self.args)


@message("world_stats")
class WorldStats:
    """1 Hz progress of a world: for the launcher's progress bar and for tests."""

    stamp: float
    wall_s: float
    rtf: float
    state: str
    alive: list
    expected: list
    duration_s: float
    episode: int = 0
    coverage: float | None = None
    """The team's latest coverage sample (share of the reachable free area), if measured."""

    def validate(self) -> None:
        sc.stamp("stamp", self.stamp)
        sc.number("wall_s", self.wall_s, lo=0.0)
        sc.number("rtf", self.rtf, lo=0.0)
        sc.text("state", self.state)
        sc.names("alive", self.alive)
        sc.names("expected", self.expected)
        sc.number("duration_s", self.duration_s, lo=0.0)
        sc.integer("episode", self.episode)
        if self.coverage is not None:
            sc.number("coverage", self.coverage, lo=0.0, hi=1.0)


@message("start_pose")
class StartPose:
    """A robot's known start pose (the seed's known initial positions), served by the world."""

    robot: str
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    episode: int = 0
    rejoin: bool = False
    """True once the world's clock runs: an agent asking now rejoins a run under way
    (``run.restart``), from ``current``."""
    current: list | None = None
    """With ``rejoin``: the robot's latest true pose, [x, y, z, roll, pitch, yaw]."""

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.integer("episode", self.episode)
        if not isinstance(self.rejoin, bool):
            raise sc.fail("value", "rejoin: not a bool")
        if self.current is not None:
            sc.numbers("current", self.current, length=6)
        if self.rejoin != (self.current is not None):
            raise sc.fail("value", "rejoin: true exactly when current is given")
        for name in ("x", "y", "z", "roll", "pitch", "yaw"):
            sc.number(name, getattr(self, name), lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)


@message("pose")
class PoseEstimate:
    """The agent's SLAM pose estimate of its base in the map (= world) frame."""

    robot: str
    stamp: float
    x: float
    y: float
    z: float
    yaw: float
    matrix: np.ndarray
    status: str
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self, seq=False)
        for name in ("x", "y", "z", "yaw"):
            sc.number(name, getattr(self, name), lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)
        sc.array(
            "matrix", self.matrix, kind="f", shape=(4, 4), lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M
        )
        sc.text("status", self.status)


@message("local_map")
class LocalMap:
    """An agent's occupancy grid: zlib-compressed int8 layers on the world-aligned lattice.

    ``state``: -1 unknown, 0 free, 1 occupied; ``traversable``: -1 unknown, 0 no, 1 yes.
    Cell (row, col) covers x = origin[0] + col * resolution, y = origin[1] + row * resolution.
    """

    robot: str
    stamp: float
    seq: int
    origin: list
    resolution: float
    shape: list
    state: bytes
    traversable: bytes
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        sc.numbers("origin", self.origin, length=2)
        sc.number("resolution", self.resolution, lo=1e-3, hi=100.0)
        if not isinstance(self.shape, list) or len(self.shape) != 2:
            raise sc.fail("shape", "shape: not [rows, cols]")
        rows = sc.integer("shape[0]", self.shape[0], lo=1, hi=MAX_GRID_SIDE)
        cols = sc.integer("shape[1]", self.shape[1], lo=1, hi=MAX_GRID_SIDE)
        if rows * cols > MAX_GRID_CELLS:
            raise sc.fail("size", f"shape: {rows} x {cols} cells")
        sc.blob("state", self.state)
        sc.blob("traversable", self.traversable)


def pack_layer(layer: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(layer, dtype=np.int8).tobytes(), 1)


def unpack_layer(data: bytes, shape: list | tuple) -> np.ndarray:
    rows, cols = (int(v) for v in shape)
    # At most the cells the shape holds: a small blob cannot inflate to gigabytes
    inflate = zlib.decompressobj()
    raw = inflate.decompress(data, rows * cols)
    if len(raw) != rows * cols or inflate.unconsumed_tail or not inflate.eof:
        raise ValueError(f"layer holds {len(raw)} cells, shape says {rows}x{cols}")
    return np.frombuffer(raw, dtype=np.int8).reshape(rows, cols)


# --------------------------------------------------------------------------- communication


@message("link_table")
class LinkTableMsg:
    """The world's link table (``usar/<w>/comm/links``): which radio links i→j are up.

    ``cause[i, j]`` indexes ``causes`` (``ok``, ``range``, ``occlusion``, ``loss``,
    ``injected``); ``up[i, j]`` is ``cause == ok`` off the diagonal. ``injected[i, j]`` (None
    when no scenario event is active) marks the links a scenario event held down, whatever
    their cause. A table holds from its ``stamp`` until the next one.
    """

    stamp: float
    seq: int
    names: list
    up: np.ndarray
    cause: np.ndarray
    causes: list
    injected: np.ndarray | None = None

    def validate(self) -> None:
        sc.stamp("stamp", self.stamp)
        sc.integer("seq", self.seq)
        n = len(sc.names("names", self.names))
        causes = sc.names("causes", self.causes, max_items=64)
        sc.array("up", self.up, kind="b", shape=(n, n))
        sc.array("cause", self.cause, kind="iu", shape=(n, n), lo=0, hi=len(causes) - 1)
        if self.injected is not None:
            sc.array("injected", self.injected, kind="b", shape=(n, n))


@message("radio_packet")
class RadioPacket:
    """One peer packet on ``usar/<w>/radio/<src>/<kind>/<dst>``; ``body`` is a codec message.

    ``size`` is what the packet costs on the simulated link (body plus a fixed header);
    ``deliver_at`` is the sim time the sender's radio computed (send + latency +
    serialization); ``table_seq`` the link table the sender checked.
    """

    src: str
    dst: str
    kind: str
    seq: int
    sent: float
    deliver_at: float
    table_seq: int
    size: int
    body: bytes
    episode: int = 0

    def validate(self) -> None:
        sc.text("src", self.src)
        sc.text("dst", self.dst)
        sc.text("kind", self.kind)
        sc.integer("seq", self.seq)
        sent = sc.stamp("sent", self.sent)
        sc.number("deliver_at", self.deliver_at, lo=sent, hi=sc.MAX_TIME_S)
        sc.integer("table_seq", self.table_seq)
        body = sc.blob("body", self.body, max_bytes=MAX_PACKET_BYTES)
        sc.integer("size", self.size, lo=len(body), hi=len(body) + MAX_HEADER_BYTES)
        sc.integer("episode", self.episode)


@message("comm_stats")
class CommStats:
    """An agent's radio counters and team-map summary (``usar/<w>/robot/<r>/comm_stats``)."""

    robot: str
    stamp: float
    final: bool
    radio: dict
    exchange: dict

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.stamp("stamp", self.stamp)
        sc.tree("radio", self.radio)
        sc.tree("exchange", self.exchange)
        for side in ("tx", "rx"):
            counters = self.radio.get(side, {})
            if not isinstance(counters, dict):
                raise sc.fail("value", f"radio.{side}: not a map")
            for name, value in counters.items():
                if name.startswith(COUNTER_PREFIXES):
                    if isinstance(value, dict):
                        sc.counts(f"radio.{side}.{name}", value)
                    else:
                        sc.integer(f"radio.{side}.{name}", value)
        for name in ("in_flight", "in_flight_bytes"):
            if name in self.radio:
                sc.integer(f"radio.{name}", self.radio[name])


@message("frame_report")
class FrameReport:
    """The transforms between robot frames an agent has accepted (``robot/<r>/frames``, and
    to its teammates over the radio): edge k is ``T_a_b`` = (x, y, yaw) taking frame
    ``b[k]`` into frame ``a[k]``, with its confidence and when it was first accepted."""

    robot: str
    stamp: float
    a: list
    b: list
    xyyaw: np.ndarray
    confidence: np.ndarray
    accepted_at: np.ndarray

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.stamp("stamp", self.stamp)
        a = sc.names("a", self.a, unique=False)
        b = sc.names("b", self.b, unique=False)
        k = len(a)
        if len(b) != k:
            raise sc.fail("shape", f"a has {k} frames, b has {len(b)}")
        sc.array("xyyaw", self.xyyaw, kind="f", shape=(k, 3), lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)
        sc.array("confidence", self.confidence, kind="f", shape=(k,), lo=0.0, hi=1.0)
        sc.array("accepted_at", self.accepted_at, kind="f", shape=(k,), lo=0.0, hi=sc.MAX_TIME_S)


# --------------------------------------------------------------------------- external policy


@message("policy_obs")
class PolicyObs:
    """A decision request (``usar/<w>/robot/<r>/obs``): the robot's macro action ended.

    ``channels`` is uint8 [4, rows, cols] on the world lattice of ``cell_m`` cells from
    ``origin`` (explored share, obstacles, robot positions, goal candidates; 0..255 = 0..1).
    ``candidates`` is float32 [K, 4] (x, y, gain_m2, cost_m), the first ``n_candidates`` rows
    valid. ``teammates`` lists, in team order, what the last beacon of each teammate said.
    ``reward`` holds the reward ingredients since this robot's previous decision. See
    docs/policy.md.
    """

    robot: str
    stamp: float
    episode: int
    decision: int
    reason: str
    pose: list
    cell_m: float
    origin: list
    channels: np.ndarray
    teammate_detected: bool
    teammates: list
    explored_m2: float
    candidates: np.ndarray
    n_candidates: int
    reward: dict
    done: bool

    def validate(self) -> None:
        sc.robot_header(self, seq=False)
        sc.integer("decision", self.decision)
        sc.text("reason", self.reason)
        sc.numbers("pose", self.pose, length=3)
        sc.number("cell_m", self.cell_m, lo=1e-3, hi=100.0)
        sc.numbers("origin", self.origin, length=2)
        channels = sc.array(
            "channels", self.channels, kind="u", shape=(None, None, None), max_size=2**26
        )
        if len(channels) not in (4, 5):
            raise sc.fail("shape", f"channels: {len(channels)} channels, expected 4 or 5")
        sc.tree("teammates", self.teammates)
        sc.number("explored_m2", self.explored_m2, lo=0.0)
        candidates = sc.array(
            "candidates",
            self.candidates,
            kind="f",
            shape=(None, 4),
            max_size=2**16,
            lo=-sc.MAX_COORD_M,
            hi=sc.MAX_COORD_M,
        )
        k = len(candidates)
        sc.integer("n_candidates", self.n_candidates, hi=k)
        sc.tree("reward", self.reward)


@message("policy_goal")
class PolicyGoal:
    """A policy's answer (``usar/<w>/robot/<r>/goal``) to decision ``decision`` of ``episode``.

    ``candidate`` >= 0 picks a row of the request's candidates; -1 means the point
    (``x``, ``y``) with heading ``yaw`` (None: any). ``hold_s``: seconds to stay at the goal.
    """

    robot: str
    episode: int
    decision: int
    candidate: int
    x: float
    y: float
    yaw: float | None
    hold_s: float

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.integer("episode", self.episode)
        sc.integer("decision", self.decision)
        # Any other index is the behaviour's to count (invalid_goals) and hold on
        sc.integer("candidate", self.candidate, lo=-sc.MAX_SEQ)
        sc.number("x", self.x, lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)
        sc.number("y", self.y, lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)
        if self.yaw is not None:
            sc.number("yaw", self.yaw, lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)
        sc.number("hold_s", self.hold_s, lo=0.0, hi=MAX_DURATION_S)


MAX_VICTIMS = 4096  # entries of one victim message


@message("thermal_detections")
class ThermalDetections:
    """One thermal-camera frame (``usar/<w>/robot/<r>/thermal``): the warm bodies it saw.

    ``xy`` is float32 [K, 2]: each detection's position in the robot's base frame (x forward,
    y left, metres), as measured (noisy range and bearing); ``share`` [K] the share of the
    body's facing surface in view (0 for a detection no body is behind). Frames without a
    detection are sent too (K = 0), so ``seq`` counts frames.
    """

    robot: str
    stamp: float
    seq: int
    xy: np.ndarray
    share: np.ndarray
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self)
        xy = sc.array(
            "xy", self.xy, kind="f", shape=(None, 2), max_size=2 * MAX_VICTIMS,
            lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M,
        )  # fmt: skip
        sc.array("share", self.share, kind="f", shape=(len(xy),), lo=0.0, hi=1.0)


@message("known_victims")
class KnownVictims:
    """The victims a robot knows (``usar/<w>/robot/<r>/victims``, and over the radio to its
    teammates): its own confirmed reports and those it received.

    Entry k is report ``ids[k]`` (``<finder>#<n>``, unique per finder) at ``xy[k]`` (float64
    [K, 2], map frame, metres), first confirmed at sim time ``first_seen[k]``, in version
    ``versions[k]`` (its finder raises it when it refines the position) from ``hits[k]``
    detections. Reports closer than ``agent.victims.merge_radius_m`` are one victim
    (``robot_agent.victims``).
    """

    robot: str
    stamp: float
    ids: list
    xy: np.ndarray
    first_seen: np.ndarray
    versions: np.ndarray
    hits: np.ndarray
    episode: int = 0

    def validate(self) -> None:
        sc.robot_header(self, seq=False)
        ids = sc.names("ids", self.ids, max_items=MAX_VICTIMS)
        k = len(ids)
        sc.array("xy", self.xy, kind="f", shape=(k, 2), lo=-sc.MAX_COORD_M, hi=sc.MAX_COORD_M)
        sc.array("first_seen", self.first_seen, kind="f", shape=(k,), lo=0.0, hi=sc.MAX_TIME_S)
        sc.array("versions", self.versions, kind="iu", shape=(k,), lo=1, hi=sc.MAX_SEQ)
        sc.array("hits", self.hits, kind="iu", shape=(k,), lo=1, hi=sc.MAX_SEQ)
