"""Exploration coverage: the share of the reachable free floor that the team has mapped.

The denominator is the free floor a robot of the given radius can actually get to from the
starts, not the whole world: an enclosed room, a gap narrower than the robot, or the inside of a
crate would otherwise cap coverage below 100 % and make "95 % coverage" mean different things in
different worlds. It is computed as a morphological opening restricted to one component:

1. erode the free space by a disk of the robot radius (cells where the robot's centre fits),
2. flood-fill that from the start cells (8-connected),
3. dilate the result back by the robot radius plus a small sensor margin, through free space
   only (a geodesic dilation, so nothing leaks through a thin wall), keeping only free cells.

Step 3 gives back the strip beside walls and obstacles that the robot's body sweeps and its
sensors see from a metre away; without it every wall would carry an unexplorable margin of one
robot radius and coverage could never reach 100 %. The margin, by default (sqrt 2 - 1) x radius
plus one cell, is what it takes to reach into a right-angled corner, which a disk cannot sweep but
a lidar plainly sees. Cells inside obstacles never count. Free cells seen only through a gap the
robot cannot pass are excluded (apart from the margin): they are not explorable.

Robot grids may differ from the truth grid in resolution and origin (axis-aligned frames are
assumed: every robot map is anchored at its known start pose in the world frame);
``resample_nearest`` maps them onto the truth grid first. Pure numpy/scipy.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from scipy import ndimage

_EIGHT = np.ones((3, 3), dtype=bool)


def _world_to_cell(xy: np.ndarray, *, origin: tuple[float, float], resolution: float) -> np.ndarray:
    """(N, 2) world (x, y) -> (N, 2) (row, col); row = y index, origin = corner of cell (0, 0)."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    col = np.floor((p[:, 0] - origin[0]) / resolution)
    row = np.floor((p[:, 1] - origin[1]) / resolution)
    return np.stack([row, col], axis=-1).astype(np.int64)


def resample_nearest(
    src: np.ndarray,
    *,
    src_origin: tuple[float, float],
    src_resolution: float,
    dst_shape: tuple[int, int],
    dst_origin: tuple[float, float],
    dst_resolution: float,
    fill: float | int | bool = -1,
) -> np.ndarray:
    """Sample ``src`` at the centre of every destination cell (nearest cell); ``fill`` outside.

    With a finer source grid this reads one of the source cells under each destination cell,
    with a coarser one it repeats source cells: both are what "nearest cell" means, and both
    keep the tri-state values intact (no averaging of -1/0/1 codes).
    """
    h, w = dst_shape
    xs = dst_origin[0] + (np.arange(w) + 0.5) * dst_resolution
    ys = dst_origin[1] + (np.arange(h) + 0.5) * dst_resolution
    cols = np.floor((xs - src_origin[0]) / src_resolution).astype(np.int64)
    rows = np.floor((ys - src_origin[1]) / src_resolution).astype(np.int64)
    ok_c = (cols >= 0) & (cols < src.shape[1])
    ok_r = (rows >= 0) & (rows < src.shape[0])
    out = np.full(dst_shape, fill, dtype=src.dtype)
    sub = src[np.ix_(rows[ok_r], cols[ok_c])]
    out[np.ix_(np.flatnonzero(ok_r), np.flatnonzero(ok_c))] = sub
    return out


def known_on_grid(
    robot_map: np.ndarray,
    *,
    robot_origin: tuple[float, float],
    robot_resolution: float,
    truth_shape: tuple[int, int],
    truth_origin: tuple[float, float],
    truth_resolution: float,
) -> np.ndarray:
    """Known (not -1) cells of a robot's tri-state map, on the truth grid."""
    sampled = resample_nearest(
        robot_map,
        src_origin=robot_origin,
        src_resolution=robot_resolution,
        dst_shape=truth_shape,
        dst_origin=truth_origin,
        dst_resolution=truth_resolution,
        fill=-1,
    )
    return sampled != -1


def reachable_free(
    truth_occupied: np.ndarray,
    traversable: np.ndarray | None,
    starts_xy: Iterable[tuple[float, float]] | np.ndarray,
    *,
    resolution: float,
    origin: tuple[float, float],
    robot_radius: float,
    sensor_margin_m: float | None = None,
    start_snap_m: float | None = None,
) -> np.ndarray:
    """Free cells reachable from the starts by a disk robot of ``robot_radius`` (see module doc);
    ``sensor_margin_m`` overrides the default margin of the dilation back.

    A start whose cell has less clearance than the radius (robots are spawned by their
    footprint, the radius is the circumscribed circle) is snapped to the nearest cell that has
    it, within ``start_snap_m`` (default: twice the radius). Raises ValueError if a start is off
    the grid or has no such cell nearby: the caller's world and starts disagree.
    """
    free = ~truth_occupied.astype(bool)
    if traversable is not None:
        free &= traversable.astype(bool)

    # Erode by the robot disk: cells whose centre is farther than the radius from non-free
    clearance = ndimage.distance_transform_edt(np.pad(free, 1))[1:-1, 1:-1] * resolution
    core = clearance > robot_radius

    # Flood-fill from the starts
    snap = 2.0 * robot_radius if start_snap_m is None else start_snap_m
    seeds = np.zeros_like(core)
    for rc in _world_to_cell(
        np.asarray(starts_xy, np.float64), origin=origin, resolution=resolution
    ):
        seeds[_snap(core, rc, max_cells=snap / resolution)] = True
    comp, _ = ndimage.label(core, structure=_EIGHT)
    ids = np.unique(comp[seeds])
    reached = np.isin(comp, ids[ids > 0])

    # Dilate back by the disk plus the margin, through free space only
    margin = (np.sqrt(2.0) - 1.0) * robot_radius + resolution
    reach_m = robot_radius + (margin if sensor_margin_m is None else sensor_margin_m)
    if reach_m <= 0:
        return reached & free
    # Within reach_m in a straight line ...
    near = ndimage.distance_transform_edt(~reached) * resolution <= reach_m
    # ... and joined to it by a 4-connected path through free cells (nothing crosses a wall)
    steps = int(np.ceil(np.sqrt(2.0) * reach_m / resolution))
    through_free = ndimage.binary_dilation(reached, iterations=steps, mask=free)
    return near & through_free & free


