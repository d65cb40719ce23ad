"""Dynamic Window Approach local planner (Fox, Burgard, Thrun 1997; the seed's DWA choice).

Each control tick: sample (v, w) pairs in the window the robot can reach within one control
period under its acceleration limits, roll each out as a constant-velocity arc over ``sim_time_s``,
drop every arc that comes within the robot radius of an obstacle, and pick the cheapest of the
rest by path alignment, progress to a lookahead point, heading, clearance and speed.

Obstacles are the lidar points, the lethal cells of the global costmap and the teammates. The first
two are rasterised into one local grid around the robot and turned into a distance field (exact
Euclidean transform), so every pose of every sample costs one array lookup and the whole step is
vectorised. The field answer is made conservative (see ``LocalField.clearance``), so a trajectory
that passes the check has at least the robot radius of true clearance along the whole arc, not just
at the sampled poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from usar_swarm.base.config.nav import NavConfig, RobotLimits
from usar_swarm.base.geometry import wrap_angle

# Poses along an arc are at most this far apart (m): bounds the swept-circle check error.
_ROLLOUT_STEP_M = 0.05


@dataclass(frozen=True)
class LocalField:
    """Distance (m) to the nearest obstacle pixel, over a window around the robot."""

    origin: np.ndarray  # (x, y) of pixel (0, 0)'s corner
    resolution: float
    dist: np.ndarray  # [H + 2, W + 2] float32 with a ring of inf; inf everywhere if no obstacle
    teammates: np.ndarray  # [K, 2]
    teammate_radius: float
    teammate_velocity: np.ndarray | None = None  # [K, 2] m/s, for ``clearance(after_s=...)``

    def clearance(self, xy: np.ndarray, *, after_s: float = 0.0) -> np.ndarray:
        """Lower bound on the distance from each point ``xy[..., 2]`` to any obstacle.

        A point and an obstacle each lie somewhere in their pixel, so the true distance is at
        least the pixel-centre distance minus one pixel diagonal. Points outside the window get
        ``inf`` (the border ring of ``dist``): the window is sized so that nothing outside it can
        be within the scoring cap. ``after_s``: against the teammates where their velocity
        takes them in that time (the static obstacles stay).
        """
        mates = self.teammates
        if after_s and self.teammate_velocity is not None:
            mates = mates + after_s * self.teammate_velocity
        pts = np.ascontiguousarray(xy, dtype=np.float64)
        out = np.empty(pts.shape[:-1], dtype=np.float64)
        _clearance(
            self.dist, float(self.origin[0]), float(self.origin[1]), float(self.resolution),
            np.float32(math.sqrt(2.0) * self.resolution),
            np.ascontiguousarray(mates, dtype=np.float64).reshape(-1, 2),
            float(self.teammate_radius), pts.reshape(-1, 2), out.reshape(-1),
        )  # fmt: skip
        return out


@njit(cache=True)
def _clearance(
    dist: np.ndarray, ox: float, oy: float, res: float, diag: np.float32, mates: np.ndarray,
    mate_radius: float, xy: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """``LocalField.clearance`` of the points ``xy`` [N, 2] into ``out`` [N], in one pass with
    numpy's arithmetic: the pixel lookup and the diagonal in float32, each teammate's distance
    in float64 and the minimum as ``np.minimum`` takes it (NaN wins)."""
    h, w = dist.shape
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        col = min(max(np.floor((x - ox) / res), -1.0), w - 2.0)
        row = min(max(np.floor((y - oy) / res), -1.0), h - 2.0)
        best = np.float64(dist[int(row) + 1, int(col) + 1] - diag)
        for k in range(mates.shape[0]):
            dx, dy = x - mates[k, 0], y - mates[k, 1]
            if max(abs(dx), abs(dy)) - mate_radius >= best:
                continue  # hypot(dx, dy) is no less than either: this teammate is no nearer
            d = np.hypot(dx, dy) - mate_radius
            if not d >= best:  # np.minimum: the smaller, NaN if either is
                best = d if (d < best or d != d) else best
        out[i] = best


@njit(cache=True)
def _obstacle_pixels(
    lethal: np.ndarray, dr: int, dc: int, k: int, xy: np.ndarray, ox: float, oy: float,
    res: float, free: np.ndarray,
) -> int:  # fmt: skip
    """Zero the pixels of ``free`` [n, n] under the ``lethal`` cells (k x k pixels each, the
    first at cell row ``dr``, col ``dc`` of the window) and under the points ``xy`` [P, 2]
    (pixel ``floor((xy - (ox, oy)) / res)``, those inside); returns how many it zeroed."""
    n = free.shape[0]
    count = 0
    for i in range(lethal.shape[0]):
        for j in range(lethal.shape[1]):
            if lethal[i, j]:
                for a in range((dr + i) * k, (dr + i + 1) * k):
                    for b in range((dc + j) * k, (dc + j + 1) * k):
                        count += free[a, b]
                        free[a, b] = 0
    for p in range(xy.shape[0]):
        col = int(np.floor((xy[p, 0] - ox) / res))
        row = int(np.floor((xy[p, 1] - oy) / res))
        if 0 <= col < n and 0 <= row < n:
            count += free[row, col]
            free[row, col] = 0
    return count


@dataclass(frozen=True)
class DWAResult:
    v: float
    w: float
    mode: str  # "dwa" (sampled), "rotate" (in place towards the path), "stop" (nothing safe)
    trajectory: np.ndarray | None  # [T, 3] poses of the chosen arc
    clearance: float  # conservative minimum clearance along the chosen arc (m)
    n_samples: int
    n_feasible: int

    @property
    def feasible(self) -> bool:
        return self.mode != "stop"


def rollout(pose: np.ndarray, v: np.ndarray, w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Poses [S, T, 3] of unicycle arcs at constant (v[S], w[S]) at times t[T] (exact).

    The chord of an arc is ``v t sinc(w t / 2)`` long and points along the mean heading, which
    holds for straight lines too, so no special case for ``w == 0``.
    """
    x0, y0, th0 = pose
    wt = w[:, None] * t[None, :]
    chord = v[:, None] * t[None, :] * np.sinc(wt / (2.0 * np.pi))
    mid = th0 + 0.5 * wt
    out = np.empty(wt.shape + (3,))
    out[..., 0] = x0 + chord * np.cos(mid)
    out[..., 1] = y0 + chord * np.sin(mid)
    out[..., 2] = th0 + wt
    return out


