"""The mapper's fast kernels against plain reference versions, and the scan's classes reused.

``ground.classify_points`` (sorted-order copies, polynomial azimuth sector) and
``raytrace.trace_free`` (seed beams, then jumps over the covered stretch; a border count-down
instead of a bounds test per cell) are written for speed. Straightforward versions of both are
kept here as references: the fast ones must give bit-identical classes and free
fractions, the same set of traced cells and the same maps, on noisy scans of a cluttered scene
with ramps, for one origin and per-point origins, on grids that cover the scan, cut it off or
lie beside the sensor. The local planner reads the mapper's classes of the last scan instead of
classifying it again (``OccupancyGrid.last_classes``, ``Perception.mapped``): they must be what
a fresh ``classify`` of the same points says.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from numba import njit

from robot_agent.behaviours.base import Observation
from robot_agent.behaviours.navigate import NavDriver
from robot_agent.mapping import MappingConfig, OccupancyGrid, PointClass, ground, occupancy
from robot_agent.mapping.ground import _sector, classify_points
from robot_agent.mapping.raytrace import trace_free
from robot_agent.mapping.synthetic import Box, GroundProfile, Scene, room, scan
from robot_agent.perception import MappedScan
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.config.nav import NavConfig

JACKAL_YAML = Path(__file__).resolve().parents[2] / "usar_swarm/assets/robots/jackal/jackal.yaml"

# fmt: off
# ----------------------------------------------------------------- reference versions


@njit(cache=True)
def _classify_v1(
    pts: np.ndarray,
    origins: np.ndarray,
    no_return: np.ndarray,
    sensor_height: float,
    tan_ground: float,
    tol: float,
    stack_tol: float,
    window: float,
    max_step: float,
    band_top: float,
    min_range: float,
    max_range: float,
    no_return_range: float,
    sectors: int,
    cls_out: np.ndarray,
    t_out: np.ndarray,
) -> None:
    """Fill ``cls_out`` (PointClass) and ``t_out`` (free fraction of each beam) in place.

    ``pts`` (N, 3) and ``origins`` (1 or N, 3) are in the map frame; ``no_return`` (N,) marks
    virtual endpoints of beams without a return. Free fractions:
    GROUND / FOOT / LOW 1 (the hit cell included), OBSTACLE 1 (the hit cell excluded), HIGH up to
    where the beam leaves the band, FAR up to max_range, NO_RETURN up to the band exit and
    ``no_return_range`` when the beam points level or up (a downward beam without a return is a
    dropout or a hole, and proves nothing).
    """
    n = pts.shape[0]
    per_point = origins.shape[0] > 1
    r = np.empty(n)
    stacked = np.zeros(n, np.bool_)
    foot = np.zeros(n, np.bool_)
    sec = np.empty(n, np.int64)
    counts = np.zeros(sectors + 1, np.int64)
    two_pi = 2.0 * np.pi

    # Range and azimuth sector of every point
    for i in range(n):
        o = i if per_point else 0
        dx = pts[i, 0] - origins[o, 0]
        dy = pts[i, 1] - origins[o, 1]
        ri = np.sqrt(dx * dx + dy * dy)
        r[i] = ri
        t_out[i] = 0.0
        cls_out[i] = ground._IGNORED
        if not (np.isfinite(ri) and np.isfinite(pts[i, 2])) or ri <= min_range or ri == 0.0:
            sec[i] = sectors
        else:
            s = int((np.arctan2(dy, dx) + np.pi) / two_pi * sectors)
            sec[i] = s if s < sectors else sectors - 1
        counts[sec[i]] += 1

    # Counting sort by sector, then insertion sort by range inside each (a few dozen points)
    start = np.zeros(sectors + 2, np.int64)
    for s in range(sectors + 1):
        start[s + 1] = start[s] + counts[s]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[sec[i]]] = i
        fill[sec[i]] += 1
    for s in range(sectors):
        a, b = start[s], start[s + 1]
        for k in range(a + 1, b):
            key = order[k]
            rk = r[key]
            j = k - 1
            while j >= a and r[order[j]] > rk:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = key

    # Walk each sector outward from the ground under the sensor
    for s in range(sectors):
        a, b = start[s], start[s + 1]
        if a == b:
            continue
        # Points with a clearly lower point at about the same range sit on a vertical structure;
        # that lower point is its foot
        for k in range(a, b):
            i = order[k]
            if no_return[i]:
                continue
            lo, hi = k, k
            while lo > a and r[order[lo - 1]] >= r[i] - window:
                lo -= 1
            while hi < b - 1 and r[order[hi + 1]] <= r[i] + window:
                hi += 1
            for q in range(lo, hi + 1):
                j = order[q]
                if j != i and not no_return[j]:
                    if pts[i, 2] - pts[j, 2] > stack_tol + tan_ground * abs(r[i] - r[j]):
                        stacked[i] = True
                        foot[j] = True
        o0 = order[a] if per_point else 0
        last_gz = origins[o0, 2] - sensor_height
        u_min = last_gz
        for k in range(a, b):
            i = order[k]
            o = i if per_point else 0
            oz = origins[o, 2]
            pz = pts[i, 2]
            ri = r[i]
            if no_return[i]:
                # A beam through the band that met nothing clears it, up to a limited range
                cls_out[i] = ground._NO_RETURN
                if pz >= oz:
                    t = ground._band_exit(oz, pz, oz - sensor_height + band_top)
                    t_out[i] = min(t, no_return_range / ri)
                continue
            u = pz - tan_ground * ri
            if u <= u_min + tol and not stacked[i]:
                cls_out[i] = ground._FOOT if foot[i] else ground._GROUND
                t_out[i] = 1.0
                last_gz = pz
                if u < u_min:
                    u_min = u
            else:
                h = pz - last_gz
                if h <= max_step:
                    cls_out[i] = ground._LOW
                    t_out[i] = 1.0
                elif h <= band_top:
                    cls_out[i] = ground._OBSTACLE
                    t_out[i] = 1.0
                else:
                    cls_out[i] = ground._HIGH
                    t_out[i] = ground._band_exit(oz, pz, last_gz + band_top)
            if ri > max_range:
                cls_out[i] = ground._FAR
                t_out[i] = min(t_out[i], max_range / ri)


@njit(cache=True)
def _traverse_v1(
    sx: float,
    sy: float,
    ex: float,
    ey: float,
    include_end: bool,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    out: np.ndarray,
    n_out: int,
) -> int:
    """Record the cells from (sx, sy) to (ex, ey), in cell units; returns the new count."""
    ix = int(np.floor(sx))
    iy = int(np.floor(sy))
    jx = int(np.floor(ex))
    jy = int(np.floor(ey))
    dx = ex - sx
    dy = ey - sy
    # Step direction and parametric distance to the next cell border on each axis
    if dx > 0.0:
        stx, tdx = 1, 1.0 / dx
        tmx = (ix + 1.0 - sx) * tdx
    elif dx < 0.0:
        stx, tdx = -1, -1.0 / dx
        tmx = (sx - ix) * tdx
    else:
        stx, tdx, tmx = 0, np.inf, np.inf
    if dy > 0.0:
        sty, tdy = 1, 1.0 / dy
        tmy = (iy + 1.0 - sy) * tdy
    elif dy < 0.0:
        sty, tdy = -1, -1.0 / dy
        tmy = (sy - iy) * tdy
    else:
        sty, tdy, tmy = 0, np.inf, np.inf
    steps = abs(jx - ix) + abs(jy - iy)
    visits = steps + 1 if include_end else steps
    for _ in range(visits):
        # Record the current cell once per scan
        if 0 <= ix < cols and 0 <= iy < rows:
            c = iy * cols + ix
            if stamp[c] != scan_id:
                stamp[c] = scan_id
                out[n_out] = c
                n_out += 1
        # Step across the nearer border
        if tmx < tmy:
            tmx += tdx
            ix += stx
        else:
            tmy += tdy
            iy += sty
    return n_out


@njit(cache=True)
def _trace_v1(
    pts: np.ndarray,
    origins: np.ndarray,
    cls: np.ndarray,
    t_free: np.ndarray,
    origin_x: float,
    origin_y: float,
    inv_res: float,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    out: np.ndarray,
) -> int:
    """Record the free cells of every beam; returns how many cells ``out`` now holds.

    A beam runs from its origin over the fraction ``t_free`` of the way to its point; the end
    cell is included except for obstacle hits (whose cell is the hit). ``stamp`` and ``out``
    are flat (rows * cols); ``out`` never overflows because each cell enters it at most once.
    """
    per_point = origins.shape[0] > 1
    n_out = 0
    for i in range(pts.shape[0]):
        t = t_free[i]
        if cls[i] == ground._IGNORED or t <= 0.0:
            continue
        o = i if per_point else 0
        sx = (origins[o, 0] - origin_x) * inv_res
        sy = (origins[o, 1] - origin_y) * inv_res
        ex = sx + t * ((pts[i, 0] - origin_x) * inv_res - sx)
        ey = sy + t * ((pts[i, 1] - origin_y) * inv_res - sy)
        include_end = cls[i] != ground._OBSTACLE or t < 1.0
        n_out = _traverse_v1(sx, sy, ex, ey, include_end, rows, cols, stamp, scan_id, out, n_out)
    return n_out


# fmt: on


# --------------------------------------------------------------------------- scans


def _scene() -> Scene:
    """A 20 x 14 m room with crates, a bin and rubble on a floor with a 15-degree ramp and a
    30-degree bank (ground, feet, faces, tops and far points all occur)."""
    boxes = [
        *room((20.0, 14.0)),
        Box((2.0, 1.0, -2.0), (2.6, 1.6, 0.6)),
        Box((-3.0, -2.5, -2.0), (-2.4, -1.9, 1.1)),
        Box((4.0, -3.0, -2.0), (5.2, -1.8, 0.3)),
        Box((-6.0, 2.0, -2.0), (-5.0, 2.4, 1.8)),
    ]
    ground_ = GroundProfile(xs=(-10.0, -4.0, -2.0, 3.0, 3.6, 10.0), zs=(0, 0, 0.5, 0.5, 0.85, 0.85))
    return Scene(boxes=tuple(boxes), ground=ground_)


def _scans() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(points, no_return, origins): yaw 0 puts every other beam on a sector border."""
    scene, rng = _scene(), np.random.default_rng(3)
    out = []
    for x, yaw in ((-6.0, 0.0), (-3.0, 0.7), (1.0, 2.9), (4.5, -1.3)):
        z = float(scene.ground.height(np.array([x]))[0]) + 0.3
        origin = np.array([x, 0.5, z])
        pts, no_ret = scan(scene, origin, yaw=yaw, noise_std=0.03, rng=rng)
        out.append((pts, no_ret, origin[None, :]))
    # A deskewed sweep: one origin per point, moving 0.1 m over the sweep
    pts, no_ret, origin = out[1]
    drift = np.linspace(0.0, 0.1, len(pts))[:, None] * np.array([1.0, 0.3, 0.0])
    out.append((pts + drift, no_ret, origin + drift))
    return out


