"""Typed configuration: one nested pydantic model per section of a run's YAML file.

Every model forbids unknown keys so that a typo is an error (with a suggestion, see
``loader.py``) instead of a silently ignored setting. Defaults reproduce the seed thesis'
setup: a Clearpath Jackal with a VLP-16 at 10 Hz and 5 m line-of-sight communication.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

from usar_swarm.base.access import beyond_loopback
from usar_swarm.base.config.explore import ExploreConfig
from usar_swarm.base.config.mapping import MappingConfig
from usar_swarm.base.config.nav import NavConfig
from usar_swarm.base.config.policy import PolicyConfig
from usar_swarm.base.config.slam import SlamConfig
from usar_swarm.base.config.victims import ThermalConfig, VictimAgentConfig, VictimsConfig

ClockMode = Literal["realtime", "fast", "lockstep"]
WaypointYaw = Annotated[float, Field(allow_inf_nan=True)]
"""A waypoint's heading in radians; NaN (the only non-finite value a config takes) means any."""


class Strict(BaseModel):
    """Unknown keys are errors, assignments are validated, and no number is NaN or infinite."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


# --------------------------------------------------------------------------- run and clock


class RestartConfig(Strict):
    """What the launcher does when a robot agent's process dies while its world runs."""

    max_per_robot: int = Field(
        2,
        ge=0,
        le=100,
        description="restarts of one robot's agent per run; 0: a dead agent stays dead",
    )
    resume: Literal["map", "scratch"] = Field(
        "map",
        description="a restarted agent starts from its last published map (map) or an empty "
        "one (scratch); either way from the robot's true pose at the time it rejoins",
    )


class RunConfig(Strict):
    """The run: clock mode, duration, seeds, time steps, when to stop, where results go."""

    name: str = Field("run", description="run folder name: <out_dir>/<name>-<date>-<time>")
    seed: int = Field(
        0,
        ge=0,
        description="seeds the world, the sensor noise and the link model; a seed gives one run",
    )
    mode: ClockMode = Field(
        "fast",
        description="clock: fast (as fast as the machine goes), realtime (paced to the wall "
        "clock), lockstep (each tick waits for every agent: reproducible from the seed)",
    )
    duration_s: float = Field(60.0, gt=0, description="simulated seconds before the run ends")
    physics_dt_s: float = Field(0.005, gt=0, le=0.05, description="physics step (sim s)")
    control_dt_s: float = Field(0.1, gt=0, description="control tick: agents answer each one")
    watchdog_s: float = Field(0.5, gt=0, description="a command older than this stops the robot")
    lockstep_timeout_s: float = Field(
        20.0, gt=0, description="wall seconds an agent may take to answer a lockstep tick"
    )
    agent_scheduling: Literal["auto", "batch", "normal"] = Field(
        "auto",
        description="the agents' Linux CPU scheduling: batch (SCHED_BATCH: a woken agent does "
        "not cut into another's time slice, so fewer switches between them and fewer cache "
        "refills; bench/bench_contention.py), normal, or auto: batch in lockstep, where only "
        "throughput counts, normal in the clocked modes",
    )
    world_name: str = Field(
        "w0", pattern=r"^[A-Za-z0-9_-]+$", description="Zenoh key prefix: usar/<world_name>/..."
    )
    out_dir: Path = Field(Path("runs"), description="parent folder of the run folders")
    startup_timeout_s: float = Field(
        300.0,
        gt=0,
        description="wall seconds for agents to join (on a fresh install they compile their "
        "kernels first, about a minute on a loaded 2-core machine)",
    )
    wait_for_agents: bool = Field(
        True, description="start the clock only once every robot's agent has joined"
    )
    trajectory_rate_hz: float = Field(10.0, gt=0, description="ground-truth recording rate")
    contact_every_steps: int = Field(
        1,
        ge=1,
        description="physics steps between two reads of the robots' contacts (the "
        "collision counts); a bump lasts several steps",
    )
    until_coverage: float | None = Field(
        None,
        gt=0,
        le=1,
        description="stop once the team's coverage reaches this share "
        "(duration_s is then the time limit); None: run for duration_s",
    )
    stop_when_done: bool = Field(
        True, description="stop once every robot's explorer reports no reachable frontier left"
    )
    flush_interval_s: float = Field(
        5.0,
        gt=0,
        le=1e6,
        description="sim seconds between two writes of trajectories.npz and commands.npz "
        "during the run (uncompressed; the last write compresses), so a world that dies "
        "leaves what it recorded",
    )
    restart: RestartConfig = Field(default_factory=RestartConfig)
    until_victims: int | None = Field(
        None,
        ge=1,
        description="stop once the team has found this many victims (duration_s is then the "
        "time limit); None: victims do not end the run",
    )

    @property
    def agents_batch_scheduled(self) -> bool:
        """``agent_scheduling`` resolved for this clock mode."""
        return self.agent_scheduling == "batch" or (
            self.agent_scheduling == "auto" and self.mode == "lockstep"
        )

    @model_validator(mode="after")
    def _tick_is_multiple_of_step(self) -> RunConfig:
        ratio = self.control_dt_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"control_dt_s ({self.control_dt_s}) must be a whole multiple of "
                f"physics_dt_s ({self.physics_dt_s})"
            )
        return self


