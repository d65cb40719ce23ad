"""Local obstacle memory: the obstacle layer of a ROS costmap (marking and ray clearing).

A lidar sees nothing closer than its minimum range, so an obstacle the robot drives up to (a
teammate standing in a doorway) drops out of the scan just when it matters. The memory keeps
every obstacle point the lidar marked, in the robot's odometry frame (smooth: a SLAM correction
does not move it), until a ray of a later scan passes through where it was, at or below its
height. Points closer to the sensor than ``blind_m`` are never cleared (no ray there gives
evidence), so they stay while the robot is near them; points inside the robot's own footprint
are dropped (they would put the robot inside an obstacle), as are points older than
``max_age_s`` and points beyond ``keep_radius_m``.

Pure: no I/O, the caller hands in the scan, its classes of clearing rays and the transforms.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

# Bearing bins of the clearing test (a memory point is tested against the rays of its bin)
_BEARING_BINS = 720
# A ray clears a point only if it ends this far beyond it (m), and passes no higher than the
# point's height plus this (m)
_RANGE_TOL_M = 0.1
_HEIGHT_TOL_M = 0.05


def _apply(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Rigid 2D transform of a 4x4 (or 3x3 homogeneous 2D) matrix applied to xy [N, 2]."""
    if t.shape == (4, 4):
        r, p = t[:2, :2], t[:2, 3]
    else:
        r, p = t[:2, :2], t[:2, 2]
    return xy @ r.T + p


@njit(cache=True)
def _cleared_by_rays(
    mbin: np.ndarray, dist: np.ndarray, top: np.ndarray, rbin: np.ndarray, ray_len: np.ndarray,
    ray_dz: np.ndarray, sensor_z: float,
) -> np.ndarray:  # fmt: skip
    """[C] bool: a ray of the point's bearing bin ends beyond it (by ``_RANGE_TOL_M``) and
    passes at most ``_HEIGHT_TOL_M`` above its top there. Points in bins ``mbin`` at horizontal
    distances ``dist``; rays in bins ``rbin`` of horizontal lengths ``ray_len`` rising
    ``ray_dz`` from the sensor at height ``sensor_z``."""
    # The rays grouped by bin (any order within a bin: the test is "any")
    start = np.zeros(_BEARING_BINS + 1, dtype=np.int64)
    for b in rbin:
        start[b + 1] += 1
    for b in range(_BEARING_BINS):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    length = np.empty(len(rbin))
    rise = np.empty(len(rbin))
    for i in range(len(rbin)):
        b = rbin[i]
        length[fill[b]], rise[fill[b]] = ray_len[i], ray_dz[i]
        fill[b] += 1
    out = np.zeros(len(mbin), dtype=np.bool_)
    for p in range(len(mbin)):
        reach = dist[p] + _RANGE_TOL_M
        limit = top[p] + _HEIGHT_TOL_M
        for j in range(start[mbin[p]], start[mbin[p] + 1]):
            r = length[j]
            if r > reach and sensor_z + rise[j] * (dist[p] / max(r, 1e-9)) <= limit:
                out[p] = True
                break
    return out


@njit(cache=True)
def _ray_vectors(
    points: np.ndarray, rays: np.ndarray, sensor: np.ndarray, ray_x: np.ndarray,
    ray_y: np.ndarray, ray_z: np.ndarray, ray_len: np.ndarray,
) -> int:  # fmt: skip
    """The rays from ``sensor`` to the ``points`` [N, 3] that ``rays`` [N] selects, those
    longer than 1 um horizontally, in order: their components and horizontal lengths into
    the first entries of the outputs; returns how many (numpy's arithmetic: the difference,
    then ``hypot``)."""
    n = 0
    for i in range(points.shape[0]):
        if not rays[i]:
            continue
        rx, ry = points[i, 0] - sensor[0], points[i, 1] - sensor[1]
        rh = np.hypot(rx, ry)
        if rh > 1e-6:
            ray_x[n], ray_y[n], ray_z[n], ray_len[n] = rx, ry, points[i, 2] - sensor[2], rh
            n += 1
    return n


