"""Goal-driven behaviours on the navigation stack (costmap, A*, DWA, recovery).

``NavDriver`` turns the agent's perception into what the ``Navigator`` needs (its SLAM pose,
its own map, the latest scan's obstacle points, the teammates its radio heard from lately) and
keeps the goal outcomes; behaviours on top of it decide the goals: ``Waypoints`` follows the
seed's waypoint lists.
"""

from __future__ import annotations

import math
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from robot_agent.behaviours.base import Behaviour, BehaviourContext, Observation
from robot_agent.behaviours.team import Teammates
from robot_agent.mapping import PointClass
from robot_agent.nav import Navigator, drop_lone_flags
from robot_agent.nav.costmap import near_occupied
from robot_agent.nav.navigator import GoalResult, NavGrid, NavStatus, Outcome
from robot_agent.nav.obstacle_memory import ObstacleMemory
from robot_agent.nav.social import TeamState, extrapolate
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.config.nav import NavConfig, RobotLimits

if TYPE_CHECKING:
    from robot_agent.perception import MappedScan

# Scan endpoints whose beam proves nothing about the space before them
_NO_RAY = (PointClass.IGNORED, PointClass.NO_RETURN)


class NavDriver:
    """Feeds a Navigator from an Observation; rebuilds its grid at most every ``grid_period_s``
    (``nav.grid_period_s`` unless given), or when told to (``take_newest_grid``).

    Teammates are obstacles for the local planner (the seed's DWA "also avoids teammates"):
    their positions from the radio beacons, only those heard within ``nav.teammate_timeout_s``;
    with the radio down the robots still see each other in the lidar. Each beacon position
    is carried forward with the teammate's velocity (the difference of its last two beacons),
    and ``robot`` (this robot's name) gives the right of way of the rules of the road: a
    teammate whose name sorts first has it. Without a name nobody yields.
    """

    near_band_m = 1.2  # the lowest ring's blind radius, plus a margin

    def __init__(
        self,
        cfg: NavConfig,
        model: RobotModelConfig,
        *,
        grid_period_s: float | None = None,
        team: Teammates | None = None,
        robot: str | None = None,
    ):
        self.model = model
        self.robot = robot
        self._beacons: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}  # stamp, xy, vel
        self.cfg = cfg
        self.navigator = Navigator(cfg, RobotLimits.from_model(model))
        self.team = team
        self.grid_period_s = cfg.grid_period_s if grid_period_s is None else grid_period_s
        self._grid: NavGrid | None = None
        self._grid_time = -np.inf
        self._grid_version = -1
        self.results: list[GoalResult] = []
        self.status: NavStatus | None = None
        self.memory: ObstacleMemory | None = None
        if cfg.obstacle_memory_s > 0:
            self.memory = ObstacleMemory(
                max_age_s=cfg.obstacle_memory_s,
                voxel_m=cfg.obstacle_memory_voxel_m,
                blind_m=cfg.obstacle_memory_blind_m,
                keep_radius_m=self.navigator.local.window_radius,
                body_half_length_m=0.5 * model.length_m,
                body_half_width_m=0.5 * model.width_m,
            )
        self._memory_scan: object | None = None  # the mapped scan the memory last took
        self._unmapped_slow = False  # the navigator's slow-down for an unmapped body (printed)
        self._scan = np.empty((0, 2))  # the obstacle points of the last step

    def take_newest_grid(self) -> None:
        """Take the map's newest grid at the next step, however recent the current one."""
        self._grid_time = -np.inf

    def _nav_grid(self, obs: Observation) -> NavGrid | None:
        per = obs.perception
        if per is None or per.grid is None:
            return None
        stale = obs.now - self._grid_time >= self.grid_period_s
        if self._grid is None or (stale and per.map_version != self._grid_version):
            g = per.grid
            self._grid_version = per.map_version
            self._grid_time = obs.now
            state = g.state()
            self._grid = NavGrid(
                state,
                drop_lone_flags(state, g.traversable()),  # single bad cells shut doorways
                g.origin,
                g.resolution,
                version=self._grid_version,
            )
        return self._grid

    def scan_xy(self, obs: Observation) -> np.ndarray:
        """Obstacle points of the latest scan in the local planner's window, in the map frame.

        The mapper's own classification against the local ground, read back from the scan it
        just integrated (``Perception.mapped``) rather than computed a second time: on hills a
        fixed height band of the robot's frame takes the ground rising ahead for a wall (a
        slope bending from 0 to 20 degrees over 2.5 m is 0.17 m above the robot's plane 1.5 m
        ahead), and a pitching robot reads its far floor as obstacles. Inside ``near_band_m``
        the band is kept as well: there the lowest ring has not reached the floor yet, so a
        face has no ground in front of it and some of its points pass the classifier as
        ground; on the ground that close the robot's plane is the floor's.
        """
        per = obs.perception
        mapped = per.mapped if obs.scan is not None and per is not None else None
        if mapped is None:  # no scan yet, or the latest one was not mapped
            return np.empty((0, 2))
        base = mapped.points_base
        r = np.hypot(base[:, 0], base[:, 1])
        near = r < self.navigator.local.window_radius
        base, r = base[near], r[near]
        obstacle = mapped.classes[near] == PointClass.OBSTACLE
        ground_z = -self.model.spawn_z_m
        in_band = (base[:, 2] > ground_z + self.model.max_step_m + 0.05) & (
            base[:, 2] < ground_z + self.model.height_m + 0.2
        )
        keep = obstacle | (in_band & (r < self.near_band_m))
        idx = np.nonzero(near)[0][keep]
        current = mapped.points_map[idx, :2]
        if self.memory is None:
            return current
        mark = np.zeros(len(mapped.points_map), dtype=bool)
        mark[idx] = True
        return np.vstack([current, self._remembered_xy(obs, mapped, mark)])

    def _remembered_xy(self, obs: Observation, mapped: MappedScan, mark: np.ndarray) -> np.ndarray:
        """The obstacle memory's points in the map frame, after it took in ``mapped`` (once per
        scan): ``mark`` says which of its points are obstacles in the local window."""
        per = obs.perception
        map_from_odom = self._map_from_odom(obs)
        if self.memory is None or per is None or map_from_odom is None:
            return np.empty((0, 2))
        if mapped is not self._memory_scan:
            self._memory_scan = mapped
            pose = per.pose
            self.memory.update(
                obs.now,
                map_from_odom=map_from_odom,
                robot_pose=(pose[0, 3], pose[1, 3], float(np.arctan2(pose[1, 0], pose[0, 0]))),
                sensor=mapped.sensor_map,
                points=mapped.points_map,
                mark=mark,
                rays=_rays(mapped.classes),
            )
        return self.memory.obstacle_xy(
            map_from_odom,
            mapped.sensor_map,
            margin_m=self.cfg.obstacle_memory_margin_m,
            step_m=self.cfg.local_resolution_m,
            static=None if self._grid is None else partial(_mapped_occupied, self._grid),
        )

    @staticmethod
    def _map_from_odom(obs: Observation) -> np.ndarray | None:
        """4x4 map-from-odom transform at the latest SLAM pose (None before the first)."""
        per = obs.perception
        if per is None or per.last_result is None:
            return None
        odom = per.odom.pose_at(per.last_result.time)
        if odom is None:
            return None
        return per.pose @ np.linalg.inv(odom)

    def teammates_xy(self, now: float) -> np.ndarray:
        """[K, 2] positions of the teammates heard from within the timeout (world frame)."""
        return self.team_state(now).xy

    def team_state(self, now: float) -> TeamState:
        """The teammates heard from within the timeout: position carried forward to ``now``,
        heading, velocity and right of way."""
        if self.team is None:
            return TeamState.empty()
        names, xy, yaw, vel, age = [], [], [], [], []
        for name, mate in sorted(self.team.teammates().items()):
            # Velocity from the last two beacons (a new stamp: a new beacon)
            here = np.asarray(mate.pose[:2], dtype=float)
            last = self._beacons.get(name)
            if last is None or mate.stamp != last[0]:
                v = np.zeros(2)
                if last is not None and 0.0 < mate.stamp - last[0] <= 3.0:
                    v = (here - last[1]) / (mate.stamp - last[0])
                self._beacons[name] = (mate.stamp, here, v)
            if now - mate.stamp > self.cfg.teammate_timeout_s:
                continue
            names.append(name)
            xy.append(here)
            yaw.append(float(mate.pose[2]) if len(mate.pose) > 2 else math.nan)
            vel.append(self._beacons[name][2])
            age.append(now - mate.stamp)
        if not names:
            return TeamState.empty()
        vel_a = np.asarray(vel, dtype=float)
        return TeamState(
            xy=extrapolate(
                np.asarray(xy), vel_a, np.asarray(age), horizon_s=self.cfg.teammate_extrapolate_s
            ),
            yaw=np.asarray(yaw, dtype=float),
            velocity=vel_a,
            right_of_way=np.array([self.robot is not None and n < self.robot for n in names]),
        )

    def step(self, obs: Observation) -> tuple[float, float]:
        per = obs.perception
        grid = self._nav_grid(obs)
        if per is None or grid is None:
            return 0.0, 0.0
        pose = per.pose
        xyyaw = (pose[0, 3], pose[1, 3], float(np.arctan2(pose[1, 0], pose[0, 0])))
        vel = (obs.odom.v, obs.odom.w) if obs.odom is not None else (0.0, 0.0)
        self._scan = self.scan_xy(obs)
        v, w, status = self.navigator.step(
            obs.now, xyyaw, vel, grid, self._scan, self.team_state(obs.now)
        )
        if self.status is None or (status.state, status.mode) != (
            self.status.state,
            self.status.mode,
        ):
            print(
                f"t={obs.now:.1f} nav {status.state} {status.mode} at "
                f"({xyyaw[0]:.2f}, {xyyaw[1]:.2f})",
                flush=True,
            )
        slow = self.navigator.unmapped_slow
        if slow != self._unmapped_slow:
            what = "off"
            if slow:
                idx = self.navigator.unmapped_idx
                near = np.hypot(*(self._scan[idx] - np.asarray(xyyaw[:2])).T).min()
                what = f"on ({len(idx)} points, nearest {near:.2f} m)"
            print(f"t={obs.now:.1f} nav slow for an unmapped body {what}", flush=True)
            self._unmapped_slow = slow
        self.status = status
        self.results.extend(status.results)
        return v, w


