"""Per-cell ground elevation and per-edge height steps from ground points, fused scan by scan.

Each scan contributes, per cell, the centroid of its ground points (one vote per scan, like the
occupancy update): the mean height and where in the cell it was measured. The lidar rings cross a
cell at a few places only, so on a slope the mean height alone is biased by up to half a cell
times the gradient; the centroid lets the traversability layer compare heights at the true
positions.

Two layers are fused from the votes:

**Edges** (what traversability uses). For every pair of 4-neighbour cells that both got a vote in
the same scan, the height difference and the offset between their centroids. Differences within
one scan come from one sensor pose, so the slow drift of the SLAM estimate in z, roll and pitch
(lidar odometry has little to hold them: some 15 cm and 1 degree over 40 s in clutter)
cancels out, whereas heights fused from different scans disagree by that drift: cells seen
from 8 m at one moment and from 1 m a little later form phantom steps wherever they meet. Edges
are fused by a running mean capped at ``max_count`` scans, with the vote count kept so that the
traversability layer can demand several scans before an edge counts as a step.

**Long edges** (what slopes use): the same for cells ``slope_k`` apart. Neighbour differences
cannot give a slope: where range noise splits the points of one ring across a cell boundary, the
two centroids differ along the beam and their difference reads as the beam's own slope (a
10-degree ramp read as 2 degrees). Over three cells the split is small against the baseline.

**Elevation** (absolute heights, for ``ground_height`` and export). A running mean with the same
cap, robust to the classifier's mistakes and to drift by a second hypothesis: a vote that
disagrees with the estimate by more than ``max_step`` goes to a candidate, and the candidate
replaces the estimate once ``switch_votes`` consistent votes back it; a consistent vote for the
estimate takes one back from the candidate. A single noisy or misclassified vote (an obstacle's
top, the bottom of a face) thus never decides a cell, and a cell whose estimate is wrong still
recovers, whichever side the truth is on.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robot_agent.mapping.ground import PointClass

_GROUND = np.uint8(PointClass.GROUND)

EDGE_X = 0  # edge from cell (r, c) to (r, c + 1)
EDGE_Y = 1  # edge from cell (r, c) to (r + 1, c)


@njit(cache=True)
def _fuse_edge(
    k: int,
    c: int,
    dz: float,
    sx: float,
    sy: float,
    edge_n: np.ndarray,
    edge_dz: np.ndarray,
    edge_sx: np.ndarray,
    edge_sy: np.ndarray,
    max_count: int,
) -> None:
    """Running mean (memory ``max_count``) of one edge's height difference and centroid offset."""
    m = min(int(edge_n[k, c]) + 1, max_count)
    edge_dz[k, c] += (dz - edge_dz[k, c]) / m
    edge_sx[k, c] += (sx - edge_sx[k, c]) / m
    edge_sy[k, c] += (sy - edge_sy[k, c]) / m
    edge_n[k, c] = m