# --------------------------------------------------------------------------- world


ObstacleKind = Literal["crate", "garbage_bin", "traffic_cone", "bookshelf", "dumpster", "rubble"]
_DEFAULT_KIND_WEIGHTS: dict[ObstacleKind, float] = {
    "crate": 1.0,
    "garbage_bin": 1.0,
    "traffic_cone": 0.6,
    "bookshelf": 1.0,
    "dumpster": 0.6,
    "rubble": 0.8,
}


class ObstaclesConfig(Strict):
    density: float = Field(
        0.06,
        ge=0.0,
        le=0.35,
        description="share of the floor covered; past what spaced placement holds (about "
        "0.075) obstacles gather into piles with robot-wide passages between them; a request "
        "that cannot be met is a config error naming what can",
    )
    kinds: dict[ObstacleKind, float] = Field(
        default_factory=lambda: dict(_DEFAULT_KIND_WEIGHTS),
        description="relative frequency of each obstacle kind",
    )
    min_gap_m: float = Field(
        1.2,
        gt=0,
        description="clearance between any two obstacles and to the walls (the Jackal's "
        "footprint circle is 0.67 m across; mapping noise eats about 0.1 m a side)",
    )
    start_clearance_m: float = Field(
        2.5, ge=0, description="obstacle-free radius around each start layout's centre"
    )
    pile_gap_m: float = Field(
        0.9,
        gt=0,
        description="passage kept between separate piles once obstacles gather into piles "
        "(above the spaced density); at least the robot's diameter plus 0.1 m",
    )


class TerrainConfig(Strict):
    max_slope_deg: float = Field(0.0, ge=0.0, lt=60.0, description="0 gives a flat floor")
    resolution_m: float = Field(0.25, gt=0, description="cell size of the terrain heightfield")
    feature_size_m: float = Field(4.0, gt=0, description="length scale of hills")
    steep_share: float = Field(
        0.15, ge=0.0, le=1.0, description="share of hills steeper than the robot can climb"
    )


class BuildingConfig(Strict):
    """A floor of rooms and corridors (``world.kind: building``)."""

    room_size_m: tuple[float, float] = Field(
        (3.5, 7.0), description="smallest and largest side of a room, metres"
    )
    corridor_width_m: float = Field(
        1.8,
        gt=0,
        description="clear width between corridor walls; at least the robot's "
        "diameter plus a margin (checked when the world is made)",
    )
    corridor_spacing_m: float = Field(
        14.0, gt=0, description="a block of rooms longer than this is split by a corridor"
    )
    door_width_m: float = Field(
        1.1, gt=0, description="clear width of a doorway (robot diameter plus a margin at least)"
    )
    wall_thickness_m: float = Field(0.15, gt=0, description="interior walls, metres")
    door_closed_share: float = Field(
        0.2,
        ge=0.0,
        lt=1.0,
        description="share of doors that are closed; a closed door never "
        "seals a room off (the rooms keep another way in)",
    )
    collapse_share: float = Field(
        0.15,
        ge=0.0,
        le=1.0,
        description="share of room-to-room walls with a collapsed "
        "section, its debris lying on both sides",
    )
    clutter: float = Field(
        0.06,
        ge=0.0,
        le=0.3,
        description="share of the rooms' floor covered by furniture and debris",
    )

    @model_validator(mode="after")
    def _room_sizes(self) -> BuildingConfig:
        lo, hi = self.room_size_m
        if not 1.5 <= lo <= hi:
            raise ValueError(
                f"room_size_m {self.room_size_m}: needs 1.5 <= smallest <= largest (metres)"
            )
        return self