def _rays(classes: np.ndarray) -> np.ndarray:
    """[N] bool: the scan points whose beam went through free space up to them (not one of
    ``_NO_RAY``)."""
    out = classes != _NO_RAY[0]
    for c in _NO_RAY[1:]:
        out &= classes != c
    return out


def _mapped_occupied(grid: NavGrid, xy: np.ndarray) -> np.ndarray:
    """[N] bool: the map has an occupied cell at or next to each point (fixed structure)."""
    return near_occupied(grid.state, xy, origin=grid.origin, resolution=grid.resolution)


class Waypoints(Behaviour):
    """Visit a list of (x, y, yaw, hold_s) in order; an unreachable one is reported and skipped.

    ``report()`` (the agent's status detail ``route``) carries each goal's outcome, time,
    driven and straight-line distance and sim-time span, and the planners' mean milliseconds:
    what ``usar-swarm eval nav`` scores.
    """

    def __init__(
        self,
        *,
        nav_cfg: NavConfig,
        model: RobotModelConfig,
        waypoints: list[tuple[float, float, float, float]],
        team: Teammates | None = None,
        robot: str | None = None,
    ) -> None:
        self.driver = NavDriver(nav_cfg, model, team=team, robot=robot)
        self.queue = list(waypoints)
        self.index = -1
        self.outcomes: list[Outcome] = []
        self.messages: list[str] = []
        self.legs: list[dict[str, Any]] = []

    @classmethod
    def from_context(cls, ctx: BehaviourContext) -> Waypoints:
        """This robot's list of ``agent.waypoints`` (none: it holds still and reports done)."""
        agent = ctx.config.agent
        return cls(
            nav_cfg=agent.nav,
            model=ctx.model,
            waypoints=agent.waypoints.get(ctx.robot, []),
            team=ctx.team,
            robot=ctx.robot,
        )

    @property
    def done(self) -> bool:
        return self.index >= len(self.queue)

    def step(self, obs: Observation) -> tuple[float, float]:
        nav = self.driver.navigator
        for result in self.driver.results:
            self.outcomes.append(result.outcome)
            self.legs.append(_leg(result, obs.now))
            self.messages.append(f"{result.goal[:2]}: {result.outcome} {result.message}")
            print(
                f"t={obs.now:.1f} goal {result.goal[:2]} {result.outcome} in "
                f"{result.time_s:.1f} s, {result.distance_m:.1f} m {result.message}",
                flush=True,
            )
        self.driver.results.clear()
        if not nav.active and not self.done:
            self.index += 1
            if not self.done:
                x, y, yaw, hold = self.queue[self.index]
                heading = None if math.isnan(yaw) else yaw  # nan: arrive with any heading
                nav.set_goal(x, y, heading, hold_s=hold, now=obs.now)
        if self.done:
            return 0.0, 0.0
        return self.driver.step(obs)

    def status_detail(self) -> dict[str, Any]:
        return {"route": self.report()}

    def report(self) -> dict[str, Any]:
        return {
            "waypoints": len(self.queue),
            "visited": max(0, min(self.index, len(self.queue))),
            "outcomes": self.outcomes,
            "legs": self.legs,
            "nav_ms": self.driver.navigator.times.as_dict(),
        }


def _leg(result: GoalResult, now: float) -> dict[str, Any]:
    """One goal's result as plain JSON values."""
    start = result.start_xy
    return {
        "goal": [round(result.goal[0], 3), round(result.goal[1], 3)],
        "start": None if start is None else [round(start[0], 3), round(start[1], 3)],
        "outcome": Outcome(result.outcome).value,
        "time_s": round(result.time_s, 2),
        "distance_m": round(result.distance_m, 3),
        "straight_m": round(result.straight_m, 3),
        "t_start": None if result.t_start is None else round(result.t_start, 2),
        "t_end": round(now if result.t_start is None else result.t_start + result.time_s, 2),
        "recoveries": result.recoveries,
        "message": result.message,
    }
