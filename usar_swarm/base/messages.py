"""Wire messages. Each is a dataclass with a stable type tag; see docs/protocol.md."""

from __future__ import annotations

import zlib

import numpy as np

from usar_swarm.base.codec import message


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


@message("imu")
class Imu:
    robot: str
    stamp: float
    seq: int
    gyro: np.ndarray
    accel: np.ndarray
    episode: int = 0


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


@message("status")
class Status:
    robot: str
    stamp: float
    state: str
    detail: dict
    episode: int = 0


@message("truth_poses")
class TruthPoses:
    """Ground truth for metrics and viewers only; agents never subscribe to it."""

    stamp: float
    names: list
    poses: np.ndarray
    episode: int = 0


@message("ctl")
class Control:
    """A control request to the world: ``stop`` (end the run) or ``pause``/``resume``."""

    command: str
    args: dict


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


def pack_layer(layer: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(layer, dtype=np.int8).tobytes(), 1)


def unpack_layer(data: bytes, shape: list | tuple) -> np.ndarray:
    rows, cols = (int(v) for v in shape)
    raw = zlib.decompress(data, bufsize=rows * cols)
    if len(raw) != rows * cols:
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


@message("comm_stats")
class CommStats:
    """An agent's radio counters and team-map summary (``usar/<w>/robot/<r>/comm_stats``)."""

    robot: str
    stamp: float
    final: bool
    radio: dict
    exchange: dict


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