SCANS = _scans()


def _classify(fn, cfg: MappingConfig, pts, no_ret, origins) -> tuple[np.ndarray, np.ndarray]:
    cls = np.empty(len(pts), np.uint8)
    t = np.empty(len(pts))
    fn(
        np.ascontiguousarray(pts), np.ascontiguousarray(origins), no_ret,
        cfg.sensor_height_m, math.tan(math.radians(cfg.ground_max_slope_deg)),
        cfg.ground_tolerance_m, cfg.ground_stack_tolerance_m, cfg.ground_window_m,
        cfg.max_step_m, cfg.band_top_m, cfg.min_range_m, cfg.max_range_m,
        cfg.no_return_range_m, cfg.sectors, cls, t,
    )  # fmt: skip
    return cls, t


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize("sectors", [900, 360])
def test_classify_matches_first_version(sectors: int) -> None:
    cfg = MappingConfig(sectors=sectors, min_range_m=0.2, max_range_m=8.0)
    for pts, no_ret, origins in SCANS:
        new_cls, new_t = _classify(classify_points, cfg, pts, no_ret, origins)
        old_cls, old_t = _classify(_classify_v1, cfg, pts, no_ret, origins)
        np.testing.assert_array_equal(new_cls, old_cls)
        np.testing.assert_array_equal(new_t, old_t)
        # Every class the scene can produce is exercised (else the comparison proves little)
        assert set(np.unique(new_cls)) >= {1, 3, 4, 5, 6, 7}