RubbleKind = Literal["slab", "beam", "block", "rubble"]
_DEFAULT_RUBBLE_WEIGHTS: dict[RubbleKind, float] = {
    "slab": 1.0,
    "beam": 1.0,
    "block": 0.8,
    "rubble": 1.0,
}


class RubbleConfig(Strict):
    """A dense debris field with narrow passages (``world.kind: rubble``)."""

    density: float = Field(
        0.25,
        ge=0.0,
        le=0.6,
        description="share of the floor covered by debris; a request the "
        "field cannot hold with passages open is a config error",
    )
    passage_width_m: float = Field(
        0.85,
        gt=0,
        description="narrowest gap kept between separate piles (robot diameter "
        "plus a margin at least)",
    )
    kinds: dict[RubbleKind, float] = Field(
        default_factory=lambda: dict(_DEFAULT_RUBBLE_WEIGHTS),
        description="relative frequency of each debris kind",
    )


class PlanConfig(Strict):
    """Walls extruded from a floor-plan image (``world.kind: plan``)."""

    image: Path | None = Field(
        None,
        description="a ROS map_server .yaml (with its .pgm/.png) or a .png/.pgm image; "
        "relative to the config file",
    )
    resolution_m: float | None = Field(
        None,
        gt=0,
        description="metres per pixel: required for a bare image, read from a "
        "map_server .yaml otherwise",
    )
    occupied_thresh: float = Field(
        0.65,
        gt=0,
        lt=1,
        description="occupancy probability above which a pixel is a wall "
        "(a .yaml's own value wins)",
    )
    free_thresh: float = Field(
        0.196,
        gt=0,
        lt=1,
        description="below it a pixel is free; between the two it is "
        "unknown, and unknown is solid (a .yaml's own value wins)",
    )


WorldKind = Literal["scatter", "building", "rubble", "plan"]


MAX_WORLD_SIDE_M = 300.0


class WorldConfig(Strict):
    kind: WorldKind = Field(
        "scatter",
        description="scatter: open floor with obstacles; building: rooms and "
        "corridors; rubble: dense debris field; plan: walls from a floor-plan image",
    )
    size_m: tuple[float, float] = Field(
        (20.0, 20.0),
        description="(W, H) metres: the floor runs from -W/2 to W/2 and -H/2 to H/2; a plan "
        "world takes its size from the image",
    )
    wall_height_m: float = Field(1.5, gt=0, description="height of the boundary walls")
    wall_thickness_m: float = Field(0.2, gt=0, description="thickness of the boundary walls")
    obstacles: ObstaclesConfig = Field(default_factory=ObstaclesConfig)
    terrain: TerrainConfig = Field(default_factory=TerrainConfig)
    building: BuildingConfig = Field(default_factory=BuildingConfig)
    rubble: RubbleConfig = Field(default_factory=RubbleConfig)
    plan: PlanConfig = Field(default_factory=PlanConfig)
    victims: VictimsConfig = Field(default_factory=VictimsConfig)
    seed: int | None = Field(None, description="world seed; defaults to run.seed")
    file: Path | None = Field(None, description="load this saved world instead of generating")

    @field_validator("size_m")
    @classmethod
    def _sane_size(cls, size_m: tuple[float, float]) -> tuple[float, float]:
        if min(size_m) < 4.0:
            raise ValueError(f"{size_m}: each side must be at least 4 m")
        if max(size_m) > MAX_WORLD_SIDE_M:
            raise ValueError(
                f"{size_m}: each side must be at most {MAX_WORLD_SIDE_M:g} m "
                "(the world's and the agents' grids grow with the area)"
            )
        return size_m

    @model_validator(mode="after")
    def _plan_has_image(self) -> WorldConfig:
        if self.kind == "plan" and self.plan.image is None and self.file is None:
            raise ValueError("kind 'plan' needs plan.image (a map_server .yaml or an image)")
        return self


