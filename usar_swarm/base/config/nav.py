"""Navigation settings (one pydantic model) and the robot limits the planners obey.

Names follow move_base / costmap_2d / dwa_local_planner where a counterpart exists, so that a
reader who knows the ROS stack the seed thesis used (§2.2.1, §4.2.3) can map one onto the other.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

if TYPE_CHECKING:
    from usar_swarm.base.config.models import RobotModelConfig

RecoveryName = Literal["rotate", "back_off", "clear_and_replan"]
_DEFAULT_RECOVERY: tuple[RecoveryName, ...] = ("clear_and_replan", "rotate", "back_off", "rotate")


class NavConfig(BaseModel):
    """Costmap, A*, DWA, recovery and goal-handling parameters (all SI units)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # --- costmap (costmap_2d inflation layer)
    footprint_padding_m: float = Field(
        0.05,
        ge=0,
        description="added to the robot's circumscribed radius for driving (costmap and DWA); "
        "turning on the spot needs the bare radius, so this is the room kept for turning away",
    )
    inflation_radius_m: float = Field(
        0.9, gt=0, description="cost decays to zero at this distance from an obstacle"
    )
    cost_scaling_factor: float = Field(
        4.0, gt=0, description="exponential decay rate of cost beyond the inscribed radius (1/m)"
    )
    allow_unknown: bool = Field(True, description="plan through unknown cells (move_base)")
    unknown_cost: int = Field(
        60, ge=0, le=252, description="cost of an unknown cell when allow_unknown is set"
    )
    lethal_threshold: int = Field(
        253, ge=1, le=255, description="cells with cost >= this block the global planner"
    )

    grid_period_s: float = Field(
        0.5,
        gt=0,
        description="sim seconds the navigator keeps its grid (the costmap's input) before it "
        "takes the map's newest; each take brings the map's derived layers up to date",
    )

    # --- global planner
    global_planner: Literal["astar"] = Field(
        "astar", description="global planner (A* on the costmap)"
    )
    cost_weight: float = Field(
        3.0, ge=0, description="step cost = length * (1 + cost_weight * cost / 252)"
    )
    heuristic_weight: float = Field(
        1.0, ge=1.0, description="> 1 gives weighted A* (faster, up to this factor suboptimal)"
    )
    snap_radius_m: float = Field(
        0.6, ge=0, description="a blocked start/goal snaps to the nearest free cell this close"
    )

    # --- local planner (dwa_local_planner)
    local_planner: Literal["dwa"] = Field("dwa", description="local planner (dynamic window)")
    max_speed_mps: float | None = Field(
        1.2, gt=0, description="cap below the robot's own top speed; None uses the robot's"
    )
    max_yaw_rate_rps: float | None = Field(
        None, gt=0, description="cap below the robot's own top yaw rate; None uses the robot's"
    )
    min_speed_mps: float = Field(0.0, le=0, description="slowest (reverse) speed DWA may pick")
    control_dt_s: float = Field(0.1, gt=0, description="period between two commands")
    sim_time_s: float = Field(1.5, gt=0, description="forward-simulation horizon")
    sim_dt_s: float = Field(0.1, gt=0, description="forward-simulation step")
    v_samples: int = Field(9, ge=2, description="forward speeds DWA samples in its window")
    w_samples: int = Field(21, ge=3, description="yaw rates DWA samples in its window")
    path_weight: float = Field(1.0, ge=0, description="distance of trajectory end to global path")
    goal_weight: float = Field(1.2, ge=0, description="distance of trajectory end to lookahead")
    heading_weight: float = Field(0.4, ge=0, description="heading error to the lookahead (rad)")
    clearance_weight: float = Field(0.6, ge=0, description="reward for clearance (m, capped)")
    speed_weight: float = Field(0.3, ge=0, description="reward for forward speed (m/s)")
    clearance_cap_m: float = Field(0.6, gt=0, description="clearance above this earns nothing")
    local_resolution_m: float = Field(
        0.025, gt=0, description="cell size of the local obstacle distance field"
    )
    lookahead_m: float = Field(
        0.6,
        gt=0,
        description="least arc length along the path to aim at (more when the fastest arc in "
        "the dynamic window reaches further within sim_time_s)",
    )
    rotate_in_place_rad: float = Field(
        1.3, gt=0, description="turn on the spot when the lookahead is further off than this"
    )
    rotate_speed_rps: float = Field(1.2, gt=0, description="yaw rate of in-place rotations")
    creep_speed_mps: float = Field(
        0.05, ge=0, description="below this the best arc makes no headway: turn to the path"
    )
    creep_lookahead_m: float = Field(
        0.3, gt=0, description="point along the path a robot making no headway turns to"
    )
    creep_heading_rad: float = Field(
        0.3, gt=0, description="heading error to that point below which it does not turn"
    )
    teammate_radius_m: float = Field(0.35, ge=0, description="radius of a teammate obstacle")
    obstacle_memory_s: float = Field(
        30.0,
        ge=0,
        description="local obstacle memory (costmap obstacle layer): the local planner keeps "
        "each lidar obstacle point, in the odometry frame, until a later ray passes through it "
        "or it is this old; 0: off (the latest scan only). A teammate the robot drives up to "
        "falls inside the lidar's minimum range and out of the scan",
    )
    obstacle_memory_blind_m: float = Field(
        0.5,
        ge=0,
        description="remembered points closer than this to the lidar (horizontally) are never "
        "cleared by rays: no return comes from there; keep it at least the lidar's min_range_m",
    )
    obstacle_memory_margin_m: float = Field(
        0.1,
        ge=0,
        description="remembered points inside obstacle_memory_blind_m count as discs of this "
        "radius: what the lidar cannot see may have moved closer (a teammate driving up)",
    )
    obstacle_memory_voxel_m: float = Field(
        0.05, gt=0, description="the memory keeps one point per square of this side"
    )
    teammate_slow_radius_m: float = Field(
        2.5,
        ge=0,
        description="within this distance of a teammate the robot drives no faster than "
        "teammate_slow_speed_mps: DWA's obstacles stand still over its horizon, a teammate "
        "does not, and two robots closing at full speed outrun the check",
    )
    teammate_slow_speed_mps: float = Field(
        0.4, gt=0, description="speed cap within teammate_slow_radius_m of a teammate"
    )
    unmapped_slow_radius_m: float = Field(
        2.5,
        ge=0,
        description="within this distance of a lidar obstacle point ahead on ground the robot's "
        "own map holds as free (a free cell unmapped_clear_m from the map's obstacles: a body "
        "that may be moving, such as a teammate the radio cannot tell about), the robot drives "
        "no faster than teammate_slow_speed_mps; 0 turns this off",
    )
    unmapped_clear_m: float = Field(
        0.3,
        ge=0,
        description="a lidar point counts as an unmapped body only this far from the map's "
        "nearest obstacle cell: a wall's points land a cell or two in front of its mapped cells",
    )
    teammate_timeout_s: float = Field(
        2.0,
        gt=0,
        description="a teammate's radio position older than this is not an obstacle: it has "
        "moved on (up to 2 m at full speed), and its own body is in the lidar anyway",
    )

    teammate_extrapolate_s: float = Field(
        1.0,
        ge=0,
        description="a teammate's beacon position is carried forward with its velocity (from "
        "its last two beacons) for at most this long: beacons come at the exchange rate (1 Hz)",
    )

    # --- rules of the road between teammates (robot_agent/nav/social.py)
    keep_right: bool = Field(
        True,
        description="pass an oncoming teammate on the right: both robots apply it, so two "
        "robots meeting head-on swerve apart instead of mirroring each other",
    )
    keep_right_range_m: float = Field(4.0, gt=0, description="oncoming teammates within this")
    keep_right_facing_rad: float = Field(
        1.3, gt=0, description="a teammate is oncoming when ahead and facing us within this"
    )
    keep_right_band_m: float = Field(
        1.5, gt=0, description="length of the costly band stamped on a teammate's passing-left side"
    )
    keep_right_cost: int = Field(240, ge=1, le=252, description="cost of that band (not lethal)")
    give_way: bool = Field(
        True,
        description="the lower-priority robot of a face-to-face deadlock backs off or steps "
        "aside (priority: the robot name, lowest first)",
    )
    give_way_radius_m: float = Field(
        1.5, gt=0, description="a teammate with right of way this close can cause a deadlock"
    )
    give_way_after_s: float = Field(
        2.0, gt=0, description="no give_way_progress_m within this near it counts as deadlock"
    )
    give_way_progress_m: float = Field(
        0.1, gt=0, description="progress that rules a deadlock out (see give_way_after_s)"
    )
    give_way_clear_m: float = Field(
        1.6, gt=0, description="the yielding robot moves off until the teammate is this far"
    )
    give_way_speed_mps: float = Field(0.3, gt=0, description="speed of the yielding robot")
    give_way_timeout_s: float = Field(6.0, gt=0, description="moving off ends after this")
    give_way_wait_s: float = Field(
        2.0, ge=0, description="then it stands still this long to let the teammate pass"
    )
    max_give_ways: int = Field(
        4, ge=0, description="give-ways per goal; later deadlocks go to the recoveries"
    )
    escape_tolerance_m: float = Field(
        0.02,
        ge=0,
        description="a robot already closer than its padded radius (a teammate drove up) may "
        "take an arc dipping this much below its current clearance, if the arc ends clear of it "
        "by escape_gain_m: side by side, driving on is tangential and never gains at first",
    )
    escape_gain_m: float = Field(
        0.03, gt=0, description="clearance gain an escape arc must end with"
    )
    passage_half_width_m: float = Field(
        0.0,
        ge=0,
        description="a path point this close to a static obstacle lies in a narrow passage (a "
        "doorway: 0.8 m for 1.4 m doors); 0 turns the passage slow-down off",
    )
    passage_slow_m: float = Field(
        1.0,
        ge=0,
        description="within this distance of a narrow passage on its path, and inside one, "
        "the robot drives no faster than passage_speed_mps: it cannot see round a door "
        "frame, and a teammate behind one is seen (lidar, radio) only when both are close",
    )
    passage_speed_mps: float = Field(0.5, gt=0, description="speed cap in and near a passage")
    passage_lookahead_m: float = Field(
        3.0, gt=0, description="path length ahead searched for the next narrow passage"
    )
    goal_occupied_near_m: float = Field(
        2.5, gt=0, description="within this of a goal a teammate stands on, the robot waits"
    )
    goal_occupied_timeout_s: float = Field(
        12.0,
        gt=0,
        description="a goal a teammate keeps standing on ends 'unreachable' after this long "
        "waiting near it (no recoveries meanwhile: they cannot move the teammate)",
    )

    # --- goal
    goal_tolerance_m: float = Field(0.25, gt=0, description="a goal this close is reached")
    yaw_tolerance_rad: float = Field(
        0.2, gt=0, description="heading error allowed at a goal that asks for a yaw"
    )
    hold_s_default: float = Field(0.0, ge=0, description="seconds to hold at a reached goal")
    replan_period_s: float = Field(2.0, gt=0, description="replan at least this often")
    planner_patience_s: float = Field(
        3.0, gt=0, description="time without a valid plan before a recovery is tried"
    )
    blocked_check_m: float = Field(
        6.0, gt=0, description="path length ahead checked for newly lethal cells each tick"
    )
    blocked_memory_m: float = Field(
        0.3,
        ge=0,
        description="where the path ahead turned lethal stays blocked, this far around, for the "
        "rest of the goal (0: forget). A narrow passage at the limit of the map's resolution "
        "opens when seen from afar and closes up close; without the memory the robot drives "
        "back and forth between two such passages for good (each far one looks open)",
    )
    goal_timeout_s: float | None = Field(
        None,
        gt=0,
        description="a goal not reached after this plus goal_timeout_per_m times its "
        "straight-line distance ends 'aborted' (None: no limit, as move_base)",
    )
    goal_timeout_per_m: float = Field(
        0.0, ge=0, description="seconds per metre of straight-line distance added to the limit"
    )

    # --- stuck detection and recovery (move_base recovery_behaviors)
    stuck_time_s: float = Field(5.0, gt=0, description="window in which progress is required")
    stuck_progress_m: float = Field(0.15, gt=0, description="progress needed within the window")
    recovery_sequence: list[RecoveryName] = Field(
        default_factory=lambda: list(_DEFAULT_RECOVERY),
        min_length=1,
        description="recoveries tried in turn while a robot is stuck",
    )
    max_recoveries: int = Field(
        4, ge=0, description="failed recoveries in a row after which a goal is unreachable"
    )
    recovery_reset_m: float = Field(
        1.0, gt=0, description="moving this far after a recovery clears the failure count"
    )
    rotate_recovery_rad: float = Field(6.283, gt=0, description="angle of a rotate recovery")
    back_off_m: float = Field(0.4, gt=0, description="distance of a back-off recovery")
    back_off_speed_mps: float = Field(0.25, gt=0, description="reverse speed of a back-off")
    recovery_timeout_s: float = Field(10.0, gt=0, description="a behaviour ends after this")

    @model_validator(mode="after")
    def _consistent(self) -> NavConfig:
        if self.sim_dt_s > self.sim_time_s:
            raise ValueError(f"sim_dt_s ({self.sim_dt_s}) exceeds sim_time_s ({self.sim_time_s})")
        return self