def test_sector_is_the_atan2_formula() -> None:
    """Random directions, directions on and one ulp off every border, axes and signed zeros."""
    sectors = 900
    rng = np.random.default_rng(5)
    th = -np.pi + 2 * np.pi * np.arange(sectors + 1) / sectors
    border = np.c_[np.cos(th), np.sin(th)]
    dirs = np.concatenate([
        rng.normal(size=(20000, 2)) * rng.uniform(1e-3, 30.0, (20000, 1)),
        border, np.nextafter(border, 2.0), np.nextafter(border, -2.0),
        [[1, 0], [-1, 0], [0, 1], [0, -1], [-1, -0.0], [-1, 0.0], [-2, 1e-300], [-2, -1e-300]],
    ])  # fmt: skip
    # libm's atan2, as the kernel calls it: numpy's vectorised arctan2 may differ by an ulp,
    # which moves a direction that lies on a border to the next sector
    theta = np.array([math.atan2(dy, dx) for dx, dy in dirs])
    want = np.minimum(((theta + np.pi) / (2 * np.pi) * sectors).astype(int), sectors - 1)
    got = np.array([_sector(float(dx), float(dy), sectors) for dx, dy in dirs])
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    "bounds",
    [(-12.0, -9.0, 12.0, 9.0), (-8.0, -3.0, 2.0, 4.0), (-2.0, -2.0, 1.0, 1.0)],
    ids=["covers", "cuts", "beside"],
)
def test_trace_matches_first_version(bounds: tuple[float, float, float, float]) -> None:
    """The same set of cells (the jumps change the order they are listed in)."""
    grid = OccupancyGrid(MappingConfig(bounds=bounds))
    rows, cols = grid.shape
    ox, oy = grid.origin
    cfg = grid.config
    for pts, no_ret, origins in SCANS:
        cls, t = _classify(classify_points, cfg, pts, no_ret, origins)
        cells = []
        for fn in (trace_free, _trace_v1):
            stamp = np.full(rows * cols, -1, np.int32)
            out = np.empty(rows * cols, np.int32)
            n = fn(pts, origins, cls, t, ox, oy, 1 / grid.resolution, rows, cols, stamp, 1, out)
            cells.append(out[:n].copy())
        assert len(cells[0]) > 0
        assert len(np.unique(cells[0])) == len(cells[0])  # each cell once
        np.testing.assert_array_equal(np.sort(cells[0]), np.sort(cells[1]))


