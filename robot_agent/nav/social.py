"""Rules of the road between teammates: keep right, give way, and a goal a teammate stands on.

Each robot applies the same rules to what its radio tells it (teammates' beacon poses, carried
forward with their velocity) without any negotiation, which is what makes them decentralised:

* **Keep right.** A teammate ahead that faces us gets a costly band on the side where we would
  pass it on our left, so the global path passes it on our right. The oncoming robot does the
  same from its side, so the two swerve apart instead of mirroring each other into a
  face-to-face stop (the failure of two identical reactive planners).
* **Give way.** Should two robots still stall face to face, the one without right of way (a
  fixed priority: the robot name, lowest first) backs off or steps aside to its right until the
  other is ``give_way_clear_m`` away, waits a moment, and replans. The other robot keeps going.
* **Occupied goal.** A goal a teammate stands on cannot be reached by driving better: the robot
  waits near it without recoveries, and ends the goal ``unreachable`` if the teammate stays.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from robot_agent.nav.costmap import stamp_discs
from usar_swarm.base.config.nav import NavConfig
from usar_swarm.base.geometry import wrap_angle

if TYPE_CHECKING:
    from robot_agent.nav.dwa import DWAPlanner, LocalField


class TeamState(NamedTuple):
    """What the navigator knows of its teammates this tick (world frame)."""

    xy: np.ndarray  # [K, 2] position now (extrapolated from the last beacon)
    yaw: np.ndarray  # [K] heading (nan: unknown)
    velocity: np.ndarray  # [K, 2] m/s (zero: unknown or parked)
    right_of_way: np.ndarray  # [K] bool: the teammate has priority over this robot

    @classmethod
    def empty(cls) -> TeamState:
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool))

    @classmethod
    def from_positions(cls, xy: np.ndarray | list | None) -> TeamState:
        """Positions only: no heading, no velocity, nobody with right of way."""
        if xy is None:
            return cls.empty()
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        k = len(xy)
        return cls(xy, np.full(k, np.nan), np.zeros((k, 2)), np.zeros(k, bool))


def as_team_state(team: TeamState | np.ndarray | list | None) -> TeamState:
    return team if isinstance(team, TeamState) else TeamState.from_positions(team)


def extrapolate(
    xy: np.ndarray, velocity: np.ndarray, age_s: np.ndarray, *, horizon_s: float
) -> np.ndarray:
    """Beacon positions carried forward by their velocity over their age (at most horizon_s)."""
    age = np.clip(np.asarray(age_s, dtype=float), 0.0, horizon_s)
    return np.asarray(xy, float) + np.asarray(velocity, float) * age[:, None]


def oncoming(pose: np.ndarray, team: TeamState, *, range_m: float, facing_rad: float) -> np.ndarray:
    """[K] bool: teammates within ``range_m``, in our front half-plane cone and facing us.

    A teammate of unknown heading counts as oncoming when it is ahead: keeping right of a
    parked robot costs a little path, passing a moving one on the wrong side costs a stop.
    """
    if len(team.xy) == 0:
        return np.zeros(0, bool)
    rel = team.xy - pose[:2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    ahead = np.abs(wrap_angle(bearing - pose[2])) <= facing_rad
    facing = np.abs(wrap_angle(team.yaw - (bearing + math.pi))) <= facing_rad
    facing = np.where(np.isnan(team.yaw), True, facing)
    return (dist <= range_m) & ahead & facing


def keep_right_cost(
    cost: np.ndarray,
    pose: np.ndarray,
    mates_xy: np.ndarray,
    *,
    radius: float,
    band_m: float,
    value: int,
    origin: tuple[float, float],
    resolution: float,
) -> np.ndarray:
    """``cost`` with a band of ``value`` from each teammate out to our left of it.

    Seen from the robot, the band runs from the teammate perpendicular to the line of sight,
    on the left: passing there costs far more than the same detour on the right.
    """
    if len(mates_xy) == 0:
        return cost
    centres = []
    steps = np.arange(radius, band_m + radius + 1e-9, 0.5 * radius)
    for m in np.asarray(mates_xy, float).reshape(-1, 2):
        los = m - pose[:2]
        left = np.array([-los[1], los[0]]) / max(float(np.hypot(*los)), 1e-9)
        centres.append(m + steps[:, None] * left)
    return stamp_discs(
        cost,
        np.concatenate(centres),
        radius=radius,
        origin=origin,
        resolution=resolution,
        value=value,
    )


def blocking_mate(xy: np.ndarray, team: TeamState, *, radius_m: float) -> int | None:
    """Index of the nearest teammate with right of way within ``radius_m``, or None."""
    if len(team.xy) == 0 or not team.right_of_way.any():
        return None
    d = np.where(team.right_of_way, np.hypot(*(team.xy - xy[:2]).T), np.inf)
    k = int(np.argmin(d))
    return k if d[k] <= radius_m else None


def goal_occupied(target: np.ndarray, team: TeamState, *, radius: float) -> bool:
    """Whether a teammate stands within ``radius`` of the goal."""
    if len(team.xy) == 0:
        return False
    return bool((np.hypot(*(team.xy - target[:2]).T) <= radius).any())


class GiveWay:
    """Back off or step aside from a teammate with right of way, then wait, then hand back.

    The motion is a small DWA of its own: forward and reverse arcs at ``give_way_speed_mps``,
    each held to the local planner's safety rule, scored by how far the arc ends from the
    teammate plus a bonus for ending to the right (the same side as keep right), so the way
    it leaves is the way the teammate will not take.
    """

    name = "give_way"

    def __init__(self, cfg: NavConfig) -> None:
        self.cfg = cfg
        self._t0 = 0.0
        self._wait_from: float | None = None
        self._mate = np.zeros(2)

    def start(self, now: float, mate_xy: np.ndarray) -> None:
        self._t0, self._wait_from, self._mate = now, None, np.asarray(mate_xy, float).copy()

    def step(
        self, now: float, pose: np.ndarray, team: TeamState, local: DWAPlanner, field: LocalField
    ) -> tuple[float, float] | None:
        """(v, w) to command, or None when done. ``local`` is the DWA planner, ``field`` its
        obstacle field this tick."""
        cfg = self.cfg
        k = blocking_mate(pose[:2], team, radius_m=cfg.give_way_clear_m + 1.0)
        if k is not None:
            self._mate = team.xy[k].copy()
        dist = float(np.hypot(*(self._mate - pose[:2])))

        # Moving off: until clear of the teammate, out of time, or nothing safe
        if self._wait_from is None:
            if dist >= cfg.give_way_clear_m or now - self._t0 >= cfg.give_way_timeout_s:
                self._wait_from = now
            else:
                cmd = self._move_off(pose, local, field)
                if cmd is not None:
                    return cmd
                self._wait_from = now

        # Waiting: let the teammate through
        if now - self._wait_from < cfg.give_way_wait_s:
            return 0.0, 0.0
        return None

    def _move_off(self, pose: np.ndarray, local, field) -> tuple[float, float] | None:  # noqa: ANN001
        from robot_agent.nav.dwa import rollout

        s = self.cfg.give_way_speed_mps
        w_max = min(1.0, local.w_max)
        ws = np.linspace(-w_max, w_max, 9)
        vv = np.r_[np.full(len(ws), s), np.full(len(ws), -s)]
        ww = np.r_[ws, ws]
        traj = rollout(pose, vv, ww, local.times)
        _, ok = local.feasible(field, pose, traj, vv)
        if not ok.any():
            return None
        end = traj[:, -1, :2]
        away = end - self._mate
        gain = np.hypot(away[:, 0], away[:, 1])
        los = self._mate - pose[:2]
        right = np.array([los[1], -los[0]]) / max(float(np.hypot(*los)), 1e-9)
        score = gain + 0.5 * ((end - pose[:2]) @ right)
        best = int(np.argmax(np.where(ok, score, -np.inf)))
        return float(vv[best]), float(ww[best])


class Passage(NamedTuple):
    """The next narrow stretch of the path: where it starts and how far along the path."""

    xy: np.ndarray  # (2,) first path point of the stretch
    distance_m: float  # arc length from the robot to it (0: the robot is in it)


def next_passage(
    path_xy: np.ndarray, clearance_m: np.ndarray, *, half_width_m: float, lookahead_m: float
) -> Passage | None:
    """The first point of ``path_xy`` (the path ahead, from the robot) within ``lookahead_m``
    of arc length whose static clearance ``clearance_m`` is at most ``half_width_m``."""
    if half_width_m <= 0.0 or len(path_xy) == 0:
        return None
    seg = np.hypot(*np.diff(path_xy, axis=0).T) if len(path_xy) > 1 else np.zeros(0)
    along = np.r_[0.0, np.cumsum(seg)]
    narrow = np.nonzero((clearance_m <= half_width_m) & (along <= lookahead_m))[0]
    if len(narrow) == 0:
        return None
    k = int(narrow[0])
    return Passage(np.asarray(path_xy[k], float), float(along[k]))
