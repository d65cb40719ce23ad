"""The default behaviour: decentralized frontier exploration on the robot's team map.

Each robot runs its own :class:`~robot_agent.frontiers.FrontierExplorer` on what it knows: its
own grid, filled in with what teammates sent over the radio (the exchange's team map), so a
robot does not drive to frontiers a teammate has already closed. Goals teammates announced in
their beacons, and teammates' positions, are penalized so that robots that hear each other
spread out; when the radio is down each robot simply explores alone. Driving is the
navigation stack's job (:class:`NavDriver`); outcomes go back to the explorer, which
blacklists failures with an expiry and keeps its goal with hysteresis.

The frontier search runs every ``explore.plan_period_s`` of sim time (and right after a goal
ends), not every control tick: a 30x30 m map takes a few tens of milliseconds to search, the
control tick has 100 ms for SLAM, mapping and the local planner too.

When no reachable frontier remains the robot reports ``done`` in its status detail and holds
still, while still looking at the map at the plan rate: should new frontiers appear (a
teammate's map opens a region) it resumes.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from robot_agent.behaviours.base import XY, Behaviour, BehaviourContext, Observation
from robot_agent.behaviours.navigate import NavDriver
from robot_agent.behaviours.team import Teammate, TeamView, teammate_claims
from robot_agent.frontiers import FrontierExplorer, Goal
from robot_agent.mapping.grid import FREE, UNKNOWN
from robot_agent.nav.navigator import Outcome
from usar_swarm.base.config.explore import ExploreConfig
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.config.nav import NavConfig
from usar_swarm.base.metrics.coverage import resample_nearest


def merge_maps(
    own_state: np.ndarray,
    own_traversability: np.ndarray,
    team: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(state, traversable) for the explorer: the robot's own grid where it knows a cell (its
    freshest evidence), the team map elsewhere. Cells only teammates saw count as traversable
    when free: the exchange carries occupancy, not terrain."""
    own_known = own_state != UNKNOWN
    if team is None:
        return own_state, own_traversability == 1
    state = np.where(own_known, own_state, team).astype(np.int8, copy=False)
    trav = np.where(own_known, own_traversability == 1, team == FREE)
    return state, trav


