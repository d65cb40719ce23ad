"""Settings of the occupancy / traversability mapper.

Defaults fit a Clearpath Jackal (0.25 m tall, climbs 20 degrees and 0.08 m steps) with a VLP-16
about 0.3 m above the ground. Log-odds follow OctoMap's defaults (hit 0.85 = p 0.7, miss -0.4 =
p 0.4, clamped to [-2, 3.5] = p [0.12, 0.97]). The state thresholds leave a dead band around 0.5
so that one observation decides a cell while conflicting evidence (one hit, two misses) stays
unknown and is looked at again.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

if TYPE_CHECKING:
    from usar_swarm.base.config.models import Config, RobotModelConfig, WorldConfig

Bounds = tuple[float, float, float, float]


def world_bounds(size_m: tuple[float, float], *, margin_m: float = 0.0) -> Bounds:
    """(x_min, y_min, x_max, y_max) of a W x H world centred on the origin, plus a margin.

    The default margin of 0 gives exactly the exchange's shared grid
    (``robot_agent.exchange.tiles.GridSpec.for_world``), so ``log_odds`` can be published as is.
    """
    w, h = size_m
    return (-w / 2 - margin_m, -h / 2 - margin_m, w / 2 + margin_m, h / 2 + margin_m)


def own_frame_size_m(size_m: tuple[float, float]) -> tuple[float, float]:
    """(W, H) a map must cover, centred on its frame's origin, to hold a whole W x H world
    that it sees from a start anywhere inside it, facing any way (its own frame).

    Every point of the world lies within the world's diagonal of the start, in any
    direction: the map is the square of side twice the diagonal (rounded up to whole
    metres). Twice the world's sides is not enough once the start heading is not the
    world's: a robot in a corner facing the far corner sees it a diagonal ahead.
    """
    w, h = size_m
    side = 2.0 * math.ceil(math.hypot(w, h) - 1e-9)
    return (side, side)


def map_extent_m(config: Config) -> tuple[float, float]:
    """(W, H) of a robot's map and of the team's lattice, centred on the map frame's origin:
    the world's with a shared frame, else ``own_frame_size_m`` of it."""
    size = config.world.size_m
    return own_frame_size_m(size) if config.robots.own_frames else (size[0], size[1])


