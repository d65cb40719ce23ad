"""2-D beam tracing on the grid (Amanatides-Woo voxel traversal), deduplicated per scan.

Every cell a beam crosses is recorded once per scan: a cell's ``stamp`` holds the id of the last
scan that recorded it, so the hundred beams of a scan that cross the cell next to the robot add
one miss, not a hundred (OctoMap's free-set semantics). The recorded cells are appended to a
flat index buffer, so applying the update afterwards touches only those cells.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robot_agent.mapping.ground import PointClass

_IGNORED = np.uint8(PointClass.IGNORED)
_OBSTACLE = np.uint8(PointClass.OBSTACLE)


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
    per_point = origins.shape[0] > 1
    n_out = 0
    for i in range(pts.shape[0]):
        t = t_free[i]
        if cls[i] == _IGNORED or t <= 0.0:
            continue
        o = i if per_point else 0
        sx = (origins[o, 0] - origin_x) * inv_res
        sy = (origins[o, 1] - origin_y) * inv_res
        ex = sx + t * ((pts[i, 0] - origin_x) * inv_res - sx)
        ey = sy + t * ((pts[i, 1] - origin_y) * inv_res - sy)
        include_end = cls[i] != _OBSTACLE or t < 1.0
        n_out = _traverse(sx, sy, ex, ey, include_end, rows, cols, stamp, scan_id, out, n_out)
    return n_out