@njit(cache=True)
def _fuse_pairs(
    touched: np.ndarray,
    n_touched: int,
    votes: np.ndarray,
    stamp: np.ndarray,
    scan_id: int,
    rows: int,
    cols: int,
    res: float,
    k: int,
    edge_n: np.ndarray,
    edge_dz: np.ndarray,
    edge_sx: np.ndarray,
    edge_sy: np.ndarray,
    max_count: int,
) -> None:
    """Fuse the pairs (cell, cell k away at +x / +y) that both voted in this scan."""
    for t in range(n_touched):
        c = touched[t]
        ix = c % cols
        iy = c // cols
        if ix + k < cols and stamp[c + k] == scan_id:
            nb = c + k
            _fuse_edge(
                EDGE_X, c, votes[nb, 2] - votes[c, 2],
                k * res + votes[nb, 0] - votes[c, 0], votes[nb, 1] - votes[c, 1],
                edge_n, edge_dz, edge_sx, edge_sy, max_count,
            )  # fmt: skip
        if iy + k < rows and stamp[c + k * cols] == scan_id:
            nb = c + k * cols
            _fuse_edge(
                EDGE_Y, c, votes[nb, 2] - votes[c, 2],
                votes[nb, 0] - votes[c, 0], k * res + votes[nb, 1] - votes[c, 1],
                edge_n, edge_dz, edge_sx, edge_sy, max_count,
            )  # fmt: skip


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
    cand_elevation: np.ndarray,
    cand_count: np.ndarray,
    edge_n: np.ndarray,
    edge_dz: np.ndarray,
    edge_sx: np.ndarray,
    edge_sy: np.ndarray,
    long_n: np.ndarray,
    long_dz: np.ndarray,
    long_sx: np.ndarray,
    long_sy: np.ndarray,
    slope_k: int,
    max_count: int,
    max_step: float,
    switch_votes: int,
) -> int:
    """Fuse this scan's ground points into the flat layers; returns the cells updated.

    ``elevation`` is the fused mean height, ``offset_x/y`` the fused centroid offset from the
    cell centre (metres), ``count`` the scans fused, ``cand_*`` the competing hypothesis;
    ``edge_*`` are (2, rows * cols): [EDGE_X] to the cell at +x, [EDGE_Y] to the cell at +y,
    with the mean height difference (neighbour minus cell) and centroid offset (metres);
    ``long_*`` the same to the cells ``slope_k`` away. ``scratch_sum`` is (rows * cols, 3).
    """
    per_point = origins.shape[0] > 1
    n_touched = 0
    r2max = max_range * max_range
    res = 1.0 / inv_res
    # Sum the ground points per cell for this scan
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
        scratch_sum[c, 0] += pts[i, 0] - (origin_x + (ix + 0.5) * res)
        scratch_sum[c, 1] += pts[i, 1] - (origin_y + (iy + 0.5) * res)
        scratch_sum[c, 2] += pts[i, 2]
        scratch_n[c] += 1
    # Turn the sums into this scan's votes (centroid offset, mean height)
    for k in range(n_touched):
        c = touched[k]
        npts = scratch_n[c]
        scratch_sum[c, 0] /= npts
        scratch_sum[c, 1] /= npts
        scratch_sum[c, 2] /= npts
    # Pairs of cells voted in this same scan (one pose: drift cancels): neighbours for the
    # steps, cells ``slope_k`` apart for the slopes
    _fuse_pairs(
        touched, n_touched, scratch_sum, stamp, scan_id, rows, cols, res, 1,
        edge_n, edge_dz, edge_sx, edge_sy, max_count,
    )  # fmt: skip
    _fuse_pairs(
        touched, n_touched, scratch_sum, stamp, scan_id, rows, cols, res, slope_k,
        long_n, long_dz, long_sx, long_sy, max_count,
    )  # fmt: skip
    # Fuse one vote per touched cell into the elevation, or into its candidate
    for k in range(n_touched):
        c = touched[k]
        vx = scratch_sum[c, 0]
        vy = scratch_sum[c, 1]
        vote = scratch_sum[c, 2]
        m = count[c]
        e = elevation[c]
        if m == 0:
            elevation[c] = vote
            offset_x[c] = vx
            offset_y[c] = vy
            count[c] = 1
            cand_count[c] = 0
        elif abs(vote - e) <= max_step:
            m = min(m + 1, max_count)
            elevation[c] = e + (vote - e) / m
            offset_x[c] += (vx - offset_x[c]) / m
            offset_y[c] += (vy - offset_y[c]) / m
            count[c] = m
            if cand_count[c] > 0:
                cand_count[c] -= 1
        else:
            mc = cand_count[c]
            if mc == 0 or abs(vote - cand_elevation[c]) > max_step:
                cand_elevation[c] = vote
                mc = 1
            else:
                mc += 1
                cand_elevation[c] += (vote - cand_elevation[c]) / mc
            if mc >= switch_votes:
                # The candidate has the evidence now: it becomes the estimate
                elevation[c] = cand_elevation[c]
                offset_x[c] = vx
                offset_y[c] = vy
                count[c] = mc
                mc = 0
            cand_count[c] = mc
    return n_touched
