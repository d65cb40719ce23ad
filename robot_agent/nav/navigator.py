"""The goal state machine: move_base's job, as a pure object stepped once per control tick.

::

    set_goal ─► PLANNING ──path──► DRIVING ──at goal──► (align yaw) ─► HOLDING ──hold_s──► DONE
                  ▲   │ no path for      │ stuck / path blocked
                  │   ▼ planner_patience ▼
                  └── RECOVERING ◄───────┘   (max_recoveries failed in a row ─► DONE, unreachable)

A goal ends exactly once, with an outcome: ``reached``, ``unreachable``, ``aborted`` (``cancel``)
or ``preempted`` (a new ``set_goal`` while one is running). The result is handed back by the next
``step`` (and ``cancel`` returns it at once) with the time taken and the distance driven, which
is what the exploration metrics and an external policy need.

The navigator owns no clock and no I/O: ``step(now, ...)`` gets sim time, the pose and velocity
from SLAM/odometry, the occupancy grid, lidar obstacle points and teammates' positions, and
returns the velocity command.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

import numpy as np

from robot_agent.nav.astar import GLOBAL_PLANNERS, PlanResult
from robot_agent.nav.costmap import (
    LETHAL,
    build_costmap,
    on_free_ground,
    stamp_discs,
)
from robot_agent.nav.dwa import LOCAL_PLANNERS, LocalField
from robot_agent.nav.recovery import RecoveryBehaviour, RecoveryManager, StuckDetector
from robot_agent.nav.social import (
    GiveWay,
    Passage,
    TeamState,
    as_team_state,
    blocking_mate,
    goal_occupied,
    keep_right_cost,
    next_passage,
    oncoming,
)
from usar_swarm.base.config.nav import NavConfig, RobotLimits
from usar_swarm.base.geometry import wrap_angle

# Remembered blocked path points per goal (the newest kept): bounds a re-stamping
_MAX_BLOCKED_POINTS = 400


class NavState(str, Enum):
    IDLE = "idle"
    PLANNING = "planning"
    DRIVING = "driving"
    RECOVERING = "recovering"
    HOLDING = "holding"
    DONE = "done"


class Outcome(str, Enum):
    REACHED = "reached"
    UNREACHABLE = "unreachable"
    ABORTED = "aborted"
    PREEMPTED = "preempted"


class NavGrid(NamedTuple):
    """The occupancy grid as the navigator needs it (row = y index, col = x index).

    ``version``: bump it when the grid changes; with the same version the costmap of the last
    tick is reused (None rebuilds every tick).
    """

    state: np.ndarray  # int8: -1 unknown, 0 free, 1 occupied
    traversable: np.ndarray  # bool
    origin: tuple[float, float]  # (x, y) of cell (0, 0)'s corner
    resolution: float
    version: int | None = None


@dataclass(frozen=True)
class GoalResult:
    goal_id: int
    goal: tuple[float, float, float | None]
    outcome: Outcome
    time_s: float  # from set_goal to the outcome, hold included
    distance_m: float  # driven while the goal was active
    recoveries: int
    message: str = ""
    start_xy: tuple[float, float] | None = None  # where the robot was when the goal started
    t_start: float | None = None  # sim time the goal started

    @property
    def straight_m(self) -> float:
        """Straight-line distance from the start to the goal (nan when unknown)."""
        if self.start_xy is None:
            return math.nan
        return math.hypot(self.goal[0] - self.start_xy[0], self.goal[1] - self.start_xy[1])


@dataclass(frozen=True)
class NavStatus:
    state: NavState
    goal_id: int | None
    results: tuple[GoalResult, ...] = ()  # goals that ended since the last step, oldest first
    mode: str = ""  # what produced the command: dwa, rotate, stop, align, hold, <recovery>
    path_xy: np.ndarray | None = None

    @property
    def result(self) -> GoalResult | None:
        return self.results[-1] if self.results else None

    @property
    def outcome(self) -> Outcome | None:
        return self.results[-1].outcome if self.results else None


@dataclass
class NavTimes:
    """Wall milliseconds of the planners, summed with counts (what the nav eval reports).

    The global figure covers the A* searches only; the local one the local obstacle field
    plus the DWA sampling, i.e. the whole per-tick cost of local control.
    """

    plan_ms: float = 0.0
    plans: int = 0
    local_ms: float = 0.0
    local_steps: int = 0
    costmap_ms: float = 0.0
    costmaps: int = 0

    def as_dict(self) -> dict[str, float | int]:
        return {
            "plans": self.plans,
            "plan_ms": round(self.plan_ms / max(self.plans, 1), 3),
            "local_steps": self.local_steps,
            "local_ms": round(self.local_ms / max(self.local_steps, 1), 3),
            "costmaps": self.costmaps,
            "costmap_ms": round(self.costmap_ms / max(self.costmaps, 1), 3),
        }


@dataclass
class _Goal:
    goal_id: int
    x: float
    y: float
    yaw: float | None
    hold_s: float
    t_start: float | None
    distance: float = 0.0
    plan: PlanResult | None = None
    path_index: int = 0
    last_plan_t: float = -math.inf
    no_plan_since: float | None = None
    arrived: bool = False
    hold_start: float | None = None
    recovery: RecoveryBehaviour | None = None
    recoveries: int = 0
    start_xy: np.ndarray | None = None  # where the robot was when the goal started
    give_way: GiveWay | None = None
    give_ways: int = 0
    occupied_since: float | None = None  # a teammate stands on the goal since then
    snap_ok: bool = False  # the goal lies in a static obstacle's inflation: its stand-in counts
    blocked_xy: np.ndarray | None = None  # [K, 2] where the path ahead turned lethal (memory)
    blocked_mask: np.ndarray | None = None  # those places as cells (rebuilt when the grid moves)
    blocked_key: tuple | None = None  # (origin, shape) the mask was built for
    over_flags: bool = False  # planned and driven with the map's traversability flags ignored


class Navigator:
    """move_base-style navigation: costmap, A* global path, DWA control, recovery, outcomes."""

    def __init__(self, cfg: NavConfig, limits: RobotLimits) -> None:
        self.cfg = cfg
        limits = limits.capped(cfg)
        self.limits = limits
        self.planner = GLOBAL_PLANNERS[cfg.global_planner](
            lethal_threshold=cfg.lethal_threshold,
            cost_weight=cfg.cost_weight,
            heuristic_weight=cfg.heuristic_weight,
            snap_radius_m=cfg.snap_radius_m,
        )
        self.local = LOCAL_PLANNERS[cfg.local_planner](cfg, limits)
        self.stuck = StuckDetector(window_s=cfg.stuck_time_s, progress_m=cfg.stuck_progress_m)
        self.recovery = RecoveryManager(cfg)
        self.deadlock = StuckDetector(
            window_s=cfg.give_way_after_s, progress_m=cfg.give_way_progress_m
        )
        self.robot_radius = limits.radius_m + cfg.footprint_padding_m
        self._goal: _Goal | None = None
        self._pending: list[GoalResult] = []
        self._next_id = 1
        self._now: float | None = None
        self._last_xy: np.ndarray | None = None
        self._cost: np.ndarray | None = None
        self._clear: np.ndarray | None = None  # static obstacle distance (m) of each cell
        self._cost_key: tuple[int, int | None] | None = None
        self._flagless: np.ndarray | None = None  # the costmap with flagged ground as free
        self._flagless_key: tuple[int, int | None] | None = None
        self._lethal: tuple[np.ndarray, np.ndarray] | None = None  # a costmap, its lethal cells
        self._state = NavState.IDLE
        self.times = NavTimes()
        self.unmapped_slow = False  # the last driving tick was capped for an unmapped body
        self.unmapped_idx = np.zeros(0, dtype=np.intp)  # which scan points made it so

    # ------------------------------------------------------------------ goal API

    @property
    def active(self) -> bool:
        return self._goal is not None

    @property
    def costmap(self) -> np.ndarray | None:
        """The costmap of the last tick (for pictures and debugging)."""
        return self._cost

    def set_goal(
        self,
        x: float,
        y: float,
        yaw: float | None = None,
        *,
        hold_s: float | None = None,
        now: float | None = None,
    ) -> int:
        """Start a new goal (a running one ends ``preempted``); returns the new goal's id."""
        if self._goal is not None:
            self._finish(Outcome.PREEMPTED, now, "replaced by a new goal")
        t0 = now if now is not None else self._now
        hold = self.cfg.hold_s_default if hold_s is None else hold_s
        self._goal = _Goal(self._next_id, float(x), float(y), yaw, float(hold), t0)
        if self._last_xy is not None:
            self._goal.start_xy = self._last_xy.copy()
        self._next_id += 1
        self._state = NavState.PLANNING
        self.recovery.reset()
        self.local.reset()
        if self._last_xy is not None and t0 is not None:
            self.stuck.reset(t0, self._last_xy)
            self.deadlock.reset(t0, self._last_xy)
        return self._goal.goal_id

    def cancel(self, *, now: float | None = None) -> GoalResult | None:
        """Stop pursuing the current goal (outcome ``aborted``); None when there was none."""
        if self._goal is None:
            return None
        return self._finish(Outcome.ABORTED, now, "cancelled")

    # ------------------------------------------------------------------ the tick

    def step(
        self,
        now: float,
        pose: tuple[float, float, float] | np.ndarray,
        velocity: tuple[float, float],
        grid: NavGrid | tuple,
        scan_xy: np.ndarray | None = None,
        teammates_xy: TeamState | np.ndarray | list | None = None,
    ) -> tuple[float, float, NavStatus]:
        """One control tick: returns (v, w) to command and the navigation status.

        ``teammates_xy``: their positions [K, 2], or a ``TeamState`` with heading, velocity and
        right of way (what the rules of ``social`` need; positions alone only make obstacles).
        """
        pose = np.asarray(pose, dtype=float)
        self.unmapped_slow = False
        team = as_team_state(teammates_xy)
        grid = grid if isinstance(grid, NavGrid) else NavGrid(*grid)
        xy = pose[:2]

        # Odometry bookkeeping
        goal = self._goal
        if goal is not None:
            if goal.t_start is None:
                goal.t_start = now
                self.stuck.reset(now, xy)
                self.deadlock.reset(now, xy)
            if goal.start_xy is None:
                goal.start_xy = xy.copy()
            if self._last_xy is not None:
                goal.distance += float(np.hypot(*(xy - self._last_xy)))
        self._now, self._last_xy = now, xy.copy()
        if goal is None:
            return self._emit(*self._brake(velocity), mode="stop")

        # A goal past its time limit ends (aborted), as a user's cancel would
        if self._timed_out(goal, now):
            self._finish(Outcome.ABORTED, now, "timeout")
            return self._emit(*self._brake(velocity), mode="stop")

        # Costmap (reused while the grid version is unchanged) and local obstacle field
        cost = self._flagless_costmap(grid) if goal.over_flags else self._costmap(grid)
        t0 = time.perf_counter()
        field = self.local.local_field(
            xy,
            scan_xy=scan_xy,
            teammates_xy=team.xy,
            teammates_velocity=team.velocity,
            lethal=self._lethal_of(cost),
            origin=grid.origin,
            resolution=grid.resolution,
        )
        self.times.local_ms += (time.perf_counter() - t0) * 1e3
        base_cost = self._with_teammates(cost, grid, pose, team, goal=(goal.x, goal.y))
        plan_cost = self._with_blocked_memory(base_cost, goal, grid)

        # At the goal: align the heading if asked, hold, then report reached
        if goal.arrived or self._at_goal(goal, xy):
            return self._arrive(goal, now, pose, velocity)

        # A goal a teammate stands on: wait near it (no recoveries), give up if it stays
        if self._wait_for_occupied_goal(goal, now, xy, team):
            self._finish(Outcome.UNREACHABLE, now, "goal occupied by a teammate")
            return self._emit(*self._brake(velocity), mode="stop")

        # Giving way, or a recovery behaviour, owns the wheels until it ends
        if goal.give_way is not None:
            return self._give_way(goal, now, pose, velocity, field, team)
        if goal.recovery is not None:
            return self._recover(goal, now, pose, velocity, field)

        # Face to face with a teammate that has right of way: give way
        if self._state == NavState.DRIVING and self._deadlocked(goal, now, xy, team):
            return self._start_give_way(goal, now, pose, velocity, team)

        # Stuck while driving: next recovery, or give up
        self.recovery.note_position(xy)
        if self._state == NavState.DRIVING and self.stuck.update(now, xy):
            return self._start_recovery(goal, now, pose, velocity, "stuck")

        # Global plan: periodically, when missing, or when the path ahead became lethal
        # (where the map made it so is remembered for this goal and avoided from now on; a
        # teammate moves on, and is not)
        blocked = self._path_blocked(goal, plan_cost, xy)
        if blocked:
            static = self._blocked_points(goal, cost, xy)
            if len(static) and self._remember_blocked(goal, static, xy, grid.resolution):
                plan_cost = self._with_blocked_memory(base_cost, goal, grid)
        if goal.plan is None or now - goal.last_plan_t >= self.cfg.replan_period_s or blocked:

            def flagless() -> np.ndarray:
                free = self._flagless_costmap(grid)
                return self._with_teammates(free, grid, pose, team, goal=(goal.x, goal.y))

            self._replan(goal, now, plan_cost, grid, xy, fallback=base_cost, flagless=flagless)
        if goal.plan is None:
            if goal.no_plan_since is not None and (
                now - goal.no_plan_since >= self.cfg.planner_patience_s
            ):
                return self._start_recovery(goal, now, pose, velocity, "no path")
            self._state = NavState.PLANNING
            return self._emit(*self._brake(velocity), mode="stop")

        # Local control along the remaining path
        if self._state != NavState.DRIVING:
            self.stuck.reset(now, xy)
            self.deadlock.reset(now, xy)
            self._state = NavState.DRIVING
        path = goal.plan.xy
        goal.path_index = self._advance(path, goal.path_index, xy, grid.resolution)

        # Slow down in and just before narrow passages (doorways)
        passage = self._passage_ahead(goal, xy)
        unmapped = self._unmapped_speed_cap(pose, scan_xy, grid)
        self.unmapped_slow = unmapped is not None
        caps = [self._teammate_speed_cap(pose, field.teammates), unmapped]
        caps.append(self._passage_cap(passage))
        v_cap = min((c for c in caps if c is not None), default=None)
        t0 = time.perf_counter()
        res = self.local.plan(
            pose=pose,
            velocity=velocity,
            path_xy=path[goal.path_index :],
            field=field,
            v_cap=v_cap,
        )
        self.times.local_ms += (time.perf_counter() - t0) * 1e3
        self.times.local_steps += 1
        return self._emit(res.v, res.w, mode=res.mode, path=path)

    # ------------------------------------------------------------------ pieces of the tick

    def _costmap(self, grid: NavGrid) -> np.ndarray:
        key = (id(grid.state), grid.version)
        if self._cost is None or grid.version is None or key != self._cost_key:
            t0 = time.perf_counter()
            clear = None
            if self.cfg.passage_half_width_m > 0.0 or self.cfg.unmapped_slow_radius_m > 0.0:
                clear = np.empty(grid.state.shape, dtype=np.float32)
            self._cost = build_costmap(
                grid.state,
                grid.traversable,
                resolution=grid.resolution,
                robot_radius=self.lethal_radius(grid.resolution),
                inflation_radius=self.cfg.inflation_radius_m,
                cost_scaling=self.cfg.cost_scaling_factor,
                unknown_cost=self.cfg.unknown_cost if self.cfg.allow_unknown else None,
                clearance=clear,
            )
            if clear is not None:
                self._clear = clear
            self._cost_key = key
            self.times.costmap_ms += (time.perf_counter() - t0) * 1e3
            self.times.costmaps += 1
        return self._cost

    def _lethal_of(self, cost: np.ndarray) -> np.ndarray:
        """``cost == LETHAL``, kept while the same costmap array comes back (the costmaps are
        never written after they are built)."""
        if self._lethal is None or self._lethal[0] is not cost:
            self._lethal = (cost, cost == LETHAL)
        return self._lethal[1]

    def lethal_radius(self, resolution: float) -> float:
        """How close to an obstacle cell the robot's centre may not come on a grid of
        ``resolution``: its radius, the footprint padding and the local planner's cell margin."""
        return self.robot_radius + self.local.lethal_margin(resolution)

    def _flagless_costmap(self, grid: NavGrid) -> np.ndarray:
        """The costmap with every known-free cell traversable: the mapper's slope and step
        flags ignored (occupied cells stay lethal). Reused while the grid is unchanged."""
        key = (id(grid.state), grid.version)
        if self._flagless is None or grid.version is None or key != self._flagless_key:
            free = grid.traversable.astype(bool) | (grid.state == 0)
            self._flagless = build_costmap(
                grid.state,
                free,
                resolution=grid.resolution,
                robot_radius=self.lethal_radius(grid.resolution),
                inflation_radius=self.cfg.inflation_radius_m,
                cost_scaling=self.cfg.cost_scaling_factor,
                unknown_cost=self.cfg.unknown_cost if self.cfg.allow_unknown else None,
            )
            self._flagless_key = key
        return self._flagless

    def _with_teammates(
        self,
        cost: np.ndarray,
        grid: NavGrid,
        pose: np.ndarray,
        team: TeamState,
        *,
        goal: tuple[float, float],
    ) -> np.ndarray:
        """The costmap with each teammate near enough to matter stamped as a blocked disc,
        and the keep-right band beside each oncoming one.

        The disc keeps the global path as far from a teammate as DWA demands (robot plus
        teammate radius plus the lethal-cell margin). A teammate so close that its disc would
        cover the robot itself is left to DWA: stamping it would block the path's start. One
        standing on the goal is left out too: the path leads up to it, DWA stops short, and
        the robot waits there (``_wait_for_occupied_goal``) instead of finding no path.
        """
        mates = team.xy
        if len(mates) == 0:
            return cost
        margin = self.local.lethal_margin(grid.resolution)
        radius = self.robot_radius + self.cfg.teammate_radius_m + margin
        d = np.hypot(*(mates - pose[:2]).T)
        near = (d > radius + grid.resolution) & (d <= self.cfg.blocked_check_m + radius)
        near &= np.hypot(*(mates - np.asarray(goal)).T) > radius
        if not near.any():
            return cost
        out = stamp_discs(
            cost, mates[near], radius=radius, origin=grid.origin, resolution=grid.resolution
        )
        if self.cfg.keep_right:
            cfg = self.cfg
            ahead = near & oncoming(
                pose, team, range_m=cfg.keep_right_range_m, facing_rad=cfg.keep_right_facing_rad
            )
            out = keep_right_cost(
                out,
                pose,
                mates[ahead],
                radius=radius,
                band_m=cfg.keep_right_band_m,
                value=cfg.keep_right_cost,
                origin=grid.origin,
                resolution=grid.resolution,
            )
        return out

    def _wait_for_occupied_goal(
        self, goal: _Goal, now: float, xy: np.ndarray, team: TeamState
    ) -> bool:
        """Track a teammate standing on the goal while the robot is near it; True once it
        has stood there ``goal_occupied_timeout_s``. Waiting is not being stuck."""
        target = self._target_xy(goal)
        near = float(np.hypot(*(xy - target))) <= self.cfg.goal_occupied_near_m
        radius = self.robot_radius + self.cfg.teammate_radius_m
        if not near or not goal_occupied(target, team, radius=radius):
            goal.occupied_since = None
            return False
        if goal.occupied_since is None:
            goal.occupied_since = now
        self.stuck.reset(now, xy)
        self.deadlock.reset(now, xy)
        return now - goal.occupied_since >= self.cfg.goal_occupied_timeout_s

    def _deadlocked(self, goal: _Goal, now: float, xy: np.ndarray, team: TeamState) -> bool:
        """No progress for ``give_way_after_s`` with a teammate that has right of way near."""
        cfg = self.cfg
        stalled = self.deadlock.update(now, xy)
        if not cfg.give_way or goal.give_ways >= cfg.max_give_ways or not stalled:
            return False
        return blocking_mate(xy, team, radius_m=cfg.give_way_radius_m) is not None

    def _start_give_way(
        self,
        goal: _Goal,
        now: float,
        pose: np.ndarray,
        velocity: tuple[float, float],
        team: TeamState,
    ) -> tuple[float, float, NavStatus]:
        k = blocking_mate(pose[:2], team, radius_m=self.cfg.give_way_radius_m)
        assert k is not None
        goal.give_way = GiveWay(self.cfg)
        goal.give_way.start(now, team.xy[k])
        goal.give_ways += 1
        self._state = NavState.RECOVERING
        return self._emit(*self._brake(velocity), mode=GiveWay.name)

    def _give_way(
        self,
        goal: _Goal,
        now: float,
        pose: np.ndarray,
        velocity: tuple[float, float],
        field: LocalField,
        team: TeamState,
    ) -> tuple[float, float, NavStatus]:
        assert goal.give_way is not None
        cmd = goal.give_way.step(now, pose, team, self.local, field)
        if cmd is None:
            # Done: plan afresh from here (the teammate has moved on, or is stamped in)
            goal.give_way = None
            goal.plan = None
            goal.no_plan_since = now
            self.stuck.reset(now, pose[:2])
            self.deadlock.reset(now, pose[:2])
            self.local.reset()
            self._state = NavState.PLANNING
            return self._emit(*self._brake(velocity), mode=GiveWay.name)
        return self._emit(*self._limit(*cmd, velocity), mode=GiveWay.name)

    def _teammate_speed_cap(self, pose: np.ndarray, mates: np.ndarray) -> float | None:
        """The slow-down near a teammate, for teammates ahead of the robot only: one behind
        (the robot is driving away from it, as a team leaving its start corner does) cannot be
        run into, and capping there only delays the team."""
        if len(mates) == 0:
            return None
        rel = mates - pose[:2]
        ahead = rel @ np.array([np.cos(pose[2]), np.sin(pose[2])]) > 0.0
        near = np.hypot(*rel.T) <= self.cfg.teammate_slow_radius_m
        return self.cfg.teammate_slow_speed_mps if (ahead & near).any() else None

    def _unmapped_speed_cap(
        self, pose: np.ndarray, scan_xy: np.ndarray | None, grid: NavGrid
    ) -> float | None:
        """The teammate slow-down for what the lidar alone shows: an obstacle point ahead,
        within ``unmapped_slow_radius_m``, on ground the map holds as free and clear of its
        obstacles (``on_free_ground``: something has come where the map saw nothing). With
        the radio down a teammate is known only as such points, and DWA takes them for
        standing still: two robots crossing at 1-1.2 m/s saw each other in time but could
        not brake in it."""
        radius = self.cfg.unmapped_slow_radius_m
        clear = self._clear  # of the last grid the costmap was built for (kept while the
        # goal plans over flags): a grid that has grown since is not read through it
        if radius <= 0.0 or scan_xy is None or len(scan_xy) == 0 or clear is None:
            return None
        if clear.shape != grid.state.shape:
            return None
        rel = np.asarray(scan_xy, dtype=float)[:, :2] - pose[:2]
        ahead = rel @ np.array([np.cos(pose[2]), np.sin(pose[2])]) > 0.0
        ahead &= np.hypot(*rel.T) <= radius
        if not ahead.any():
            return None
        pts = np.asarray(scan_xy, dtype=float)[ahead, :2]
        free = on_free_ground(
            grid.state,
            clear,
            pts,
            origin=grid.origin,
            resolution=grid.resolution,
            min_clear_m=self.cfg.unmapped_clear_m,
        )
        self.unmapped_idx = np.nonzero(ahead)[0][free]
        return self.cfg.teammate_slow_speed_mps if free.any() else None

    def _passage_ahead(self, goal: _Goal, xy: np.ndarray) -> Passage | None:
        """The next narrow stretch of the path within ``passage_lookahead_m``, or None."""
        if goal.plan is None or self._clear is None or self.cfg.passage_half_width_m <= 0.0:
            return None
        cells = goal.plan.cells[goal.path_index :]
        rows, cols = self._clear.shape
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
        clear = np.full(len(cells), np.inf)
        clear[ok] = self._clear[cells[ok, 0], cells[ok, 1]]
        path = np.vstack([xy[None], goal.plan.xy[goal.path_index :]])
        return next_passage(
            path,
            np.r_[np.inf, clear],
            half_width_m=self.cfg.passage_half_width_m,
            lookahead_m=self.cfg.passage_lookahead_m,
        )

    def _passage_cap(self, passage: Passage | None) -> float | None:
        """The speed cap in and just before a narrow passage."""
        if passage is None or passage.distance_m > self.cfg.passage_slow_m:
            return None
        return self.cfg.passage_speed_mps

    def _timed_out(self, goal: _Goal, now: float) -> bool:
        limit = self.cfg.goal_timeout_s
        if limit is None or goal.t_start is None:
            return False
        if goal.start_xy is not None:
            straight = float(np.hypot(goal.x - goal.start_xy[0], goal.y - goal.start_xy[1]))
            limit += self.cfg.goal_timeout_per_m * straight
        return now - goal.t_start > limit

    def _target_xy(self, goal: _Goal) -> np.ndarray:
        """Where the robot must get to: the goal, or its snapped stand-in when the goal itself
        lies in a static obstacle's inflation (a teammate on the goal does not move it)."""
        if goal.plan is not None and goal.plan.goal_snapped and goal.snap_ok:
            return goal.plan.goal_xy
        return np.array([goal.x, goal.y])

    def _at_goal(self, goal: _Goal, xy: np.ndarray) -> bool:
        return float(np.hypot(*(xy - self._target_xy(goal)))) <= self.cfg.goal_tolerance_m

    def _arrive(
        self, goal: _Goal, now: float, pose: np.ndarray, velocity: tuple[float, float]
    ) -> tuple[float, float, NavStatus]:
        goal.arrived = True
        if goal.yaw is not None and goal.hold_start is None:
            err = float(wrap_angle(goal.yaw - pose[2]))
            if abs(err) > self.cfg.yaw_tolerance_rad:
                self._state = NavState.DRIVING
                w = float(np.clip(2.0 * err, -self.cfg.rotate_speed_rps, self.cfg.rotate_speed_rps))
                return self._emit(*self._limit(0.0, w, velocity), mode="align")
        if goal.hold_start is None:
            goal.hold_start = now
        self._state = NavState.HOLDING
        if now - goal.hold_start >= goal.hold_s:
            self._finish(Outcome.REACHED, now, "")
            return self._emit(*self._brake(velocity), mode="stop")
        return self._emit(*self._brake(velocity), mode="hold")

    def _start_recovery(
        self, goal: _Goal, now: float, pose: np.ndarray, velocity: tuple[float, float], why: str
    ) -> tuple[float, float, NavStatus]:
        behaviour = self.recovery.next(now, pose)
        if behaviour is None:
            self._finish(
                Outcome.UNREACHABLE, now, f"{why}; {self.cfg.max_recoveries} recoveries failed"
            )
            return self._emit(*self._brake(velocity), mode="stop")
        goal.recovery = behaviour
        goal.recoveries += 1
        self._state = NavState.RECOVERING
        return self._emit(*self._brake(velocity), mode=behaviour.name)

    def _recover(
        self,
        goal: _Goal,
        now: float,
        pose: np.ndarray,
        velocity: tuple[float, float],
        field: LocalField,
    ) -> tuple[float, float, NavStatus]:
        behaviour = goal.recovery
        assert behaviour is not None
        cmd = behaviour.step(now, pose)
        # A behaviour ends when done, or as soon as its motion would hit something
        if cmd is not None and not self.local.is_safe(field, pose, *cmd):
            cmd = None
        if cmd is None:
            goal.recovery = None
            if behaviour.clears_path:
                goal.plan = None
            goal.no_plan_since = now
            self.stuck.reset(now, pose[:2])
            self.local.reset()
            self._state = NavState.PLANNING
            return self._emit(*self._brake(velocity), mode=behaviour.name)
        return self._emit(*self._limit(*cmd, velocity), mode=behaviour.name)

    def _replan(
        self,
        goal: _Goal,
        now: float,
        cost: np.ndarray,
        grid: NavGrid,
        xy: np.ndarray,
        *,
        fallback: np.ndarray | None = None,
        flagless: Callable[[], np.ndarray] | None = None,
    ) -> None:
        """Plan on ``cost``; when that finds no path and the goal remembers blocked places,
        forget them and plan on ``fallback`` (the costmap without them): a memory must never
        make a reachable goal unreachable.

        When there is still no path and the map flags some known-free ground as not
        traversable, plan on ``flagless()`` (the costmap with those flags ignored); if that
        finds a path the goal keeps to it, local planner included, until it ends. A flag is
        one cell's slope or step estimate, and a few wrong ones beside a doorway's jambs,
        each inflated by the robot radius, shut it for good: the robot cannot get near
        enough to measure them again. Where flagged ground is the only way, trying it beats
        giving up; where another way exists, flags are honoured as before."""
        t0 = time.perf_counter()
        start_xy, goal_xy = (float(xy[0]), float(xy[1])), (goal.x, goal.y)
        plan = self.planner.plan(
            cost, origin=grid.origin, resolution=grid.resolution, start_xy=start_xy, goal_xy=goal_xy
        )
        if plan is None and goal.blocked_xy is not None and fallback is not None:
            goal.blocked_xy = goal.blocked_mask = None
            cost = fallback
            plan = self.planner.plan(
                cost, origin=grid.origin, resolution=grid.resolution, start_xy=start_xy,
                goal_xy=goal_xy,
            )  # fmt: skip
        if plan is None and flagless is not None and not goal.over_flags:
            if ((grid.state == 0) & ~grid.traversable.astype(bool)).any():
                plan = self.planner.plan(
                    flagless(), origin=grid.origin, resolution=grid.resolution,
                    start_xy=start_xy, goal_xy=goal_xy,
                )  # fmt: skip
                goal.over_flags = plan is not None
        self.times.plan_ms += (time.perf_counter() - t0) * 1e3
        self.times.plans += 1
        goal.last_plan_t = now
        if plan is not None:
            goal.plan, goal.path_index, goal.no_plan_since = plan, 0, None
            goal.snap_ok = self._statically_blocked(goal, grid)
            return
        # Keep a still-valid old path; otherwise start the patience clock
        if goal.plan is not None and not self._path_blocked(goal, cost, xy):
            return
        goal.plan = None
        if goal.no_plan_since is None:
            goal.no_plan_since = now

    def _statically_blocked(self, goal: _Goal, grid: NavGrid) -> bool:
        """Whether the goal cell is blocked in the costmap without teammates."""
        cost = self._cost
        if cost is None:
            return False
        c = int(math.floor((goal.x - grid.origin[0]) / grid.resolution))
        r = int(math.floor((goal.y - grid.origin[1]) / grid.resolution))
        rows, cols = cost.shape
        return not (0 <= r < rows and 0 <= c < cols) or cost[r, c] >= self.cfg.lethal_threshold

    def _path_blocked(self, goal: _Goal, cost: np.ndarray, xy: np.ndarray) -> bool:
        """A cell of the path ahead (past the robot's own footprint) became lethal."""
        return len(self._blocked_points(goal, cost, xy)) > 0

    def _blocked_points(self, goal: _Goal, cost: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """[K, 2] points of the path ahead (past the robot's own footprint, within
        ``blocked_check_m``) whose cells became lethal."""
        if goal.plan is None:
            return np.zeros((0, 2))
        cells = goal.plan.cells[goal.path_index :]
        pts = goal.plan.xy[goal.path_index :]
        ahead = np.linalg.norm(pts - xy, axis=1)
        check = (ahead > self.robot_radius) & (ahead <= self.cfg.blocked_check_m)
        lethal = cost[cells[:, 0], cells[:, 1]] >= self.cfg.lethal_threshold
        return pts[check & lethal]

    def _remember_blocked(
        self, goal: _Goal, points: np.ndarray, xy: np.ndarray, resolution: float
    ) -> bool:
        """Add the blocked path points to the goal's memory; True when any was added.

        Points whose disc would reach the robot's own cell are left out: the memory must not
        wall the robot in (the way back out of a dead end starts right beside it).
        """
        radius = self.cfg.blocked_memory_m
        if radius <= 0:
            return False
        far = np.hypot(*(points - xy).T) > self.robot_radius + radius + resolution
        if not far.any():
            return False
        old = goal.blocked_xy if goal.blocked_xy is not None else np.zeros((0, 2))
        goal.blocked_xy = np.concatenate([old, points[far]])[-_MAX_BLOCKED_POINTS:]
        goal.blocked_mask = None
        return True

    def _with_blocked_memory(self, cost: np.ndarray, goal: _Goal, grid: NavGrid) -> np.ndarray:
        """``cost`` with the goal's remembered blocked places raised to the lethal threshold
        (their cells are stamped once, and again only when the grid grows or moves)."""
        if goal.blocked_xy is None or len(goal.blocked_xy) == 0:
            return cost
        key = (tuple(grid.origin), cost.shape)
        if goal.blocked_mask is None or goal.blocked_key != key:
            stamped = stamp_discs(
                np.zeros(cost.shape, dtype=np.uint8),
                goal.blocked_xy,
                radius=self.cfg.blocked_memory_m,
                origin=grid.origin,
                resolution=grid.resolution,
                value=1,
            )
            goal.blocked_mask, goal.blocked_key = stamped.astype(bool), key
        return np.where(
            goal.blocked_mask, np.maximum(cost, np.uint8(self.cfg.lethal_threshold)), cost
        )

    def _advance(self, path: np.ndarray, index: int, xy: np.ndarray, resolution: float) -> int:
        """Index of the path point nearest the robot, searching only a little ahead so that a
        path that doubles back does not make the robot skip its middle."""
        window = int(math.ceil(3.0 / resolution)) + 2
        seg = path[index : index + window]
        return index + int(np.argmin(np.linalg.norm(seg - xy, axis=1)))

    # ------------------------------------------------------------------ outputs

    def _limit(self, v: float, w: float, velocity: tuple[float, float]) -> tuple[float, float]:
        """Clip a command to what the robot can reach within one control period."""
        dt = self.cfg.control_dt_s
        dv, dw = self.limits.max_accel_mps2 * dt, self.limits.max_yaw_accel_rps2 * dt
        v = float(np.clip(v, velocity[0] - dv, velocity[0] + dv))
        w = float(np.clip(w, velocity[1] - dw, velocity[1] + dw))
        vmax, wmax = self.local.v_max, self.limits.max_yaw_rate_rps
        return float(np.clip(v, -vmax, vmax)), float(np.clip(w, -wmax, wmax))

    def _brake(self, velocity: tuple[float, float]) -> tuple[float, float]:
        return self._limit(0.0, 0.0, velocity)

    def _finish(self, outcome: Outcome, now: float | None, message: str) -> GoalResult:
        goal = self._goal
        assert goal is not None
        t_end = now if now is not None else self._now
        t0 = goal.t_start if goal.t_start is not None else t_end
        elapsed = 0.0 if t_end is None or t0 is None else max(0.0, t_end - t0)
        result = GoalResult(
            goal_id=goal.goal_id,
            goal=(goal.x, goal.y, goal.yaw),
            outcome=outcome,
            time_s=elapsed,
            distance_m=goal.distance,
            recoveries=goal.recoveries,
            message=message,
            start_xy=None
            if goal.start_xy is None
            else (float(goal.start_xy[0]), float(goal.start_xy[1])),
            t_start=t0,
        )
        self._pending.append(result)
        self._goal = None
        self._state = NavState.DONE if outcome != Outcome.PREEMPTED else self._state
        return result

    def _emit(
        self, v: float, w: float, *, mode: str, path: np.ndarray | None = None
    ) -> tuple[float, float, NavStatus]:
        results, self._pending = tuple(self._pending), []
        state = (
            self._state
            if self._goal is not None
            else (NavState.DONE if results or self._state == NavState.DONE else NavState.IDLE)
        )
        goal_id = self._goal.goal_id if self._goal is not None else None
        return v, w, NavStatus(state, goal_id, results, mode, path)
