"""2-D beam tracing on the grid (Amanatides-Woo voxel traversal), deduplicated per scan.

Every cell a beam crosses is recorded once per scan: a cell's ``stamp`` holds the id of the last
scan that recorded it, so the hundred beams of a scan that cross the cell next to the robot add
one miss, not a hundred (OctoMap's free-set semantics). The recorded cells are appended to a
flat index buffer, so applying the update afterwards touches only those cells.

Most of the walking is wasted: 96 % of a VLP-16 scan's cell visits land on a cell an earlier
beam of the scan recorded, 83 % before the beam records anything new, in the stretch near the
sensor that every beam crosses. With one origin for the scan, ``trace_free`` therefore walks a
seed of every ``SEED_STRIDE``-th beam in full, measures per wedge of directions how far from the
sensor every cell is already recorded (``_coverage``), and lets the other beams jump over that
stretch: the jump replays the walk's own border crossings (the same float sums, without
visiting cells), so a beam resumes in exactly the state its full walk would reach, and every
cell it skips is one the seed recorded. The recorded set is the full walk's, bit for bit; only
the order of the buffer differs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robot_agent.mapping.ground import PointClass

_IGNORED = np.uint8(PointClass.IGNORED)
_OBSTACLE = np.uint8(PointClass.OBSTACLE)

SEED_STRIDE = 8  # beams walked in full before the coverage is measured: one in this many
WEDGES = 1024  # wedges of directions the coverage is kept for
COVER_RADIUS_CELLS = 48  # how far out coverage is looked for
_NEAR_CELLS = 1.5  # cells this close to the origin count for every wedge
_SPAN_MARGIN = 1e-6  # widening of a cell's span of pseudo-angles (float error is ~1e-12)
_REACH_MARGIN = 1e-3  # cells: a beam jumps to this short of the covered reach


@njit(cache=True)
def _traverse(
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
    reach: float,
) -> int:
    """Record the cells from (sx, sy) to (ex, ey), in cell units; returns the new count.

    ``reach``: every cell this beam can cross closer than this to (sx, sy) is recorded already
    (0: nothing known); the walk jumps over that stretch.
    """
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
    if not (0 <= ix < cols and 0 <= iy < rows):
        return _traverse_outside(
            ix, iy, stx, sty, tmx, tmy, tdx, tdy, visits, rows, cols, stamp, scan_id, out, n_out
        )
    # The walk is monotone on each axis, so once it leaves the grid it never comes back: count
    # down the steps left to each border instead of testing the cell against all four
    x_left = cols - 1 - ix if stx > 0 else (ix if stx < 0 else visits)
    y_left = rows - 1 - iy if sty > 0 else (iy if sty < 0 else visits)
    length = np.sqrt(dx * dx + dy * dy)
    if reach > _NEAR_CELLS and length > 0.0:
        # Jump over the covered stretch: take every border crossing before it, as the walk
        # would (its crossings are the increasing sums below, taken in merged order)
        t_reach = (reach - _REACH_MARGIN) / length
        if t_reach > 1.0 + _REACH_MARGIN:
            return n_out  # the whole beam lies in the covered stretch (with 0.1 % to spare)
        kx = 0
        ky = 0
        while True:  # both sums in one loop, so their additions overlap
            more_x = tmx < t_reach
            more_y = tmy < t_reach
            if not (more_x or more_y):
                break
            if more_x:
                tmx += tdx
                kx += 1
            if more_y:
                tmy += tdy
                ky += 1
        if kx + ky >= visits - 1:
            return n_out  # every cell it visits is entered before the reach
        x_left -= kx
        y_left -= ky
        if x_left < 0 or y_left < 0:
            return n_out  # cannot happen (the coverage ends at the border); guards the buffer
        ix += stx * kx
        iy += sty * ky
        visits -= kx + ky
    c = iy * cols + ix
    dcy = sty * cols
    for _ in range(visits):
        # Record the current cell once per scan
        if stamp[c] != scan_id:
            stamp[c] = scan_id
            out[n_out] = c
            n_out += 1
        # Step across the nearer border; stop where the beam leaves the grid
        if tmx < tmy:
            tmx += tdx
            c += stx
            x_left -= 1
            if x_left < 0:
                break
        else:
            tmy += tdy
            c += dcy
            y_left -= 1
            if y_left < 0:
                break
    return n_out


@njit(cache=True)
def _traverse_outside(
    ix: int,
    iy: int,
    stx: int,
    sty: int,
    tmx: float,
    tmy: float,
    tdx: float,
    tdy: float,
    visits: int,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    out: np.ndarray,
    n_out: int,
) -> int:
    """The walk of ``_traverse`` for a beam that starts outside the grid (a fixed grid the
    robot has left): every cell tested, since the beam may enter later."""
    for _ in range(visits):
        if 0 <= ix < cols and 0 <= iy < rows:
            c = iy * cols + ix
            if stamp[c] != scan_id:
                stamp[c] = scan_id
                out[n_out] = c
                n_out += 1
        if tmx < tmy:
            tmx += tdx
            ix += stx
        else:
            tmy += tdy
            iy += sty
    return n_out


@njit(cache=True)
def _pseudo_angle(dx: float, dy: float) -> float:
    """A stand-in for the angle of (dx, dy), increasing with it over [0, 4) from the +x axis
    (the "diamond angle"): one division instead of an atan2."""
    if dy >= 0.0:
        if dx >= 0.0:
            s = dx + dy
            return dy / s if s > 0.0 else 0.0
        return 1.0 - dx / (dy - dx)
    if dx < 0.0:
        return 2.0 - dy / (-dx - dy)
    return 3.0 + dx / (dx - dy)


@njit(cache=True)
def _lower_reach(reach: np.ndarray, lo: float, hi: float, d: float) -> None:
    """reach[w] = min(reach[w], d) for the wedges of pseudo-angles lo..hi (may wrap past 0 or 4)."""
    wedges = reach.shape[0]
    scale = wedges / 4.0
    a = int(np.floor((lo - _SPAN_MARGIN) * scale))
    b = int(np.floor((hi + _SPAN_MARGIN) * scale))
    for w in range(a, b + 1):
        k = w % wedges
        if reach[k] > d:
            reach[k] = d


@njit(cache=True)
def _coverage(
    sx: float,
    sy: float,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    radius: int,
    wedges: int,
) -> np.ndarray:
    """(wedges,) distance from (sx, sy), in cells, up to which every cell of the wedge of
    directions is recorded in this scan. A cell not recorded (or outside the grid) bounds the
    wedges it spans at its nearest point; the wedges are uniform in ``_pseudo_angle``."""
    reach = np.full(wedges, float(radius))
    ix0 = int(np.floor(sx))
    iy0 = int(np.floor(sy))
    for iy in range(iy0 - radius, iy0 + radius + 1):
        for ix in range(ix0 - radius, ix0 + radius + 1):
            if 0 <= ix < cols and 0 <= iy < rows and stamp[iy * cols + ix] == scan_id:
                continue
            # Nearest point of the cell
            x0, x1 = ix - sx, ix + 1.0 - sx
            y0, y1 = iy - sy, iy + 1.0 - sy
            nx = 0.0 if x0 <= 0.0 <= x1 else min(abs(x0), abs(x1))
            ny = 0.0 if y0 <= 0.0 <= y1 else min(abs(y0), abs(y1))
            d = np.sqrt(nx * nx + ny * ny)
            if d >= radius:
                continue
            if d < _NEAR_CELLS:  # next to the origin a cell's directions are ill-defined
                for w in range(wedges):
                    if reach[w] > d:
                        reach[w] = d
                continue
            # Span of directions from the corners (a cell this far spans less than 90 degrees)
            p0 = _pseudo_angle(x0, y0)
            p1 = _pseudo_angle(x1, y0)
            p2 = _pseudo_angle(x0, y1)
            p3 = _pseudo_angle(x1, y1)
            lo = min(min(p0, p1), min(p2, p3))
            hi = max(max(p0, p1), max(p2, p3))
            if hi - lo > 2.0:
                # Across the +x axis, where the pseudo-angle wraps from 4 to 0: the span runs
                # from the smallest corner above 2, less 4, to the largest below 2
                lo, hi = 4.0, 0.0
                for p in (p0, p1, p2, p3):
                    if p >= 2.0:
                        lo = min(lo, p)
                    else:
                        hi = max(hi, p)
                lo -= 4.0
            _lower_reach(reach, lo, hi, d)
    return reach


@njit(cache=True)
def _beam(
    i: int,
    pts: np.ndarray,
    origins: np.ndarray,
    cls: np.ndarray,
    t_free: np.ndarray,
    origin_x: float,
    origin_y: float,
    inv_res: float,
) -> tuple[float, float, float, float, bool]:
    """Beam i's free part in cell units: start, end, and whether its end cell is included."""
    o = i if origins.shape[0] > 1 else 0
    t = t_free[i]
    sx = (origins[o, 0] - origin_x) * inv_res
    sy = (origins[o, 1] - origin_y) * inv_res
    ex = sx + t * ((pts[i, 0] - origin_x) * inv_res - sx)
    ey = sy + t * ((pts[i, 1] - origin_y) * inv_res - sy)
    return sx, sy, ex, ey, cls[i] != _OBSTACLE or t < 1.0