class Explore(Behaviour):
    """Frontier exploration over the navigation stack; ``done`` when nothing is left."""

    searches_frontiers: ClassVar[bool] = True  # its step plans (a subclass may choose goals)

    def __init__(
        self,
        *,
        nav_cfg: NavConfig,
        model: RobotModelConfig,
        explore_cfg: ExploreConfig | None = None,
        team: TeamView | None = None,
        robot: str | None = None,
    ) -> None:
        self.cfg = explore_cfg or ExploreConfig()
        # Teammates are DWA obstacles; the robot's name gives its right of way. With the grid
        # taken at each frontier search, the search's period is the navigator's.
        on_plan = self.cfg.nav_grid_on_plan and self.searches_frontiers
        period = self.cfg.plan_period_s if on_plan else None
        self.driver = NavDriver(nav_cfg, model, grid_period_s=period, team=team, robot=robot)
        self.explorer = FrontierExplorer(self.cfg)
        self.team = team
        self.goal: Goal | None = None  # the explorer goal the navigator is driving to
        self.prev_goal: Goal | None = None
        self._nav_goal: dict[int, Goal] = {}  # navigator goal id -> explorer goal
        self._nav_id: int | None = None
        self._goal_since = 0.0
        self._next_plan = 0.0
        self.outcomes: Counter[str] = Counter()
        self.goals_issued = 0
        self.plans = 0
        self.plan_ms = 0.0
        self.done_at: float | None = None
        self._matched_resolution: float | None = None  # see _match_navigator

    @classmethod
    def from_context(cls, ctx: BehaviourContext) -> Explore:
        agent = ctx.config.agent
        return cls(
            nav_cfg=agent.nav,
            model=ctx.model,
            explore_cfg=agent.explore,
            team=ctx.team,
            robot=ctx.robot,
        )

    # ------------------------------------------------------------------ what others read

    @property
    def done(self) -> bool:
        return self.explorer.done

    def announced_goals(self) -> tuple[XY | None, XY | None]:
        """(current, previous) goal for the beacon (MADE-Net's β)."""
        return (
            None if self.goal is None else self.goal.xy,
            None if self.prev_goal is None else self.prev_goal.xy,
        )

    def status_detail(self) -> dict[str, Any]:
        return {
            "explore": {
                "done": self.done,
                "done_at": None if self.done_at is None else round(self.done_at, 3),
                "reason": self.explorer.reason,
                "goal": None if self.goal is None else [round(v, 3) for v in self.goal.xy],
                "goals_issued": self.goals_issued,
                "outcomes": dict(self.outcomes),
                "frontiers": 0 if self.explorer.frontiers is None else len(self.explorer.frontiers),
                "plans": self.plans,
                "plan_ms": round(self.plan_ms / max(self.plans, 1), 2),
            }
        }

    # ------------------------------------------------------------------ the tick

    def step(self, obs: Observation) -> tuple[float, float]:
        nav = self.driver.navigator
        # Goal outcomes back to the explorer (our own preemptions are not failures)
        for result in self.driver.results:
            goal = self._nav_goal.pop(result.goal_id, None)
            outcome = Outcome(result.outcome).value
            self.outcomes[outcome] += 1
            if goal is None or outcome == "preempted":
                continue
            self.explorer.report_outcome(goal, outcome, now=obs.now)
            print(
                f"t={obs.now:.1f} explore goal {goal.id} ({goal.xy[0]:.2f}, {goal.xy[1]:.2f}) "
                f"{outcome} after {result.time_s:.1f} s, {result.distance_m:.1f} m "
                f"{result.message}",
                flush=True,
            )
            if result.goal_id == self._nav_id:
                self._drop_goal()
            self._next_plan = obs.now  # choose the next goal at once
        self.driver.results.clear()

        # A goal that takes far longer than its path should is given up (and blacklisted)
        if self.goal is not None and nav.active:
            limit = self.cfg.goal_timeout_s + self.cfg.goal_timeout_per_m * self.goal.cost_m
            if obs.now - self._goal_since > limit:
                nav.cancel(now=obs.now)  # its "aborted" result arrives with the next step

        if obs.now + 1e-9 >= self._next_plan:
            self._next_plan = obs.now + self.cfg.plan_period_s
            self._plan(obs)
            if self.cfg.nav_grid_on_plan:  # the map's layers are fresh now: one update for both
                self.driver.take_newest_grid()
        return self.driver.step(obs)

    def _drop_goal(self) -> None:
        if self.goal is not None:
            self.prev_goal = self.goal
        self.goal, self._nav_id = None, None

    def _plan(self, obs: Observation) -> None:
        per = obs.perception
        if per is None or per.grid is None:
            return
        t0 = time.perf_counter()
        grid = per.grid
        self._match_navigator(grid.resolution)
        state, trav = self._merged(grid)
        pose = per.pose
        xy = (float(pose[0, 3]), float(pose[1, 3]))
        mates = self._fresh_teammates(obs.now)
        goal = self.explorer.select(
            obs.now,
            xy,
            state,
            trav,
            teammate_goals=teammate_claims(mates),
            teammate_poses=[m.pose[:2] for m in mates],
            origin=grid.origin,
            resolution=grid.resolution,
        )
        self.plans += 1
        self.plan_ms += (time.perf_counter() - t0) * 1e3
        nav = self.driver.navigator
        if goal is None:
            # Nothing to drive to (done, or no map yet): stop pursuing the old goal; the
            # explorer dropped it itself, so its "aborted" is no failure to blacklist
            if nav.active:
                if self._nav_id is not None:
                    self._nav_goal.pop(self._nav_id, None)
                nav.cancel(now=obs.now)
            self._drop_goal()
            if self.explorer.done and self.done_at is None:
                self.done_at = obs.now
                print(f"t={obs.now:.1f} explore done: {self.explorer.reason}", flush=True)
            return
        self.done_at = None
        same = self.goal is not None and goal.id == self.goal.id
        if same and self.goal is not None and goal.xy == self.goal.xy and nav.active:
            self.goal = goal  # re-scored, same point: let the navigator carry on
            return
        # A new goal, or the kept goal's point moved with its cluster
        if not same:
            if self.goal is not None:
                self.prev_goal = self.goal
            self._goal_since = obs.now
            self.goals_issued += 1
        self.goal = goal
        self._nav_id = nav.set_goal(goal.xy[0], goal.xy[1], None, hold_s=0.0, now=obs.now)
        self._nav_goal[self._nav_id] = goal

    def _match_navigator(self, resolution: float) -> None:
        """The explorer's clearance set to the global planner's lethal radius on a grid of
        ``resolution`` (``explore.match_navigator``), once per resolution."""
        if not self.cfg.match_navigator or resolution == self._matched_resolution:
            return
        radius = self.driver.navigator.lethal_radius(resolution)
        self.explorer.cfg = self.explorer.cfg.model_copy(update={"robot_radius_m": radius})
        self._matched_resolution = resolution

    def _merged(self, grid: Any) -> tuple[np.ndarray, np.ndarray]:
        """Own grid and team map on the own grid's lattice (the team map resampled if needed)."""
        own = grid.state()
        team = self.team.team_map() if self.team is not None else None
        team_state = None
        if team is not None:
            same = (
                team.state.shape == own.shape
                and abs(team.resolution - grid.resolution) < 1e-9
                and np.allclose(team.origin, grid.origin)
            )
            team_state = (
                team.state
                if same
                else resample_nearest(
                    team.state,
                    src_origin=team.origin,
                    src_resolution=team.resolution,
                    dst_shape=own.shape,
                    dst_origin=grid.origin,
                    dst_resolution=grid.resolution,
                    fill=UNKNOWN,
                )
            )
        return merge_maps(own, grid.traversability(), team_state)

    def _fresh_teammates(self, now: float) -> Sequence[Teammate]:
        if self.team is None:
            return []
        mates = self.team.teammates()
        return [m for _, m in sorted(mates.items()) if now - m.stamp <= self.cfg.peer_timeout_s]
