"""Settings of the built-in frontier explorer.

Utility units are metres of path: a cluster's utility is ``gain_weight x gain_m2 -
cost_weight x cost_m - penalties``, so the defaults read as "one square metre of unknown area
is worth one metre of driving".
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ExploreConfig(BaseModel):
    """The built-in frontier explorer (utilities in metres of path, see the module doc)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # Frontier extraction
    max_cluster_extent_m: float = Field(
        2.0, gt=0, description="longer frontiers are cut into equal chunks, so goals stay local"
    )
    min_cluster_cells: int = Field(3, ge=1, description="smaller clusters are map noise")
    approach_m: float = Field(
        1.0,
        ge=0,
        description="a frontier cell counts as reachable when this close (through "
        "free space) to a cell the robot's centre can reach",
    )
    gain_radius_m: float = Field(2.5, gt=0, description="half-side of the gain square")
    robot_radius_m: float = Field(
        0.33,
        ge=0,
        description="clearance for the explorer's own cost-to-go field (when "
        "match_navigator is off, or the explorer runs without a navigator)",
    )
    match_navigator: bool = Field(
        False,
        description="the clearance is the global planner's lethal radius instead (the robot's "
        "radius, footprint padding and the local planner's cell margin), so the explorer picks "
        "only goals the planner can reach; off, it may choose frontiers behind gaps the planner "
        "will not take, and each ends 'no path'",
    )
    start_snap_m: float = Field(
        1.0, ge=0, description="how far the robot's cell may be snapped to a passable one"
    )

    # Utility
    gain_weight: float = Field(1.0, ge=0, description="per m^2 of unknown area")
    cost_weight: float = Field(1.0, ge=0, description="per metre of path")
    teammate_goal_radius_m: float = Field(
        4.0, ge=0, description="reach of the penalty around a teammate's announced goal"
    )
    teammate_goal_weight: float = Field(
        30.0, ge=0, description="penalty at a teammate's announced goal, fading to 0 at radius"
    )
    teammate_pose_radius_m: float = Field(
        2.0, ge=0, description="reach of the penalty around a teammate's position"
    )
    teammate_pose_weight: float = Field(5.0, ge=0, description="penalty at a teammate's position")

    # Hysteresis
    switch_margin: float = Field(
        5.0, ge=0, description="a new goal must beat the current one by this much utility ..."
    )
    switch_ratio: float = Field(0.25, ge=0, description="... or by this share of its utility")
    goal_match_m: float = Field(
        1.0,
        gt=0,
        description="the current goal is still a frontier while a frontier cell is "
        "this close to the point it looks at",
    )
    switch_min_progress_m: float = Field(
        1.0,
        ge=0,
        description="a goal given up for a better one before its path got this much shorter "
        "is avoided as a failed one for blacklist_s (never abandoned for it); 0: never",
    )
    goal_update_m: float = Field(
        0.5, ge=0, description="move the kept goal when its cluster's goal point moved this far"
    )

    # Blacklist
    blacklist_radius_m: float = Field(
        0.75, gt=0, description="frontier cells this close to a failed goal are avoided"
    )
    blacklist_s: float = Field(30.0, gt=0, description="sim seconds a failed goal is avoided")
    blacklist_backoff: float = Field(2.0, ge=1, description="expiry factor per further failure")
    max_attempts: int | None = Field(
        4, ge=1, description="failures after which a goal is abandoned for good; None: never"
    )
    max_visits: int | None = Field(
        2,
        ge=1,
        description="visits after which a frontier that stays (an unknown pocket the sensors "
        "cannot see into from there) is abandoned; None: never",
    )

    # Behaviour (the agent side: how often to plan, what to trust of the peers)
    plan_period_s: float = Field(
        1.0, gt=0, description="sim seconds between frontier searches (also on a goal's end)"
    )
    nav_grid_on_plan: bool = Field(
        False,
        description="the navigator takes the map's newest grid at each frontier search, which "
        "has just brought the map's layers up to date, instead of every nav.grid_period_s: "
        "the two share one layer update per search instead of each paying one (the policy "
        "behaviour, without searches, keeps nav.grid_period_s)",
    )
    peer_timeout_s: float = Field(
        20.0, gt=0, description="a teammate's beacon older than this no longer steers goals"
    )
    goal_timeout_s: float = Field(
        30.0,
        gt=0,
        description="a goal still running after this, plus goal_timeout_per_m "
        "per metre of its path, is aborted (and so blacklisted)",
    )
    goal_timeout_per_m: float = Field(
        3.0, ge=0, description="seconds per metre of path added to goal_timeout_s"
    )