@njit(cache=True)
def trace_free(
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
    n = pts.shape[0]
    sx0 = (origins[0, 0] - origin_x) * inv_res
    sy0 = (origins[0, 1] - origin_y) * inv_res
    # One origin for the scan, in the grid: the jumps apply
    one_origin = origins.shape[0] == 1 and 0.0 <= sx0 < cols and 0.0 <= sy0 < rows
    stride = SEED_STRIDE if one_origin else 1
    n_out = 0
    # Seed: one beam in ``stride`` walked in full (every beam when the jumps do not apply)
    for i in range(0, n, stride):
        if cls[i] == _IGNORED or t_free[i] <= 0.0:
            continue
        sx, sy, ex, ey, include_end = _beam(i, pts, origins, cls, t_free, origin_x, origin_y,
                                            inv_res)  # fmt: skip
        n_out = _traverse(sx, sy, ex, ey, include_end, rows, cols, stamp, scan_id, out, n_out,
                          0.0)  # fmt: skip
    if not one_origin:
        return n_out
    # How far out the seed recorded every cell, per wedge of directions
    reach = _coverage(sx0, sy0, rows, cols, stamp, scan_id, COVER_RADIUS_CELLS, WEDGES)
    # The other beams, each jumping over its wedge's covered stretch
    scale = WEDGES / 4.0
    for i in range(n):
        if i % stride == 0 or cls[i] == _IGNORED or t_free[i] <= 0.0:
            continue
        sx, sy, ex, ey, include_end = _beam(i, pts, origins, cls, t_free, origin_x, origin_y,
                                            inv_res)  # fmt: skip
        dx, dy = ex - sx, ey - sy
        r = reach[min(int(_pseudo_angle(dx, dy) * scale), WEDGES - 1)]
        # A beam that ends inside its covered stretch has nothing new to record
        if r > _NEAR_CELLS and (dx * dx + dy * dy) * (1.0 + 1e-9) < (r - _REACH_MARGIN) ** 2:
            continue
        n_out = _traverse(sx, sy, ex, ey, include_end, rows, cols, stamp, scan_id, out, n_out,
                          r)  # fmt: skip
    return n_out


@njit(cache=True)
def trace_from(
    origin_x: float,
    origin_y: float,
    ends: np.ndarray,
    grid_x: float,
    grid_y: float,
    inv_res: float,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    out: np.ndarray,
    n_out: int,
) -> int:
    """Record the cells from one map-frame origin to each of ``ends`` (M, 2), end cells
    included, after the ``n_out`` cells ``out`` holds; returns the new count (the virtual beams
    of ``gapfill``, in the scan ``scan_id`` whose beams ``trace_free`` recorded)."""
    sx = (origin_x - grid_x) * inv_res
    sy = (origin_y - grid_y) * inv_res
    for k in range(ends.shape[0]):
        ex = (ends[k, 0] - grid_x) * inv_res
        ey = (ends[k, 1] - grid_y) * inv_res
        n_out = _traverse(sx, sy, ex, ey, True, rows, cols, stamp, scan_id, out, n_out, 0.0)
    return n_out