@njit(cache=True)
def _bins_of(angle: np.ndarray, scale: float, out: np.ndarray) -> None:
    """The bearing bins of the angles (radians, -pi..pi) into ``out``, as numpy computes
    ``np.floor((angle + pi) * scale).astype(np.intp) % _BEARING_BINS``."""
    for i in range(angle.shape[0]):
        out[i] = int(np.floor((angle[i] + math.pi) * scale)) % _BEARING_BINS


def _row_keys(key: np.ndarray) -> np.ndarray:
    """[N] int64 with the order of the [N, 2] rows compared column by column: ``np.unique``
    of it gives what ``np.unique(key, axis=0)`` gives (same order, first indices, inverse)
    without sorting rows as records."""
    k0, k1 = key[:, 0] - key[:, 0].min(), key[:, 1] - key[:, 1].min()
    return k0 * (int(k1.max()) + 1) + k1


class ObstacleMemory:
    """Obstacle points kept in the odometry frame until a ray clears them."""

    def __init__(
        self,
        *,
        max_age_s: float,
        voxel_m: float,
        blind_m: float,
        keep_radius_m: float,
        body_half_length_m: float,
        body_half_width_m: float,
    ) -> None:
        self.max_age_s = max_age_s
        self.voxel_m = voxel_m
        self.blind_m = blind_m
        self.keep_radius_m = keep_radius_m
        self.half_l = body_half_length_m
        self.half_w = body_half_width_m
        self.xy = np.zeros((0, 2))  # odom frame
        self.z = np.zeros(0)  # map-frame height
        self.t = np.zeros(0)  # last time marked

    def __len__(self) -> int:
        return len(self.xy)

    def clear(self) -> None:
        self.xy, self.z, self.t = np.zeros((0, 2)), np.zeros(0), np.zeros(0)

    def update(
        self,
        now: float,
        *,
        map_from_odom: np.ndarray,
        robot_pose: tuple[float, float, float] | np.ndarray,
        sensor: np.ndarray,
        points: np.ndarray,
        mark: np.ndarray,
        rays: np.ndarray,
    ) -> None:
        """Take one scan (map frame): clear by its rays, mark its obstacle points.

        ``points`` [N, 3] the scan's endpoints, ``mark`` [N] bool the obstacle points to
        remember, ``rays`` [N] bool the endpoints whose beam went through free space up to
        them (hits and max-range readings; not the virtual ends of beams that returned
        nothing); ``sensor`` the sensor origin; ``robot_pose`` (x, y, yaw) of the base.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        sensor = np.asarray(sensor, dtype=float)
        odom_from_map = np.linalg.inv(map_from_odom)
        if len(self.xy):
            self._clear_by_rays(_apply(map_from_odom, self.xy), sensor, points, rays)
        new = points[mark]
        if len(new):
            self.xy = np.vstack([self.xy, _apply(odom_from_map, new[:, :2])])
            self.z = np.r_[self.z, new[:, 2]]
            self.t = np.r_[self.t, np.full(len(new), float(now))]
        self._prune(now, map_from_odom, np.asarray(robot_pose, dtype=float))

    def points_xy(self, map_from_odom: np.ndarray) -> np.ndarray:
        """[M, 2] the remembered points in the map frame."""
        return _apply(map_from_odom, self.xy) if len(self.xy) else np.zeros((0, 2))

    def obstacle_xy(
        self,
        map_from_odom: np.ndarray,
        sensor_xy: np.ndarray,
        *,
        margin_m: float,
        step_m: float,
        static: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> np.ndarray:
        """[P, 2] the remembered points in the map frame, each one closer than ``blind_m``
        to the sensor grown into a filled disc of ``margin_m`` (points ``step_m`` apart).

        What lies in the blind disc cannot be seen to move: a teammate last seen at its edge
        may have driven closer since, and two robots closing on each other are each in the
        other's blind disc. The margin is the distance it may have come. ``static`` ([P, 2]
        -> [P] bool) names the points of fixed structure (a wall of the map), which keep no
        margin: a doorway's jambs do not move, and growing them shuts the doorway.
        """
        xy = self.points_xy(map_from_odom)
        if margin_m <= 0 or len(xy) == 0:
            return xy
        blind = np.hypot(*(xy - np.asarray(sensor_xy, float)[:2]).T) < self.blind_m
        if static is not None and blind.any():
            blind[blind] = ~static(xy[blind])
        if not blind.any():
            return xy
        n = int(math.ceil(margin_m / step_m))
        g = np.arange(-n, n + 1) * step_m
        ox, oy = np.meshgrid(g, g)
        disc = np.c_[ox.ravel(), oy.ravel()]
        disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= margin_m]
        grown = (xy[blind][:, None, :] + disc[None]).reshape(-1, 2)
        return np.vstack([xy[~blind], grown])

    # ------------------------------------------------------------------ internals

    def _clear_by_rays(
        self, mem_xy: np.ndarray, sensor: np.ndarray, points: np.ndarray, rays: np.ndarray
    ) -> None:
        """Drop the points a ray passed through (beyond ``blind_m``, at or below their top):
        the rays from ``sensor`` to the ``points`` [N, 3] that ``rays`` [N] selects."""
        rel = mem_xy - sensor[:2]
        d = np.hypot(rel[:, 0], rel[:, 1])
        candidates = np.nonzero(d > self.blind_m)[0]
        if len(candidates) == 0:
            return
        n = len(points)
        ray_x, ray_y, ray_z, rh = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        n = _ray_vectors(
            np.ascontiguousarray(points), np.ascontiguousarray(rays), sensor, ray_x, ray_y,
            ray_z, rh,
        )  # fmt: skip
        if n == 0:
            return
        ray_x, ray_y, ray_z, rh = ray_x[:n], ray_y[:n], ray_z[:n], rh[:n]
        scale = _BEARING_BINS / (2.0 * math.pi)
        rbin = np.empty(n, dtype=np.intp)
        _bins_of(np.arctan2(ray_y, ray_x), scale, rbin)
        c = candidates
        mbin = np.empty(len(c), dtype=np.intp)
        _bins_of(np.arctan2(rel[c, 1], rel[c, 0]), scale, mbin)
        cleared = np.zeros(len(self.xy), dtype=bool)
        cleared[c] = _cleared_by_rays(mbin, d[c], self.z[c], rbin, rh, ray_z, float(sensor[2]))
        self._keep(~cleared)

    def _prune(self, now: float, map_from_odom: np.ndarray, pose: np.ndarray) -> None:
        """Age, distance and own-body limits; one point per voxel (the newest)."""
        if len(self.xy) == 0:
            return
        rel = _apply(map_from_odom, self.xy) - pose[:2]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        along = rel[:, 0] * c + rel[:, 1] * s
        across = -rel[:, 0] * s + rel[:, 1] * c
        body = (np.abs(along) < self.half_l) & (np.abs(across) < self.half_w)
        far = np.hypot(rel[:, 0], rel[:, 1]) > self.keep_radius_m
        old = now - self.t > self.max_age_s
        self._keep(~(body | far | old))
        if len(self.xy) == 0:
            return
        # One point per voxel: the newest mark's place and time, the column's top
        key = np.floor(self.xy / self.voxel_m).astype(np.int64)
        order = np.argsort(-self.t, kind="stable")
        _, first, inverse = np.unique(_row_keys(key)[order], return_index=True, return_inverse=True)
        top = np.full(len(first), -np.inf)
        np.maximum.at(top, inverse.ravel(), self.z[order])
        self._keep(order[first])
        self.z = top

    def _keep(self, sel: np.ndarray) -> None:
        self.xy, self.z, self.t = self.xy[sel], self.z[sel], self.t[sel]
