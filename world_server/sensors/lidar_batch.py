"""Every robot's lidar fired in one cast per physics step.

Each step fires only a few columns per lidar (90 of 1800 at 200 Hz physics and 10 Hz sweeps:
1,440 rays), so a cast per robot spends as much on per-call work (array set-up, one static
query, the culling call, a query per reachable link) as on the rays themselves. One
``cast_fans`` call per step carries every robot's columns at once, from each sensor's own pose
of that step: the rolling shutter and the self-exclusion are those of one cast per robot, and
so are the distances (``cast_fans`` promises the same result).
"""

from __future__ import annotations

from collections.abc import Sequence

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
) -> list[SweepScan | None]:
    """One physics step of [t_start, t_start + dt) for every lidar: the sweep each completes.

    ``sensor_poses`` are (position (3,), rotation (3, 3)) of each lidar this step; lidar ``k``
    cannot see body ``exclude_robots[k]`` (its own robot). All lidars share one max range.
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
    # World-frame beams of every lidar, from its sensor pose of this step
    origins = np.empty((len(sweeps), 3))
    dirs = np.empty((total, 3))
    s = 0
    for k, (sweep, c, n, (pos, rot)) in enumerate(
        zip(sweeps, cols, counts, sensor_poses, strict=True)
    ):
        origins[k] = pos
        if n:
            np.matmul(sweep.directions(c), rot.T, out=dirs[s : s + n])
        s += n
    # One cast for all of them, then each sweep takes its share
    dist = caster.cast_fans(origins, dirs, counts, max_range, exclude_robots=exclude_robots)
    done: list[SweepScan | None] = []
    s = 0
    for sweep, c, n in zip(sweeps, cols, counts, strict=True):
        done.append(sweep.record(c, dist[s : s + n]) if n else None)
        s += n
    return done