# --------------------------------------------------------------------------- robots


class RobotModelConfig(Strict):
    """A robot model: URDF plus what the simulator needs to drive and sense with it."""

    name: str = Field(description="model name (the built-in one's folder name)")
    urdf: str = Field(
        description="path relative to the model file, or 'pybullet_data:<path>' for the "
        "PyBullet data package"
    )
    left_wheels: list[str] = Field(min_length=1, description="URDF joints of the left wheels")
    right_wheels: list[str] = Field(min_length=1, description="URDF joints of the right wheels")
    wheel_radius_m: float = Field(gt=0, description="wheel radius (odometry, drive)")
    track_m: float = Field(gt=0, description="distance between left and right wheel centres")
    wheelbase_m: float = Field(gt=0, description="distance between front and rear axles")
    length_m: float = Field(gt=0, description="footprint length (planners use its circle)")
    width_m: float = Field(gt=0, description="footprint width")
    height_m: float = Field(gt=0, description="body height (the mapper's obstacle band)")
    mass_kg: float = Field(gt=0, description="total mass")
    lidar_link: str = Field(description="URDF link the VLP-16 is mounted on")
    camera_link: str | None = Field(None, description="URDF link of the ZED2; None: no camera")
    max_speed_mps: float = Field(2.0, gt=0, description="top forward speed")
    max_yaw_rate_rps: float = Field(4.0, gt=0, description="top yaw rate")
    max_accel_mps2: float = Field(2.0, gt=0, description="the world ramps commands within this")
    max_yaw_accel_rps2: float = Field(6.0, gt=0, description="yaw acceleration limit")
    max_wheel_torque_nm: float = Field(20.0, gt=0, description="motor torque limit per wheel")
    wheel_friction: float = Field(1.0, gt=0, description="PyBullet lateral friction of the wheels")
    skid_factor: float = Field(
        1.5, ge=1.0, description="effective over geometric track for skid-steer turning"
    )
    max_slope_deg: float = Field(20.0, gt=0, description="steepest slope it can climb")
    max_step_m: float = Field(0.08, ge=0, description="highest step it can climb")
    spawn_z_m: float = Field(0.1, ge=0, description="base height above the ground at spawn")

    @property
    def radius_m(self) -> float:
        """Radius of the circle that holds the footprint."""
        return 0.5 * (self.length_m**2 + self.width_m**2) ** 0.5


class TeamConfig(Strict):
    """The robot team: how many, which model, their names and start layout."""

    count: int = Field(3, ge=1, le=64, description="team size")
    model: str | RobotModelConfig = Field(
        "jackal", description="built-in model name, a model YAML path, or an inline model"
    )
    names: list[str] | None = Field(
        None, description="robot names, at least count of them; None: r1, r2, ..."
    )
    start: Literal["bottom_left", "top_right", "middle", "explicit"] = Field(
        "bottom_left", description="start layout: a corner, the middle, or poses"
    )
    poses: list[tuple[float, float, float]] = Field(
        default_factory=list, description="explicit (x, y, yaw) per robot"
    )
    spacing_m: float = Field(1.2, gt=0, description="distance between neighbours at the start")
    shared_frame: bool = Field(
        True,
        description="robots know their start poses in one world frame; false: each starts "
        "at the origin of its own frame and aligns its teammates' maps by registration",
    )
    start_pose_error: tuple[float, float] = Field(
        (0.0, 0.0),
        description="with a shared frame, the start poses known only roughly: Gaussian error "
        "(std m, std deg) of x, y and yaw; maps are then aligned by registration as well",
    )

    @property
    def own_frames(self) -> bool:
        """The robots' frames are not the world's: maps are aligned by registration."""
        return not self.shared_frame or max(self.start_pose_error) > 0

    @model_validator(mode="after")
    def _explicit_needs_poses(self) -> TeamConfig:
        if self.start == "explicit" and len(self.poses) < self.count:
            raise ValueError(f"start 'explicit' needs {self.count} poses, got {len(self.poses)}")
        if self.names is not None and len(self.names) < self.count:
            raise ValueError(f"names lists {len(self.names)} robots, count is {self.count}")
        return self

    def robot_names(self) -> list[str]:
        if self.names is not None:
            return list(self.names[: self.count])
        return [f"r{i + 1}" for i in range(self.count)]


