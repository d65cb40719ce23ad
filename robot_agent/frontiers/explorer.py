"""Decentralized frontier explorer: picks this robot's next goal from the team map.

What it does differently from explore_lite, whose failure modes the seed inherited:

- **No early quit.** A failed goal is blacklisted only for a while (with back-off), and when
  nothing but blacklisted frontiers remain they are tried again before exploration is declared
  done. Only a goal that failed ``max_attempts`` times (or was reached ``max_visits`` times
  without its frontier going away) is abandoned for good; ``done`` is true
  only when no reachable, non-abandoned frontier remains, and ``reason`` says which case it is.
- **No flicker.** The current goal is kept while its frontier still exists, unless another is
  better by a margin; the goal point itself only moves when its cluster's point moved far.
- **Shared frontiers.** Goals near teammates' announced goals and positions are penalised, so
  robots that hear each other spread out.
- **A frontier reached but still there** (an unknown pocket the sensor cannot see into) counts
  as a failure, so the robot does not return to it forever.
- **A goal given up for a better one without progress** (its path no shorter by
  ``switch_min_progress_m`` than when it was chosen) is avoided for a while like a failed one,
  though never abandoned for good for it: otherwise two frontiers whose utilities cross as the
  robot turns between them are chosen in turn, and the robot circles in its room.

The explorer is pure: maps and poses in, a ``Goal`` out; driving there is the navigator's job,
which reports back through ``report_outcome``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from robot_agent.frontiers.costfield import cost_to_go, passable_mask
from robot_agent.frontiers.detect import FrontierSet, find_frontiers, search_margin
from robot_agent.frontiers.window import Window
from robot_agent.mapping.grid import FREE, in_bounds, world_to_cell
from usar_swarm.base.config.explore import ExploreConfig

Outcome = Literal["reached", "unreachable", "aborted", "preempted"]
PathCost = Callable[[tuple[float, float]], "float | None"]
CostToGo = np.ndarray | PathCost | None


@dataclass(frozen=True)
class Goal:
    """An exploration goal: drive to ``xy`` to look at the frontier at ``frontier_xy``."""

    id: int
    xy: tuple[float, float]
    frontier_xy: tuple[float, float]
    utility: float
    gain_m2: float
    cost_m: float
    size_cells: int
    issued_at: float


@dataclass
class _Failure:
    xy: np.ndarray
    until: float
    attempts: int = 0
    visits: int = 0
    switches: int = 0  # given up for a better goal without progress (never abandons)


class FrontierExplorer:
    """Frontier goal selection for one robot; call ``select`` every planning tick."""

    def __init__(self, cfg: ExploreConfig | None = None) -> None:
        self.cfg = cfg or ExploreConfig()
        self.reset()

    def reset(self) -> None:
        """Forget goals, failures and the done state (a new episode)."""
        self.goal: Goal | None = None
        self.done = False
        self.reason = "not started"
        self.frontiers: FrontierSet | None = None
        self.utility: np.ndarray = np.zeros(0)
        self._failures: list[_Failure] = []
        self._reached: Goal | None = None
        self._start_cost = np.inf  # path cost to the current goal when it was chosen
        self._next_id = 0
        self._now = 0.0

    def select(
        self,
        now: float,
        pose: Sequence[float] | np.ndarray,
        team_map: np.ndarray,
        traversable: np.ndarray | None = None,
        cost_to_go_m: CostToGo = None,
        teammate_goals: Sequence[Sequence[float]] | np.ndarray = (),
        teammate_poses: Sequence[Sequence[float]] | np.ndarray = (),
        *,
        origin: tuple[float, float],
        resolution: float,
    ) -> Goal | None:
        """This robot's goal for now, or None (then ``done`` and ``reason`` say why).

        ``cost_to_go_m`` is a field of path lengths in metres from the robot (inf where
        unreachable), a callable giving one goal's path cost (None when unreachable), or None
        to let the explorer run its own Dijkstra over the free space eroded by the robot radius.
        Poses are world (x, y[, yaw]); extra entries are ignored. Teammate goals are (x, y) or
        (x, y, dist), ``dist`` being how far the teammate is from it: then only a teammate
        nearer to a frontier than this robot keeps it from this robot (see
        ``_proximity_penalty``).
        """
        cfg = self.cfg
        self._now = now
        xy = np.asarray(pose, dtype=np.float64)[:2]
        # The search runs on the known part of the map (see frontiers.window)
        window = Window.around_known(team_map, search_margin(cfg.gain_radius_m, resolution))
        known = window.crop(team_map)
        trav = None if traversable is None else window.crop(traversable)
        if not (known == FREE).any():
            return self._finish(None, done=False, reason="map has no free cells yet")

        # Cost-to-go field from the robot
        field = window.crop(cost_to_go_m) if isinstance(cost_to_go_m, np.ndarray) else None
        if field is None:
            passable = passable_mask(
                known, trav, resolution=resolution, robot_radius_m=cfg.robot_radius_m
            )
            row, col = (int(v) for v in world_to_cell(xy, origin=origin, resolution=resolution))
            if not in_bounds(np.array((row, col)), team_map.shape):
                return self._finish(None, done=False, reason="robot is outside its map")
            field = cost_to_go(
                passable,
                (row - window.r0, col - window.c0),
                resolution=resolution,
                snap_radius_m=cfg.start_snap_m,
            )

        # Frontier clusters, goal points, gains
        fs = find_frontiers(
            known,
            trav,
            field,
            max_extent_m=cfg.max_cluster_extent_m,
            min_cells=cfg.min_cluster_cells,
            approach_m=cfg.approach_m,
            gain_radius_m=cfg.gain_radius_m,
            origin=origin,
            resolution=resolution,
            window=window,
        )
        cost = fs.cost_m.copy()
        if callable(cost_to_go_m):
            for k in np.flatnonzero(np.isfinite(cost)):
                c = cost_to_go_m((float(fs.goal_xy[k, 0]), float(fs.goal_xy[k, 1])))
                cost[k] = np.inf if c is None else float(c)
        self.frontiers = fs

        # Failures noticed now: a goal reached whose frontier is still there
        if self._reached is not None:
            if self._still_frontier(fs, self._reached) is not None:
                self._record_failure(self._reached, visit=True)
            self._reached = None

        # Utility with the teammate penalties
        utility = cfg.gain_weight * fs.gain_m2 - cfg.cost_weight * cost
        utility -= _proximity_penalty(
            fs.goal_xy, teammate_goals, cfg.teammate_goal_radius_m, cfg.teammate_goal_weight,
            claimant_xy=xy,
        )  # fmt: skip
        utility -= _proximity_penalty(
            fs.goal_xy, teammate_poses, cfg.teammate_pose_radius_m, cfg.teammate_pose_weight
        )
        self.utility = utility

        # Eligible clusters: fresh ones first, blacklisted ones as the last resort
        reachable = np.isfinite(cost)
        blacklisted, abandoned = self.blacklist_masks(fs.goal_xy, now)
        fresh = reachable & ~blacklisted & ~abandoned
        retry = reachable & blacklisted & ~abandoned
        if fresh.any():
            eligible, reason = fresh, "exploring"
        elif retry.any():
            eligible, reason = retry, "retrying blacklisted frontiers: nothing else remains"
        else:
            return self._finish(None, done=True, reason=self._done_reason(fs, reachable, abandoned))

        # Hysteresis: keep the current goal unless clearly beaten or explored
        best = int(np.argmax(np.where(eligible, utility, -np.inf)))
        current = self._still_frontier(fs, self.goal) if self.goal is not None else None
        if current is not None and eligible[current]:
            cur_u = float(utility[current])
            margin = max(cfg.switch_margin, cfg.switch_ratio * abs(cur_u))
            if best == current or utility[best] <= cur_u + margin:
                return self._finish(self._refresh(fs, current, cur_u, cost), False, reason)
            self._note_switch(float(cost[current]))
        return self._finish(self._new_goal(fs, best, float(utility[best]), cost), False, reason)

    def report_outcome(self, goal: Goal, outcome: str, *, now: float | None = None) -> None:
        """Tell the explorer how a goal ended. ``unreachable`` and ``aborted`` blacklist it (for
        ``blacklist_s``, longer on each repeat); ``reached`` blacklists it only if its frontier is
        still there at the next ``select``; ``preempted`` just drops it."""
        if now is not None:
            self._now = now
        if self.goal is not None and self.goal.id == goal.id:
            self.goal = None
        if outcome in ("unreachable", "aborted"):
            self._record_failure(goal)
        elif outcome == "reached":
            self._reached = goal
        elif outcome != "preempted":
            raise ValueError(f"unknown outcome {outcome!r}")

    # ------------------------------------------------------------------ internals

    def _finish(self, goal: Goal | None, done: bool, reason: str) -> Goal | None:
        self.goal, self.done, self.reason = goal, done, reason
        return goal

    def _still_frontier(self, fs: FrontierSet, goal: Goal) -> int | None:
        """Index of the cluster holding a frontier cell near the goal's frontier point."""
        if len(fs.cell_rc) == 0:
            return None
        d2 = ((fs.cell_xy - np.asarray(goal.frontier_xy)) ** 2).sum(axis=1)
        k = int(np.argmin(d2))
        if d2[k] > self.cfg.goal_match_m**2:
            return None
        return int(fs.cell_label[k])

    def _refresh(self, fs: FrontierSet, k: int, utility: float, cost: np.ndarray) -> Goal:
        """The current goal, re-scored; its point follows the cluster only when it moved far."""
        assert self.goal is not None
        new_xy = (float(fs.goal_xy[k, 0]), float(fs.goal_xy[k, 1]))
        moved = np.hypot(new_xy[0] - self.goal.xy[0], new_xy[1] - self.goal.xy[1])
        keep_point = moved <= self.cfg.goal_update_m
        return replace(
            self.goal,
            xy=self.goal.xy if keep_point else new_xy,
            frontier_xy=(float(fs.frontier_xy[k, 0]), float(fs.frontier_xy[k, 1])),
            utility=utility,
            gain_m2=float(fs.gain_m2[k]),
            cost_m=float(cost[k]),
            size_cells=int(fs.size[k]),
        )

    def _note_switch(self, cost_now: float) -> None:
        """The current goal is being given up for a better one: a failure of a kind when the
        robot got no nearer to it than ``switch_min_progress_m`` since it was chosen."""
        assert self.goal is not None
        need = self.cfg.switch_min_progress_m
        if need > 0 and self._start_cost - cost_now < need:
            self._record_failure(self.goal, switch=True)

    def _new_goal(self, fs: FrontierSet, k: int, utility: float, cost: np.ndarray) -> Goal:
        self._next_id += 1
        self._start_cost = float(cost[k])
        return Goal(
            id=self._next_id,
            xy=(float(fs.goal_xy[k, 0]), float(fs.goal_xy[k, 1])),
            frontier_xy=(float(fs.frontier_xy[k, 0]), float(fs.frontier_xy[k, 1])),
            utility=utility,
            gain_m2=float(fs.gain_m2[k]),
            cost_m=float(cost[k]),
            size_cells=int(fs.size[k]),
            issued_at=self._now,
        )

    def _record_failure(self, goal: Goal, *, visit: bool = False, switch: bool = False) -> None:
        """One more failure (or fruitless visit, or switch away without progress) at the goal's
        place; repeats back off."""
        cfg = self.cfg
        xy = np.asarray(goal.xy, dtype=np.float64)
        near = [f for f in self._failures if np.hypot(*(f.xy - xy)) <= cfg.blacklist_radius_m]
        if near:
            f = near[0]
        else:
            f = _Failure(xy=xy, until=self._now)
            self._failures.append(f)
        f.visits += visit
        f.switches += switch
        f.attempts += not (visit or switch)
        repeats = f.visits + f.attempts + f.switches - 1
        f.until = self._now + cfg.blacklist_s * cfg.blacklist_backoff**repeats

    def blacklist_masks(self, goal_xy: np.ndarray, now: float) -> tuple[np.ndarray, np.ndarray]:
        """(blacklisted now, abandoned for good) per cluster goal: the explorer's memory of
        failed goals, which any goal ranking (the policy behaviour's candidates too) must honour."""
        k = len(goal_xy)
        if not self._failures or k == 0:
            return np.zeros(k, bool), np.zeros(k, bool)
        fxy = np.stack([f.xy for f in self._failures])
        until = np.array([f.until for f in self._failures])
        attempts = np.array([f.attempts for f in self._failures])
        visits = np.array([f.visits for f in self._failures])
        near = np.hypot(*(goal_xy[:, None, :] - fxy[None]).transpose(2, 0, 1))
        near = near <= self.cfg.blacklist_radius_m
        big = np.iinfo(np.int64).max
        gone = (attempts >= (self.cfg.max_attempts or big)) | (
            visits >= (self.cfg.max_visits or big)
        )
        abandoned = (near & gone[None]).any(axis=1)
        blacklisted = (near & (until > now)[None]).any(axis=1)
        return blacklisted, abandoned

    @staticmethod
    def _done_reason(fs: FrontierSet, reachable: np.ndarray, abandoned: np.ndarray) -> str:
        if len(fs) == 0:
            return "no frontier left"
        if not reachable.any():
            return f"no reachable frontier ({len(fs)} unreachable)"
        return f"only abandoned frontiers remain ({int((reachable & abandoned).sum())})"