def test_integrate_builds_the_first_versions_map(monkeypatch: pytest.MonkeyPatch) -> None:
    """Whole maps, scan after scan: log-odds and elevation layers bit-identical."""
    grids = []
    for kernels in ((classify_points, trace_free), (_classify_v1, _trace_v1)):
        monkeypatch.setattr(occupancy, "classify_points", kernels[0])
        monkeypatch.setattr(occupancy, "trace_free", kernels[1])
        grid = OccupancyGrid(MappingConfig(bounds=(-12.0, -9.0, 12.0, 9.0)))
        for pts, no_ret, origins in SCANS:
            grid.integrate(pts, origins, no_return=no_ret)
        grids.append(grid)
    new, old = grids
    np.testing.assert_array_equal(new.log_odds, old.log_odds)
    np.testing.assert_array_equal(new.ground_height(), old.ground_height())
    assert (new.state() != -1).mean() > 0.3


def test_integrate_keeps_the_classes_a_fresh_classify_gives() -> None:
    grid = OccupancyGrid(MappingConfig(bounds=(-12.0, -9.0, 12.0, 9.0)))
    assert grid.last_classes is None
    for pts, _, origins in SCANS:
        grid.integrate(pts, origins)
        np.testing.assert_array_equal(grid.last_classes, grid.classify(pts, origins))