# --------------------------------------------------------------------------- sensors


class LidarConfig(Strict):
    """The VLP-16 lidar of every robot (16 rings over ±15°, 10 Hz by default)."""

    enabled: bool = Field(True, description="publish scans")
    rings: int = Field(16, ge=1, le=128, description="beams stacked vertically")
    fov_up_deg: float = Field(15.0, description="elevation of the top ring")
    fov_down_deg: float = Field(-15.0, description="elevation of the bottom ring")
    horizontal_resolution: int = Field(1800, ge=8, description="columns per revolution")
    rate_hz: float = Field(10.0, gt=0, description="revolutions per sim second")
    min_range_m: float = Field(0.4, ge=0, description="closer returns read 0 (no return)")
    max_range_m: float = Field(100.0, gt=0, description="further returns read 0 (no return)")
    range_noise_std_m: float = Field(0.03, ge=0, description="Gaussian range noise")
    dropout_prob: float = Field(0.0, ge=0, lt=1, description="share of returns randomly lost")
    backend: Literal["bullet", "embree"] = Field(
        "embree",
        description="ray caster: embree (fast, ~5 M rays/s a core) or bullet (rayTestBatch, "
        "the reference it is tested against)",
    )
    caster_threads: int = Field(
        0,
        ge=0,
        description="threads the world's ray caster shares a cast between (embree: its static "
        "part; bullet: rayTestBatch's numThreads); 0: one per core, at most 4",
    )

    cast_every_steps: int = Field(
        1,
        ge=1,
        description="physics steps between two casts of the columns due: each column is still "
        "cast as its own step would cast it (its heading at its firing time, from where the "
        "sensor was at the end of its step)",
    )

    def caster_thread_count(self) -> int:
        """``caster_threads`` with 0 resolved for this machine."""
        return self.caster_threads or max(1, min(4, os.cpu_count() or 1))

    @model_validator(mode="after")
    def _fov_order(self) -> LidarConfig:
        if self.fov_down_deg > self.fov_up_deg:
            raise ValueError("fov_down_deg must not exceed fov_up_deg")
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self


class OdomConfig(Strict):
    """Wheel odometry: integrated wheel speeds with slip noise (it drifts)."""

    rate_hz: float = Field(50.0, gt=0, description="wheel odometry messages per sim second")
    slip_std: float = Field(0.02, ge=0, description="multiplicative wheel-speed noise")
    yaw_rate_noise_std_rps: float = Field(0.01, ge=0, description="noise on the measured yaw rate")


class ImuConfig(Strict):
    """The IMU: gyro and accelerometer with white noise and a constant bias."""

    enabled: bool = Field(True, description="publish IMU messages")
    rate_hz: float = Field(100.0, gt=0, description="IMU messages per sim second")
    gyro_noise_std_rps: float = Field(0.005, ge=0, description="white noise per gyro sample")
    gyro_bias_std_rps: float = Field(0.002, ge=0, description="spread of the constant gyro bias")
    accel_noise_std_mps2: float = Field(0.05, ge=0, description="white noise per accel sample")
    accel_bias_std_mps2: float = Field(
        0.02, ge=0, description="spread of the constant accelerometer bias"
    )