def _proximity_penalty(
    goal_xy: np.ndarray,
    others: Sequence[Sequence[float]] | np.ndarray,
    radius: float,
    weight: float,
    *,
    claimant_xy: np.ndarray | None = None,
) -> np.ndarray:
    """Sum over ``others`` of weight x (1 - d / radius), for those within radius of each goal.

    With ``claimant_xy`` (this robot), an entry (x, y, dist) of ``others`` whose teammate is
    ``dist`` from its goal penalizes a candidate only if the teammate is the nearer of the two
    (in straight line): the nearer robot keeps a contested frontier and the other moves on.
    Without that rule two robots near each other that want the same frontier both yield,
    each to where the other was going, at every plan, and turn back and forth on the spot.
    """
    pts = np.asarray(others, dtype=np.float64)
    if pts.size == 0 or radius <= 0 or weight == 0 or len(goal_xy) == 0:
        return np.zeros(len(goal_xy))
    pts = pts.reshape(len(pts), -1)
    d = np.hypot(*(goal_xy[:, None, :] - pts[None, :, :2]).transpose(2, 0, 1))
    near = np.clip(1.0 - d / radius, 0.0, None)
    if claimant_xy is not None and pts.shape[1] >= 3:
        own = np.hypot(*(goal_xy - np.asarray(claimant_xy)[:2]).T)
        near = np.where(pts[None, :, 2] < own[:, None], near, 0.0)
    return weight * near.sum(axis=1)
