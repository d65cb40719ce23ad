"""Per-cell ground elevation from ground-classified points, fused scan by scan.

Each scan contributes the centroid of its ground points in a cell (one vote per scan, like
the occupancy update): the mean height and where in the cell it was measured. The lidar rings
cross a cell at a few places only, so on a slope the mean height alone is biased by up to half a
cell times the gradient (1.8 cm per cell at 20 degrees, doubling in neighbour differences); the
centroid offset lets the traversability layer fit planes and compare heights at the true
positions. Votes are fused by a running mean whose memory is capped at
``max_count`` scans, so the estimate averages out range noise and small pose errors yet keeps
adapting. Two outlier rules make it robust to the classifier's known mistakes:

- a vote lower than the estimate by more than ``max_step`` replaces it: the old value was
  probably an obstacle top or a teammate taken for ground (ground cannot be seen below itself);
- a vote higher by more than ``max_step`` is dropped: probably the bottom of an obstacle face.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robot_agent.mapping.ground import PointClass

_GROUND = np.uint8(PointClass.GROUND)


@njit(cache=True)
def update_elevation(
    pts: np.ndarray,
    origins: np.ndarray,
    cls: np.ndarray,
    max_range: float,
    origin_x: float,
    origin_y: float,
    inv_res: float,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    scratch_sum: np.ndarray,
    scratch_n: np.ndarray,
    touched: np.ndarray,
    elevation: np.ndarray,
    offset_x: np.ndarray,
    offset_y: np.ndarray,
    count: np.ndarray,
    max_count: int,
    max_step: float,
) -> int:
    """Fuse this scan's ground points into the flat layers; returns the cells updated.

    ``elevation`` is the fused mean height, ``offset_x/y`` the fused centroid offset from the
    cell centre (metres), ``count`` the scans fused; ``scratch_sum`` is (rows * cols, 3).
    """
    per_point = origins.shape[0] > 1
    n_touched = 0
    r2max = max_range * max_range
    # Sum the ground heights per cell for this scan
    for i in range(pts.shape[0]):
        if cls[i] != _GROUND:
            continue
        o = i if per_point else 0
        dx = pts[i, 0] - origins[o, 0]
        dy = pts[i, 1] - origins[o, 1]
        if dx * dx + dy * dy > r2max:
            continue
        ix = int(np.floor((pts[i, 0] - origin_x) * inv_res))
        iy = int(np.floor((pts[i, 1] - origin_y) * inv_res))
        if not (0 <= ix < cols and 0 <= iy < rows):
            continue
        c = iy * cols + ix
        if stamp[c] != scan_id:
            stamp[c] = scan_id
            scratch_sum[c, 0] = 0.0
            scratch_sum[c, 1] = 0.0
            scratch_sum[c, 2] = 0.0
            scratch_n[c] = 0
            touched[n_touched] = c
            n_touched += 1
        scratch_sum[c, 0] += pts[i, 0] - (origin_x + (ix + 0.5) / inv_res)
        scratch_sum[c, 1] += pts[i, 1] - (origin_y + (iy + 0.5) / inv_res)
        scratch_sum[c, 2] += pts[i, 2]
        scratch_n[c] += 1
    # Fuse one vote per touched cell
    for k in range(n_touched):
        c = touched[k]
        npts = scratch_n[c]
        vx = scratch_sum[c, 0] / npts
        vy = scratch_sum[c, 1] / npts
        vote = scratch_sum[c, 2] / npts
        m = count[c]
        e = elevation[c]
        if m == 0 or vote < e - max_step:
            elevation[c] = vote
            offset_x[c] = vx
            offset_y[c] = vy
            count[c] = 1
        elif vote <= e + max_step:
            m = min(m + 1, max_count)
            elevation[c] = e + (vote - e) / m
            offset_x[c] += (vx - offset_x[c]) / m
            offset_y[c] += (vy - offset_y[c]) / m
            count[c] = m
    return n_touched