class CameraConfig(Strict):
    """The ZED2 stereo camera (off by default)."""

    enabled: bool = Field(False, description="publish stereo images (needs camera_link)")
    rate_hz: float = Field(2.0, gt=0, description="image pairs per sim second")
    width: int = Field(320, ge=8, description="image width in pixels")
    height: int = Field(180, ge=8, description="image height in pixels")
    hfov_deg: float = Field(110.0, gt=0, lt=180, description="horizontal field of view")
    baseline_m: float = Field(0.12, gt=0, description="ZED2 stereo baseline")
    depth: bool = Field(False, description="add a float32 depth image (metres)")
    far_m: float = Field(20.0, gt=0, description="far clipping plane; depth beyond reads far_m")


class DepthCameraConfig(Strict):
    """The ZED2's depth image, cast with the lidar's ray caster (off by default).

    Defaults from Stereolabs' ZED 2 data sheet: depth field of view 110 x 70 degrees (max),
    baseline 120 mm, depth range 0.3 to 20 m; depth accuracy < 1 % up to 3 m and < 5 % up to
    15 m, which the stereo model ``sigma_z = z^2 sigma_d / (f B)`` meets with a disparity
    error ``sigma_d`` of 0.18 px at HD720 (f = 448 px): 0.6 % at 3 m, 4.7 % at 15 m.
    """

    enabled: bool = Field(False, description="publish depth images (needs camera_link)")
    rate_hz: float = Field(2.0, gt=0, description="depth images per sim second")
    width: int = Field(160, ge=2, le=8192, description="image width in pixels")
    height: int = Field(90, ge=2, le=8192, description="image height in pixels")
    hfov_deg: float = Field(110.0, gt=0, lt=180, description="horizontal field of view")
    vfov_deg: float = Field(70.0, gt=0, lt=180, description="vertical field of view")
    baseline_m: float = Field(0.12, gt=0, description="stereo baseline (the noise model's B)")
    min_range_m: float = Field(0.3, ge=0, description="closer depths are invalid (read 0)")
    max_range_m: float = Field(20.0, gt=0, description="further depths are invalid (read 0)")
    disparity_noise_px: float = Field(
        0.18, ge=0, description="disparity error sigma_d, in pixels of disparity_width_px"
    )
    disparity_width_px: int = Field(
        1280,
        ge=2,
        description="image width sigma_d is given at (the ZED2's HD720): the depth noise is "
        "the sensor's, whatever resolution the simulation casts",
    )

    @model_validator(mode="after")
    def _range_order(self) -> DepthCameraConfig:
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self