def lookahead_point(path_xy: np.ndarray, position: np.ndarray, distance: float) -> np.ndarray:
    """The first path point at least ``distance`` of arc length beyond the point nearest to the
    robot, or the path's end."""
    if len(path_xy) == 1:
        return path_xy[0]
    nearest = int(np.argmin(np.linalg.norm(path_xy - position, axis=1)))
    seg = np.linalg.norm(np.diff(path_xy[nearest:], axis=0), axis=1)
    beyond = np.nonzero(np.cumsum(seg) >= distance)[0]
    return path_xy[nearest + 1 + beyond[0]] if len(beyond) else path_xy[-1]


class DWAPlanner:
    """Sampling local planner; ``plan`` is called once per control tick."""

    def __init__(self, cfg: NavConfig, limits: RobotLimits) -> None:
        self.cfg = cfg
        self.limits = limits
        self.radius = limits.radius_m + cfg.footprint_padding_m
        self.turn_radius = limits.radius_m  # what a turn on the spot sweeps
        self.v_max = min(cfg.max_speed_mps or limits.max_speed_mps, limits.max_speed_mps)
        self.v_min = max(cfg.min_speed_mps, -self.v_max)
        self.w_max = limits.max_yaw_rate_rps
        reach = max(self.v_max, abs(self.v_min), cfg.back_off_speed_mps) * cfg.sim_time_s
        n = max(
            int(math.ceil(cfg.sim_time_s / cfg.sim_dt_s)), int(math.ceil(reach / _ROLLOUT_STEP_M))
        )
        self.times = np.linspace(cfg.sim_time_s / n, cfg.sim_time_s, n)
        self.dt = cfg.sim_time_s / n  # between two sampled poses (the first is dt after now)
        self.half_step = 0.5 * reach / n  # max distance of an arc point to its nearest pose
        self.window_radius = reach + self.radius + cfg.clearance_cap_m + 0.2
        self._rotating = False

    def reset(self) -> None:
        """Forget the in-place rotation latch (new goal or new path)."""
        self._rotating = False

    # ------------------------------------------------------------------ building blocks

    def lethal_margin(self, resolution: float) -> float:
        """How much closer than its centre a lethal cell of a ``resolution`` grid counts.

        The local field covers the whole cell (half a diagonal beyond its centre) and the
        clearance bound gives away one fine pixel diagonal more. The global planner adds this
        to its inscribed radius, so that its paths keep the clearance DWA demands; without it
        a path through a gap lies inside DWA's forbidden band, and the robot crawls along it.
        """
        k = max(1, round(resolution / self.cfg.local_resolution_m))
        return math.sqrt(2.0) * (0.5 * resolution + resolution / k)

    def dynamic_window(self, v: float, w: float) -> tuple[float, float, float, float]:
        """(v_lo, v_hi, w_lo, w_hi) reachable within one control period, inside the limits."""
        dt = self.cfg.control_dt_s
        dv, dw = self.limits.max_accel_mps2 * dt, self.limits.max_yaw_accel_rps2 * dt
        v_lo, v_hi = max(self.v_min, v - dv), min(self.v_max, v + dv)
        w_lo, w_hi = max(-self.w_max, w - dw), min(self.w_max, w + dw)
        # A robot moving faster than the limits (pushed, or limits lowered) may only slow down
        if v_lo > v_hi:
            v_lo = v_hi = v - dv if v > self.v_max else v + dv
        if w_lo > w_hi:
            w_lo = w_hi = w - dw if w > self.w_max else w + dw
        return v_lo, v_hi, w_lo, w_hi

    def local_field(
        self,
        position: np.ndarray,
        *,
        scan_xy: np.ndarray | None,
        teammates_xy: np.ndarray | None,
        lethal: np.ndarray | None,
        teammates_velocity: np.ndarray | None = None,
        origin: tuple[float, float],
        resolution: float,
    ) -> LocalField:
        """Distance field of scan points and lethal cells in a window around ``position``.

        The fine grid subdivides the global cells exactly (k x k pixels per cell, aligned to the
        global origin), so a lethal cell is covered by whole pixels and the conservative bound of
        ``LocalField.clearance`` holds for it as for a scan point.
        """
        k = max(1, round(resolution / self.cfg.local_resolution_m))
        res = resolution / k
        ox, oy = origin
        r = self.window_radius
        c0 = int(math.floor((position[0] - r - ox) / resolution))
        r0 = int(math.floor((position[1] - r - oy) / resolution))
        ncell = int(math.ceil(2 * r / resolution)) + 1
        n = ncell * k
        local_origin = np.array([ox + c0 * resolution, oy + r0 * resolution])

        # Lethal cells of the global grid (each as a k x k block) and lidar points
        sub = np.zeros((0, 0), dtype=bool)
        gr0 = gc0 = 0
        if lethal is not None:
            rows, cols = lethal.shape
            gr0, gr1 = max(r0, 0), min(r0 + ncell, rows)
            gc0, gc1 = max(c0, 0), min(c0 + ncell, cols)
            if gr0 < gr1 and gc0 < gc1:
                sub = np.ascontiguousarray(lethal[gr0:gr1, gc0:gc1], dtype=bool)
        pts = np.zeros((0, 2))
        if scan_xy is not None and len(scan_xy):
            pts = np.ascontiguousarray(np.asarray(scan_xy)[:, :2], dtype=np.float64)
        free = np.ones((n, n), dtype=np.uint8)  # 0 at the obstacle pixels
        hits = _obstacle_pixels(
            sub, gr0 - r0, gc0 - c0, k, pts, float(local_origin[0]), float(local_origin[1]),
            res, free,
        )  # fmt: skip

        # Exact Euclidean distance to the nearest obstacle pixel, framed by a ring of inf
        dist = np.full((n + 2, n + 2), np.inf, dtype=np.float32)
        if hits:
            dt = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            dist[1:-1, 1:-1] = dt * np.float32(res)
        mates = np.zeros((0, 2)) if teammates_xy is None else np.asarray(teammates_xy, float)
        return LocalField(
            origin=local_origin,
            resolution=res,
            dist=dist,
            teammates=mates.reshape(-1, 2)[:, :2],
            teammate_radius=self.cfg.teammate_radius_m,
            teammate_velocity=None
            if teammates_velocity is None
            else np.asarray(teammates_velocity, float).reshape(-1, 2),
        )

    def arc_clearance(
        self, field: LocalField, trajectories: np.ndarray, v: np.ndarray | float
    ) -> np.ndarray:
        """Conservative minimum clearance of each arc [S, T, 3] at speeds v [S] -> [S],
        continuous in time.

        Between two sampled poses the centre moves at most ``|v| dt``, so no point of the arc is
        further than half that from a sampled pose. The margin is the arc's own, not the fastest
        arc's: a turn on the spot keeps the circle where it is.
        """
        margin = 0.5 * np.abs(np.asarray(v, dtype=float)) * self.dt
        return field.clearance(trajectories[..., :2]).min(axis=-1) - margin

    def safe_threshold(self, field: LocalField, pose: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Clearance each arc at speed v [S] must keep -> [S].

        Driving: the padded radius, or, if the robot is already closer than that (pushed, or a
        teammate drove up), no closer than it is now, so it can back out. Turning on the spot:
        the bare circumscribed radius, which is all the footprint sweeps, and never less: a
        corner would hit. The padding is thus the room a robot that drove up to an obstacle
        keeps for turning away from it; without it DWA converges onto the one clearance where
        it can neither turn nor go on, and every such approach ended in recoveries.
        """
        now = float(field.clearance(pose[None, :2])[0])
        v = np.asarray(v, dtype=float)
        return np.where(np.abs(v) < 1e-9, self.turn_radius, min(self.radius, now))

    def feasible(
        self, field: LocalField, pose: np.ndarray, trajectories: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(clearance [S], safe [S]) of arcs [S, T, 3] at speeds v [S].

        Safe: the arc keeps ``safe_threshold``; or, for a robot already inside its padded
        radius, a moving arc that dips at most ``escape_tolerance_m`` below the clearance it
        has now and ends ``escape_gain_m`` clear of it. Two robots side by side are each
        inside the other's teammate disc, and driving on is tangential: it gains nothing at
        first, so the plain rule leaves both standing for good. The end is judged against
        where the teammates will be (their velocity): two robots driving side by side the same
        way gain nothing on each other, and may not go on doing so.
        """
        v = np.asarray(v, dtype=float)
        clear = self.arc_clearance(field, trajectories, v)
        ok = clear >= self.safe_threshold(field, pose, v)
        now = float(field.clearance(pose[None, :2])[0])
        if now < self.radius:
            end = field.clearance(trajectories[:, -1, :2], after_s=float(self.times[-1]))
            ok |= (
                (np.abs(v) >= 1e-9)
                & (clear >= now - self.cfg.escape_tolerance_m)
                & (end >= now + self.cfg.escape_gain_m)
            )
        return clear, ok

    def is_safe(self, field: LocalField, pose: np.ndarray, v: float, w: float) -> bool:
        """Whether holding (v, w) for the horizon is safe (``feasible``); used for recoveries."""
        traj = rollout(np.asarray(pose, float), np.array([v]), np.array([w]), self.times)
        return bool(self.feasible(field, pose, traj, np.array([v]))[1][0])

    # ------------------------------------------------------------------ the planner

    def plan(
        self,
        *,
        pose: np.ndarray,
        velocity: tuple[float, float],
        path_xy: np.ndarray,
        field: LocalField,
        final_goal: bool = True,
        v_cap: float | None = None,
    ) -> DWAResult:
        """Best (v, w) for this tick. ``path_xy`` is the remaining global path; ``final_goal``
        says its last point is the goal (the robot must be able to stop there); ``v_cap``
        lowers the top speed for this tick (the robot slows down to it within its limits)."""
        cfg = self.cfg
        pose = np.asarray(pose, dtype=float)
        v0, w0 = velocity
        v_lo, v_hi, w_lo, w_hi = self.dynamic_window(v0, w0)
        path_xy = np.asarray(path_xy, dtype=float).reshape(-1, 2)
        # Aim as far along the path as the fastest arc in the window reaches, no closer than
        # lookahead_m: a fixed far point cuts the corners of a path bending round an obstacle,
        # and a slow robot aiming past the bend finds every arc towards it blocked
        reach = v_hi * cfg.sim_time_s
        look = lookahead_point(path_xy, pose[:2], max(cfg.lookahead_m, reach))

        # Far off the path's direction: turn on the spot (slowly), with hysteresis
        err = float(wrap_angle(math.atan2(look[1] - pose[1], look[0] - pose[0]) - pose[2]))
        dist_to_look = float(np.hypot(*(look - pose[:2])))
        if dist_to_look > cfg.goal_tolerance_m:
            if abs(err) > cfg.rotate_in_place_rad:
                self._rotating = True
            elif abs(err) < 0.5 * cfg.rotate_in_place_rad:
                self._rotating = False
        else:
            self._rotating = False
        if self._rotating:
            v = float(np.clip(0.0, v_lo, v_hi))
            w = float(np.clip(math.copysign(cfg.rotate_speed_rps, err), w_lo, w_hi))
            traj = rollout(pose, np.array([v]), np.array([w]), self.times)
            turn_clear = float(self.arc_clearance(field, traj, v)[0])
            if turn_clear >= self.safe_threshold(field, pose, np.array([v]))[0]:
                return DWAResult(v, w, "rotate", traj[0], turn_clear, 1, 1)

        # Sample the dynamic window (always including standing still and the current command)
        if final_goal:
            d_goal = float(np.hypot(*(path_xy[-1] - pose[:2])))
            v_stop = 0.8 * math.sqrt(2.0 * self.limits.max_accel_mps2 * d_goal)
            v_hi = max(v_lo, min(v_hi, v_stop))
        if v_cap is not None:
            v_hi = max(v_lo, min(v_hi, v_cap))
        vs = np.unique(
            np.r_[np.linspace(v_lo, v_hi, cfg.v_samples), np.clip([0.0, v0], v_lo, v_hi)]
        )
        ws = np.unique(
            np.r_[np.linspace(w_lo, w_hi, cfg.w_samples), np.clip([0.0, w0], w_lo, w_hi)]
        )
        vv, ww = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))

        # Forward-simulate and reject arcs that come too close
        traj = rollout(pose, vv, ww, self.times)
        clear, ok = self.feasible(field, pose, traj, vv)
        n_ok = int(ok.sum())
        if n_ok == 0:
            turn = self._turn_to_path(pose, path_xy, field, (v_lo, v_hi, w_lo, w_hi))
            if turn is not None:
                return turn
            v = float(np.clip(0.0, v_lo, v_hi))
            w = float(np.clip(0.0, w_lo, w_hi))
            return DWAResult(v, w, "stop", None, float(clear.max()), len(vv), 0)

        # Score the survivors
        end = traj[ok, -1]
        near = path_xy[: max(2, _index_of(path_xy, look) + 1)]
        path_d = _nearest_distance(np.ascontiguousarray(end[:, :2]), np.ascontiguousarray(near))
        goal_d = np.linalg.norm(end[:, :2] - look, axis=1)
        heading = np.abs(
            wrap_angle(np.arctan2(look[1] - end[:, 1], look[0] - end[:, 0]) - end[:, 2])
        )
        heading = np.where(goal_d < cfg.goal_tolerance_m, 0.0, heading)
        score = (
            cfg.path_weight * path_d
            + cfg.goal_weight * goal_d
            + cfg.heading_weight * heading
            - cfg.clearance_weight * np.minimum(clear[ok], cfg.clearance_cap_m)
            - cfg.speed_weight * vv[ok]
        )
        best = int(np.argmin(score))
        idx = np.nonzero(ok)[0][best]
        if vv[idx] < cfg.creep_speed_mps and _distance_to_end(path_xy, pose) > cfg.goal_tolerance_m:
            turn = self._turn_to_path(pose, path_xy, field, (v_lo, v_hi, w_lo, w_hi))
            if turn is not None:
                return turn
        return DWAResult(
            float(vv[idx]), float(ww[idx]), "dwa", traj[idx], float(clear[idx]), len(vv), n_ok
        )

    def _turn_to_path(
        self,
        pose: np.ndarray,
        path_xy: np.ndarray,
        field: LocalField,
        window: tuple[float, float, float, float],
    ) -> DWAResult | None:
        """Turn on the spot towards where the path goes next, when no arc makes headway.

        Constant-velocity arcs cannot express "turn, then go": a robot beside an obstacle
        whose path bends away from it finds every arc towards the lookahead grazing the
        obstacle first, and creeps or stands still for good. The path's next stretch (the
        point ``creep_lookahead_m`` along it) is the way out; None when the robot already
        faces it or turning is not safe.
        """
        cfg = self.cfg
        v_lo, v_hi, w_lo, w_hi = window
        near = lookahead_point(path_xy, pose[:2], cfg.creep_lookahead_m)
        err = float(wrap_angle(math.atan2(near[1] - pose[1], near[0] - pose[0]) - pose[2]))
        if abs(err) < cfg.creep_heading_rad:
            return None
        v = float(np.clip(0.0, v_lo, v_hi))
        w = float(np.clip(math.copysign(cfg.rotate_speed_rps, err), w_lo, w_hi))
        traj = rollout(pose, np.array([v]), np.array([w]), self.times)
        clear = float(self.arc_clearance(field, traj, v)[0])
        if clear < self.safe_threshold(field, pose, np.array([v]))[0]:
            return None
        return DWAResult(v, w, "rotate", traj[0], clear, 1, 1)


@njit(cache=True)
def _nearest_distance(xy: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """[N] distance from each point ``xy`` [N, 2] to the nearest of ``path_xy`` [P, 2] (P > 0),
    as ``np.linalg.norm(xy[:, None] - path_xy[None], axis=-1).min(axis=1)`` gives it (the
    squares summed in order, the root, the minimum; NaN wins)."""
    out = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        best = np.inf
        for j in range(path_xy.shape[0]):
            dx, dy = xy[i, 0] - path_xy[j, 0], xy[i, 1] - path_xy[j, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < best or d != d:
                best = d
                if d != d:
                    break
        out[i] = best
    return out


def _distance_to_end(path_xy: np.ndarray, pose: np.ndarray) -> float:
    """Distance from the robot to the path's end."""
    return float(np.hypot(*(path_xy[-1] - pose[:2])))


def _index_of(path_xy: np.ndarray, point: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(path_xy - point, axis=1)))


LOCAL_PLANNERS: dict[str, type[DWAPlanner]] = {"dwa": DWAPlanner}
