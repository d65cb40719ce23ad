"""Every robot's lidar fired in one cast per physics step.

Each step fires only a few columns per lidar (90 of 1800 at 200 Hz physics and 10 Hz sweeps:
1,440 rays), so a cast per robot spends as much on per-call work (array set-up, one static
query, the culling call, a query per reachable link) as on the rays themselves. One
``cast_fans`` call per step carries every robot's columns at once, from each sensor's own pose
of that step: the rolling shutter and the self-exclusion are those of one cast per robot, and
so are the distances (``cast_fans`` promises the same result).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from world_server.sensors.casters.base import RayCaster
from world_server.sensors.lidar import LidarSweep, SweepScan


def fire_lidars(
    sweeps: Sequence[LidarSweep],
    sensor_poses: Sequence[tuple[np.ndarray, np.ndarray]],
    caster: RayCaster,
    *,
    t_start: float,
    dt: float,
    exclude_robots: Sequence[int | None],
    previous_poses: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
    substeps: int = 1,
) -> list[SweepScan | None]:
    """One cast of [t_start, t_start + dt) for every lidar: the sweep each completes.

    ``sensor_poses`` are (position (3,), rotation (3, 3)) of each lidar at the end of the
    interval; lidar ``k`` cannot see body ``exclude_robots[k]`` (its own robot). All lidars
    share one max range. With ``previous_poses`` (the poses at ``t_start``), an interval of
    ``substeps`` physics steps is cast as those steps would have cast it: each column turned to
    the heading the sensor had when it fired, and leaving from where the sensor was at the end
    of its own step (the positions interpolated between the two poses).
    """
    if not sweeps:
        return []
    max_range = sweeps[0].cfg.max_range_m
    if any(s.cfg.max_range_m != max_range for s in sweeps):
        raise ValueError("lidars fired together must share max_range_m")
    # Columns due in this step, per lidar
    cols = [sweep.due_columns(t_start, dt) for sweep in sweeps]
    counts = [len(c) * sweep.pattern.rings for c, sweep in zip(cols, sweeps, strict=True)]
    total = sum(counts)
    if total == 0:
        return [None] * len(sweeps)
    # World-frame beams of every lidar: a fan from its sensor pose, or with previous poses a
    # fan per physics step, each column turned to its firing heading
    dirs = np.empty((total, 3))
    fans: list[tuple[np.ndarray, int, int | None]] = []  # (origin, rays, excluded body)
    s = 0
    for k, (sweep, c, n, (pos, rot)) in enumerate(
        zip(sweeps, cols, counts, sensor_poses, strict=True)
    ):
        out = dirs[s : s + n]
        s += n
        if previous_poses is None or not n:
            fans.append((pos, n, exclude_robots[k]))
            if n:
                np.matmul(sweep.directions(c), rot.T, out=out)
            continue
        (pos0, rot0), rings = previous_poses[k], sweep.pattern.rings
        first, interval = sweep.due_fire_times()
        for origin, m in _step_fans(len(c), first, interval, pos0, pos, t_start, dt, substeps):
            fans.append((origin, m * rings, exclude_robots[k]))
        local = sweep.directions(c)
        if not _turned(out, local, rings, rot0, rot, first, interval, t_start, dt):
            np.matmul(local, rot.T, out=out)
    # One cast for all of them, then each sweep takes its share
    dist = caster.cast_fans(
        np.array([o for o, _, _ in fans]), dirs, [m for _, m, _ in fans], max_range,
        exclude_robots=[b for _, _, b in fans],
    )  # fmt: skip
    done: list[SweepScan | None] = []
    s = 0
    for sweep, c, n in zip(sweeps, cols, counts, strict=True):
        done.append(sweep.record(c, dist[s : s + n]) if n else None)
        s += n
    return done


def _step_fans(
    n_cols: int,
    first: float,
    interval: float,
    pos0: np.ndarray,
    pos1: np.ndarray,
    t_start: float,
    dt: float,
    substeps: int,
) -> list[tuple[np.ndarray, int]]:
    """(origin, columns) of each physics step of the cast [t_start, t_start + dt): the due
    columns (consecutive, column ``j`` firing at ``first + j * interval``) split by the step
    they fired in, each run from the sensor position at the end of its step, interpolated from
    ``pos0`` (at ``t_start``) to ``pos1``."""
    substeps = max(1, substeps)
    step = dt / substeps
    fans, done = [], 0
    for k in range(substeps):
        # Columns firing before the end of step k: fire time < t_start + (k + 1) * step
        step_end = t_start + (k + 1) * step
        if k == substeps - 1:
            end = n_cols
        elif interval > 0.0:
            end = min(n_cols, max(done, math.ceil((step_end - first) / interval - 1e-9)))
        else:  # every column fires at ``first``
            end = n_cols if first < step_end else done
        if end > done:
            fans.append((pos0 + (k + 1) / substeps * (pos1 - pos0), end - done))
        done = end
    return fans


@numba.njit(cache=True)
def _turned(out, local, rings, rot0, rot1, first, interval, t_start, dt) -> bool:
    """``out[i] = rot0 @ R(axis, f * angle) @ local[i]`` (Rodrigues), where ``R(axis, angle)``
    is the turn ``rot0.T @ rot1`` and ``f`` the share of the step gone when the column of ray
    ``i`` fired (rays column by column); False, with nothing written, for no turn.

    Degenerate inputs are no turn or a whole one, never a division by zero (compiled code
    raises where numpy would not): a turn too small for its axis to be defined, and a zero
    ``dt`` (every column fired at the end of the step)."""
    rel = np.empty((3, 3))  # rot0.T @ rot1: the turn, in the sensor frame at t_start
    for a in range(3):
        for b in range(3):
            rel[a, b] = rot0[0, a] * rot1[0, b] + rot0[1, a] * rot1[1, b] + rot0[2, a] * rot1[2, b]
    # The angle from both its cosine and its sine (2 sin = the axis vector's norm): acos
    # alone is off by 1e-8 rad near no turn, where a tiny turn's axis is noise
    kx, ky, kz = rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]
    norm = math.sqrt(kx * kx + ky * ky + kz * kz)  # angle < pi: a robot turns far less
    angle = math.atan2(0.5 * norm, 0.5 * (rel[0, 0] + rel[1, 1] + rel[2, 2] - 1.0))
    if angle < 1e-9 or norm < 1e-12:
        return False
    kx, ky, kz = kx / norm, ky / norm, kz / norm
    m = np.empty((3, 3))
    for j in range(out.shape[0] // rings):
        f = min(1.0, max(0.0, (first + j * interval - t_start) / dt)) if dt > 0.0 else 1.0
        s, c = math.sin(f * angle), math.cos(f * angle)
        v = 1.0 - c
        r00, r01, r02 = c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s
        r10, r11, r12 = ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s
        r20, r21, r22 = kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v
        for a in range(3):
            m[a, 0] = rot0[a, 0] * r00 + rot0[a, 1] * r10 + rot0[a, 2] * r20
            m[a, 1] = rot0[a, 0] * r01 + rot0[a, 1] * r11 + rot0[a, 2] * r21
            m[a, 2] = rot0[a, 0] * r02 + rot0[a, 1] * r12 + rot0[a, 2] * r22
        for i in range(j * rings, (j + 1) * rings):
            x, y, z = local[i, 0], local[i, 1], local[i, 2]
            out[i, 0] = m[0, 0] * x + m[0, 1] * y + m[0, 2] * z
            out[i, 1] = m[1, 0] * x + m[1, 1] * y + m[1, 2] * z
            out[i, 2] = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z
    return True