@dataclass(frozen=True)
class RobotLimits:
    """What the planners need to know about the robot: a circle plus velocity limits.

    The footprint is approximated by its circumscribed circle: conservative for a 0.51 x 0.43 m
    Jackal (radius 0.33 m), and it makes collision checks independent of the heading, which is
    what lets DWA score every sample with one distance-field lookup per pose.
    """

    radius_m: float
    max_speed_mps: float
    max_yaw_rate_rps: float
    max_accel_mps2: float
    max_yaw_accel_rps2: float

    def capped(self, cfg: NavConfig) -> RobotLimits:
        """These limits under the navigation config's caps (speed, yaw rate)."""
        return replace(
            self,
            max_speed_mps=min(cfg.max_speed_mps or self.max_speed_mps, self.max_speed_mps),
            max_yaw_rate_rps=min(
                cfg.max_yaw_rate_rps or self.max_yaw_rate_rps, self.max_yaw_rate_rps
            ),
        )

    @classmethod
    def from_model(cls, model: RobotModelConfig) -> RobotLimits:
        return cls(
            radius_m=model.radius_m,
            max_speed_mps=model.max_speed_mps,
            max_yaw_rate_rps=model.max_yaw_rate_rps,
            max_accel_mps2=model.max_accel_mps2,
            max_yaw_accel_rps2=model.max_yaw_accel_rps2,
        )