def _snap(core: np.ndarray, rc: np.ndarray, *, max_cells: float) -> tuple[int, int]:
    r, c = int(rc[0]), int(rc[1])
    h, w = core.shape
    if not (0 <= r < h and 0 <= c < w):
        raise ValueError(f"start cell ({r}, {c}) is outside the {h}x{w} truth grid")
    if core[r, c]:
        return r, c
    m = int(np.ceil(max_cells))
    r0, c0 = max(r - m, 0), max(c - m, 0)
    rr, cc = np.nonzero(core[r0 : r + m + 1, c0 : c + m + 1])
    d2 = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
    if len(d2) == 0 or d2.min() > max_cells**2:
        raise ValueError(f"start cell ({r}, {c}) has no cell with robot clearance nearby")
    k = int(np.argmin(d2))
    return int(rr[k] + r0), int(cc[k] + c0)


def coverage(explored_known: np.ndarray, reachable: np.ndarray) -> float:
    """Share of the reachable cells that are known (the union of the robots' known cells)."""
    if explored_known.shape != reachable.shape:
        raise ValueError(
            f"known mask {explored_known.shape} and reachable mask {reachable.shape} differ; "
            "resample the robot maps onto the truth grid first"
        )
    total = int(np.count_nonzero(reachable))
    if total == 0:
        raise ValueError("the reachable area is empty")
    return int(np.count_nonzero(explored_known & reachable)) / total


def per_robot_coverage(
    known_by_robot: Mapping[str, np.ndarray], reachable: np.ndarray
) -> dict[str, dict[str, float]]:
    """Per robot: ``own`` (its own coverage of the reachable area) and ``unique`` (the share of
    the reachable area that only it knows), which says how much each robot added to the team."""
    names = list(known_by_robot)
    if not names:
        return {}
    masks = np.stack([known_by_robot[n].astype(bool) & reachable for n in names])
    count = masks.sum(axis=0)
    total = int(np.count_nonzero(reachable))
    if total == 0:
        raise ValueError("the reachable area is empty")
    return {
        n: {
            "own": int(masks[i].sum()) / total,
            "unique": int((masks[i] & (count == 1)).sum()) / total,
        }
        for i, n in enumerate(names)
    }


class CoverageTracker:
    """Coverage over time: a (t, coverage) curve and the first time each target is reached.

    The crossing time is the time of the first sample at or above the target (not
    interpolated): the team had provably reached it then, which is what "time to 95 %" claims.
    """

    def __init__(self, reachable: np.ndarray, *, targets: Iterable[float] = (0.95,)) -> None:
        self.reachable = reachable.astype(bool)
        if not self.reachable.any():
            raise ValueError("the reachable area is empty")
        self.targets = tuple(sorted(float(t) for t in targets))
        self.crossed_at: dict[float, float | None] = {t: None for t in self.targets}
        self._t: list[float] = []
        self._c: list[float] = []

    def update(self, t: float, explored_known: np.ndarray) -> float:
        """Sample the team's known mask at sim time ``t``; returns the coverage."""
        return self.record(t, coverage(explored_known, self.reachable))

    def record(self, t: float, value: float) -> float:
        """Add an already computed coverage sample."""
        if self._t and t < self._t[-1]:
            raise ValueError(f"sample time {t} is before the previous one {self._t[-1]}")
        self._t.append(float(t))
        self._c.append(float(value))
        for target, when in self.crossed_at.items():
            if when is None and value >= target:
                self.crossed_at[target] = float(t)
        return value

    @property
    def curve(self) -> np.ndarray:
        """(N, 2) array of (t, coverage)."""
        return np.column_stack([self._t, self._c]).reshape(-1, 2)

    @property
    def latest(self) -> float:
        return self._c[-1] if self._c else 0.0

    def time_to(self, target: float = 0.95) -> float | None:
        """First sample time at or above ``target`` (must be one of ``targets``)."""
        if target not in self.crossed_at:
            raise KeyError(f"target {target} is not tracked; tracked: {self.targets}")
        return self.crossed_at[target]