def test_planner_obstacles_are_the_mappers_classes() -> None:
    """NavDriver.scan_xy reads Perception.mapped: beyond the near band its points are exactly
    the window's points a fresh classify calls obstacles (the obstacle memory, which adds
    earlier scans' points, is off)."""
    model = RobotModelConfig.model_validate(yaml.safe_load(JACKAL_YAML.read_text()))
    driver = NavDriver(NavConfig(obstacle_memory_s=0.0), model)
    grid = OccupancyGrid(MappingConfig(bounds=(-12.0, -9.0, 12.0, 9.0)))
    pts, _, origins = SCANS[1]
    pose = np.eye(4)
    pose[:3, 3] = origins[0] - np.array([0.0, 0.0, 0.3])
    grid.integrate(pts, origins[0])
    mapped = MappedScan(pts - pose[:3, 3], pts, origins[0], grid.last_classes)
    per = SimpleNamespace(mapped=mapped, grid=grid)
    xy = driver.scan_xy(Observation(0.0, object(), None, None, per))

    r = np.hypot(*(pts - pose[:3, 3])[:, :2].T)
    fresh = grid.classify(pts, origins[0]) == PointClass.OBSTACLE
    want = pts[fresh & (r >= driver.near_band_m) & (r < driver.navigator.local.window_radius)]
    far = np.hypot(*(xy - pose[:2, 3]).T) >= driver.near_band_m
    assert len(want) > 10
    np.testing.assert_array_equal(xy[far], want[:, :2])
    assert driver.scan_xy(Observation(0.0, None, None, None, per)).shape == (0, 2)


def test_trace_matches_first_version_through_cell_corners() -> None:
    """Ties: a sensor on a cell corner, beams along the axes and diagonals and on rational
    slopes, so crossings coincide exactly; many beams so that the jumps happen."""
    grid = OccupancyGrid(MappingConfig(bounds=(-12.0, -9.0, 12.0, 9.0)))
    rows, cols = grid.shape
    ox, oy = grid.origin
    steps = np.array([[1, 0], [1, 1], [2, 1], [3, 1], [3, 2], [0, 1]], dtype=float)
    dirs = np.concatenate([steps * sx for sx in ([1, 1], [-1, 1], [-1, -1], [1, -1])])
    lengths = np.linspace(0.05, 8.0, 160)
    ends = dirs[:, None, :] / np.hypot(*dirs.T)[:, None, None] * lengths[None, :, None]
    # Dense beams all round, 6 m long, so the seed covers the first metres and the tie beams
    # jump (one in eight of the tie beams is itself a seed beam)
    az = np.linspace(-np.pi, np.pi, 3600, endpoint=False)
    around = 6.0 * np.c_[np.cos(az), np.sin(az)]
    ends = np.concatenate([around, ends.reshape(-1, 2)])
    pts = np.c_[ends, np.zeros(len(ends))]
    origins = np.zeros((1, 3))
    cls = np.full(len(pts), PointClass.GROUND, np.uint8)
    cls[::3] = PointClass.OBSTACLE
    t = np.ones(len(pts))
    cells = []
    for fn in (trace_free, _trace_v1):
        stamp = np.full(rows * cols, -1, np.int32)
        out = np.empty(rows * cols, np.int32)
        n = fn(pts, origins, cls, t, ox, oy, 1 / grid.resolution, rows, cols, stamp, 1, out)
        cells.append(np.sort(out[:n]))
    np.testing.assert_array_equal(cells[0], cells[1])