class MappingConfig(BaseModel):
    """One flat section; ``for_robot`` fills the robot- and world-derived values."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # --- grid geometry
    resolution_m: float = Field(0.1, gt=0, description="grid cell size")
    bounds: Bounds | None = Field(
        None, description="(x_min, y_min, x_max, y_max): fixed grid; None: grow in chunks"
    )
    initial_size_m: float = Field(20.0, gt=0, description="side of a growing grid at the start")
    initial_center: tuple[float, float] = Field(
        (0.0, 0.0), description="(x, y) centre of a growing grid at the start"
    )
    chunk_m: float = Field(8.0, gt=0, description="a growing grid grows by whole chunks")
    prior_map: Path | None = Field(
        None,
        description="map_server YAML loaded into the grid at start as full-confidence evidence "
        "(known-map navigation, as nav2's static map); scans keep updating it. None: start empty",
    )

    # --- log-odds
    l_hit: float = Field(0.85, gt=0, description="log-odds added by a hit (p 0.7)")
    l_miss: float = Field(-0.4, lt=0, description="log-odds added by a pass-through (p 0.4)")
    l_min: float = Field(-2.0, lt=0, description="lower clamp of a cell's log-odds (p 0.12)")
    l_max: float = Field(3.5, gt=0, description="upper clamp of a cell's log-odds (p 0.97)")
    occupied_prob: float = Field(0.55, gt=0, lt=1, description="occupied above this")
    free_prob: float = Field(0.45, gt=0, lt=1, description="free below this")

    # --- robot and sensor
    sensor_height_m: float = Field(0.3, gt=0, description="lidar origin above the ground")
    robot_height_m: float = Field(
        0.25, gt=0, description="robot height (filled from robots.model at load)"
    )
    height_margin_m: float = Field(
        0.25, ge=0, description="obstacle band top = robot height + this, above the ground"
    )
    max_step_m: float = Field(0.08, ge=0, description="highest step the robot climbs")
    max_slope_deg: float = Field(20.0, gt=0, lt=90, description="steepest slope it climbs")

    # --- point classification
    ground_max_slope_deg: float = Field(
        35.0,
        gt=0,
        lt=90,
        description="terrain up to this slope is ground (then judged by the traversability "
        "layer), steeper rises are obstacles; above the steepest hills",
    )
    ground_tolerance_m: float = Field(
        0.08, ge=0, description="noise allowance of the ground chain; bounds creep up a wall"
    )
    ground_stack_tolerance_m: float = Field(
        0.06,
        ge=0,
        description="a point this much above a point at about the same range is "
        "not ground (plus the slope allowance over their range difference)",
    )
    ground_window_m: float = Field(
        0.1, ge=0, description="a point with a lower one this close in range is not ground"
    )
    sectors: int = Field(900, ge=8, description="azimuth sectors of the ground chain")
    min_range_m: float = Field(0.0, ge=0, description="closer points are ignored (own body)")
    max_range_m: float = Field(
        15.0,
        gt=0,
        description="horizontal range of hits and ground; beyond, a beam only clears free "
        "space up to this range (the 2-degree ring gap makes far points ambiguous)",
    )
    no_return_range_m: float = Field(
        5.0, ge=0, description="no-return beams clear at most this far (0: never)"
    )
    sources: list[Literal["lidar", "camera"]] = Field(
        ["lidar"],
        min_length=1,
        description="sensors whose points build the grid: the lidar's sweeps, the depth "
        "camera's images (sensors.depth_camera), or both; localization is the lidar's either way",
    )
    teammate_filter_m: float = Field(
        0.0,
        ge=0,
        description="points within this distance of a teammate's radio position, plus the "
        "team's top speed times the beacon's age, are its body and not mapped (robot_agent."
        "mapping.teammates); 0: teammates are mapped as any obstacle, as the seed's RTAB-Map did",
    )
    camera_max_range_m: float = Field(
        5.0,
        gt=0,
        description="max_range_m of the camera's points (RTAB-Map's Grid/RangeMax default): "
        "hits and ground within it, free space up to it",
    )
    camera_no_return_range_m: float = Field(
        5.0, ge=0, description="invalid camera pixels clear at most this far (0: never)"
    )
    camera_voxel_m: float = Field(
        0.0,
        ge=0,
        description="the camera's points are thinned to one per voxel of this side before "
        "they are classified and traced (RTAB-Map's Grid/PreVoxelFiltering at Grid/CellSize); "
        "0: every pixel",
    )
    gap_fill_deg: float = Field(
        0.0,
        ge=0,
        lt=45,
        description="azimuth step of the free-space fill between a coarse lidar's columns "
        "(robot_agent.mapping.gapfill): gaps of the sweep are cleared as far as both of their "
        "neighbouring beams ran free; 0: off (the full profile's 1800 columns need none)",
    )
    gap_fill_max_deg: float = Field(
        2.0, gt=0, description="wider gaps between beams are left unknown (no returns there)"
    )

    # --- elevation and traversability
    elevation_max_range_m: float = Field(
        4.0,
        gt=0,
        description="ground used for elevation and steps. A VLP-16 0.15 m above the floor hits "
        "it densely out to its -3 degree ring (2.9 m), then only with the -1 degree ring at "
        "8.6 m, where a 1-degree pose tilt is 15 cm and half the 'ground' points are faces "
        "and tops that no lower ring contradicts",
    )
    elevation_max_count: int = Field(
        20, ge=1, description="running-mean memory in scans, so the estimate keeps adapting"
    )
    elevation_switch_votes: int = Field(
        3, ge=1, description="consistent votes that replace a cell's height estimate"
    )
    step_min_votes: int = Field(
        3, ge=1, description="scans that must measure an edge before it counts as a step"
    )
    slope_k: int = Field(
        4, ge=2, description="slopes come from height differences of cells this far apart"
    )
    slope_window_m: float = Field(0.2, gt=0, description="half-width of the slope-fit window")
    slope_min_edges: int = Field(6, ge=2, description="long edges a slope fit needs")
    slope_min_spread_cells: float = Field(
        1.5,
        gt=0,
        description="smallest eigenvalue of the mean s s^T (s: long-edge offsets, cells^2) of a "
        "fit: rejects edges that all run one way (slope_k^2 / 2 when half run along x)",
    )
    slope_obstacle_margin_m: float = Field(
        0.2,
        ge=0,
        description="ground this close to an occupied cell stays out of the slope fits: the "
        "classifier's mistakes (face bottoms taken for ground) gather there, and it lies inside "
        "the robot's radius anyway",
    )

    @model_validator(mode="after")
    def _consistent(self) -> MappingConfig:
        if self.free_prob > self.occupied_prob:
            raise ValueError(
                f"free_prob ({self.free_prob}) must not exceed occupied_prob ({self.occupied_prob})"
            )
        if self.bounds is not None:
            x0, y0, x1, y1 = self.bounds
            if not (x1 > x0 and y1 > y0):
                raise ValueError(f"bounds {self.bounds}: need x_min < x_max and y_min < y_max")
        if self.ground_max_slope_deg < self.max_slope_deg:
            raise ValueError("ground_max_slope_deg must be at least max_slope_deg")
        return self

    # --- derived values
    @property
    def band_top_m(self) -> float:
        """Obstacle band top above the local ground."""
        return self.robot_height_m + self.height_margin_m

    @property
    def occupied_log_odds(self) -> float:
        return math.log(self.occupied_prob / (1 - self.occupied_prob))

    @property
    def free_log_odds(self) -> float:
        return math.log(self.free_prob / (1 - self.free_prob))

    @classmethod
    def for_robot(
        cls,
        robot: RobotModelConfig,
        *,
        world: WorldConfig | None = None,
        sensor_height_m: float | None = None,
        margin_m: float = 0.0,
        **overrides: object,
    ) -> MappingConfig:
        """The config of one robot: its height and climbing limits, the world's bounds.

        ``sensor_height_m`` is the lidar above the ground at rest (spawn height plus the mount
        offset of the URDF); it stays the default when not given.
        """
        values: dict[str, object] = {
            "robot_height_m": robot.height_m,
            "max_step_m": robot.max_step_m,
            "max_slope_deg": robot.max_slope_deg,
        }
        if sensor_height_m is not None:
            values["sensor_height_m"] = sensor_height_m
        if world is not None:
            values["bounds"] = world_bounds(world.size_m, margin_m=margin_m)
        values.update(overrides)
        return cls(**values)