class SensorsConfig(Strict):
    """The simulated sensors, the same on every robot."""

    lidar: LidarConfig = Field(default_factory=LidarConfig)
    odom: OdomConfig = Field(default_factory=OdomConfig)
    imu: ImuConfig = Field(default_factory=ImuConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    depth_camera: DepthCameraConfig = Field(default_factory=DepthCameraConfig)
    thermal: ThermalConfig = Field(default_factory=ThermalConfig)


# --------------------------------------------------------------------------- communication


class MadeNetCommConfig(Strict):
    """MADE-Net's exchange model (comm.model made_net)."""

    success_prob: float = Field(0.9, ge=0, le=1, description="chance an exchange succeeds")
    dropout_steps: int = Field(7, ge=0, description="steps a failed exchange blocks the link")


class PathLossCommConfig(Strict):
    """Log-distance path loss with obstacle loss and shadowing (comm.model path_loss)."""

    tx_power_dbm: float = Field(20.0, description="transmit power")
    ref_loss_db: float = Field(40.0, description="loss at 1 m")
    exponent: float = Field(2.5, gt=0, description="path-loss exponent (2: free space)")
    obstacle_loss_db: float = Field(12.0, ge=0, description="extra loss per obstacle crossed")
    shadowing_std_db: float = Field(4.0, ge=0, description="log-normal shadowing spread")
    rx_threshold_dbm: float = Field(-75.0, description="a link is up at this received power")


class CommConfig(Strict):
    """The radio link model the world evaluates into link tables, and the links' capacity."""

    model: Literal["connected", "disk_los", "made_net", "path_loss"] = Field(
        "disk_los",
        description="link model: connected (every link up), disk_los (the seed: range and "
        "line of sight), made_net "
        "(plus a success chance per exchange), path_loss (log-distance with obstacle loss)",
    )
    range_m: float = Field(5.0, gt=0, description="radio range (disk_los, made_net)")
    rate_hz: float = Field(10.0, gt=0, description="link-table rate")
    capacity_bytes_per_s: float = Field(125_000.0, gt=0, description="1 Mbit/s by default")
    latency_s: float = Field(0.01, ge=0, description="added to every packet's delivery time")
    antenna_height_m: float = Field(
        0.3, ge=0, description="antenna above the base (line-of-sight rays start there)"
    )
    relay: bool = Field(False, description="pass on what was learned from other robots")
    exchange_rate_hz: float = Field(
        1.0, gt=0, description="beacon and map-delta rate (MADE-Net's exchange)"
    )
    made_net: MadeNetCommConfig = Field(default_factory=MadeNetCommConfig)
    path_loss: PathLossCommConfig = Field(default_factory=PathLossCommConfig)


class Zone(Strict):
    """An area of the floor (a jam event's zone): a circle or an axis-aligned rectangle."""

    shape: Literal["circle", "rect"] = Field(description="circle (center, radius_m) or rect")
    center: tuple[float, float] | None = Field(None, description="(x, y) of a circle")
    radius_m: float | None = Field(None, description="radius of a circle")
    min_xy: tuple[float, float] | None = Field(None, description="(x, y) lower corner of a rect")
    max_xy: tuple[float, float] | None = Field(None, description="(x, y) upper corner of a rect")


class ScenarioEvent(Strict):
    """One injected communication event, active from t_start_s up to (not at) t_end_s."""

    kind: Literal["blackout", "radio_down", "partition", "jam", "loss_ramp"] = Field(
        description="blackout: every link; radio_down: the robots' radios; partition: links "
        "between groups; jam: robots inside the zone; loss_ramp: extra loss from loss_from to "
        "loss_to"
    )
    t_start_s: float = Field(ge=0, description="start (sim time)")
    t_end_s: float | None = Field(None, description="open-ended when omitted")
    robots: list[str] = Field(default_factory=list, description="radio_down: robots silenced")
    groups: list[list[str]] = Field(
        default_factory=list,
        description="partition: groups of robot names; the robots no group lists form one more",
    )
    zone: Zone | None = Field(None, description="jam: the area where radios are silent")
    loss_from: float = Field(0.0, ge=0, le=1, description="loss_ramp: loss chance at the start")
    loss_to: float = Field(1.0, ge=0, le=1, description="loss_ramp: loss chance at the end")


class ScenarioConfig(Strict):
    """Scheduled communication events; more can be injected at run time (usar-swarm inject)."""

    file: Path | None = Field(
        None,
        description="scenario YAML (an events: list); read at load time into events, so a run "
        "folder's config.yaml holds the events themselves",
    )
    events: list[ScenarioEvent] = Field(
        default_factory=list, description="the events, after those of file"
    )


# --------------------------------------------------------------------------- agents and zenoh


class WanderConfig(Strict):
    """The wander behaviour: drive ahead, turn away from anything near."""

    speed_mps: float = Field(0.8, gt=0, description="forward speed when the way is clear")
    turn_rate_rps: float = Field(1.2, gt=0, description="yaw rate when turning away")
    clearance_m: float = Field(1.0, gt=0, description="turn away from anything nearer")
    sector_deg: float = Field(60.0, gt=0, le=180, description="forward sector watched")


class AgentConfig(Strict):
    """The robot agents: behaviour, publishing rates, SLAM, mapping, navigation, policy."""

    behaviour: Literal["explore", "wander", "teleop", "waypoints", "policy"] = Field(
        "explore", description="explore: the built-in decentralized frontier explorer"
    )
    wander: WanderConfig = Field(default_factory=WanderConfig)
    status_rate_hz: float = Field(1.0, gt=0, description="status and comm_stats rate (sim)")
    pose_rate_hz: float = Field(10.0, gt=0, description="pose estimate publishing rate")
    map_rate_hz: float = Field(1.0, gt=0, description="local map publishing rate")
    slam: SlamConfig = Field(default_factory=SlamConfig)
    mapping: MappingConfig = Field(default_factory=MappingConfig)
    nav: NavConfig = Field(default_factory=NavConfig)
    explore: ExploreConfig = Field(default_factory=ExploreConfig)
    policy: PolicyConfig = Field(default_factory=PolicyConfig)  # behaviour "policy"
    victims: VictimAgentConfig = Field(default_factory=VictimAgentConfig)
    waypoints_file: Path | None = Field(
        None,
        description="waypoint file in the seed's format (behaviour 'waypoints'); read at load "
        "time into waypoints, so a run folder's config.yaml holds the routes themselves",
    )
    waypoints: dict[str, list[tuple[float, float, WaypointYaw, float]]] = Field(
        default_factory=dict,
        description="per robot (x, y, yaw, hold_s); yaw NaN: arrive with any heading; filled "
        "from waypoints_file at load time",
    )


_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def _endpoint(value: str) -> str:
    match = _ENDPOINT.match(value)
    if match is None or int(match.group(3)) > 65535:
        raise ValueError("expected a Zenoh endpoint like tcp/127.0.0.1:7447")
    return value


Endpoint = Annotated[str, AfterValidator(_endpoint)]
"""A Zenoh locator with a host and a port, e.g. ``tcp/127.0.0.1:7447``."""


class ZenohConfig(Strict):
    """The world's Zenoh router (agents and clients connect to it)."""

    listen: list[Endpoint] = Field(
        default_factory=lambda: ["tcp/127.0.0.1:0"],
        description="router endpoints (proto/host:port); port 0 picks a free port at launch",
    )
    connect: list[Endpoint] = Field(
        default_factory=list, description="endpoints of routers to join (multi-host runs)"
    )
    security: Literal["auth", "off"] = Field(
        "auth",
        description="auth: each process logs in with its own password, generated per run, and "
        "the router lets it publish and subscribe only to its own keys (docs/protocol.md, "
        "Access control); off: no login, and listening beyond loopback is refused",
    )

    @field_validator("security", mode="before")
    @classmethod
    def _yaml_off(cls, value: object) -> object:
        """YAML reads a bare ``off`` (``--set zenoh.security=off``) as false."""
        return "off" if value is False else value

    @model_validator(mode="after")
    def _no_open_listen(self) -> ZenohConfig:
        wide = beyond_loopback(self.listen)
        if self.security == "off" and wide:
            raise ValueError(
                f"zenoh.listen {wide[0]} is reachable beyond this host with zenoh.security "
                "off (anyone could drive the robots): set zenoh.security: auth, or listen on "
                "127.0.0.1"
            )
        return self


# --------------------------------------------------------------------------- whole file


class Config(Strict):
    """A whole run config file."""

    run: RunConfig = Field(default_factory=RunConfig)
    world: WorldConfig = Field(default_factory=WorldConfig)
    robots: TeamConfig = Field(default_factory=TeamConfig)
    sensors: SensorsConfig = Field(default_factory=SensorsConfig)
    comm: CommConfig = Field(default_factory=CommConfig)
    scenario: ScenarioConfig = Field(default_factory=ScenarioConfig)
    agent: AgentConfig = Field(default_factory=AgentConfig)
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)

    @property
    def world_seed(self) -> int:
        return self.run.seed if self.world.seed is None else self.world.seed

    @model_validator(mode="after")
    def _camera_mapping_needs_depth(self) -> Config:
        if "camera" in self.agent.mapping.sources and not self.sensors.depth_camera.enabled:
            raise ValueError(
                "agent.mapping.sources lists 'camera' but sensors.depth_camera.enabled is false"
            )
        return self

    @model_validator(mode="after")
    def _lidar_casts_within_a_sweep(self) -> Config:
        lidar = self.sensors.lidar
        span = lidar.cast_every_steps * self.run.physics_dt_s
        if lidar.enabled and span >= 1.0 / lidar.rate_hz - 1e-12:
            raise ValueError(
                f"sensors.lidar.cast_every_steps ({lidar.cast_every_steps}) x run.physics_dt_s "
                f"({self.run.physics_dt_s}) = {span:g} s must be shorter than a lidar sweep "
                f"(1 / sensors.lidar.rate_hz = {1.0 / lidar.rate_hz:g} s)"
            )
        return self
