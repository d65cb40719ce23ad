"""Traversability: slope from a local plane fit on the elevation, steps from the fused edges.

Slope: a least-squares plane z = a x + b y + c through the known elevation samples (at their
measured centroids, see ``elevation``) in a square window around each cell (box sums of x, y,
z and their products, so the whole grid costs nine box filters). The fit is rejected when it
has too few cells or when they lie nearly on a line (the smallest eigenvalue of their xy
covariance is the test): a single lidar ring crossing the window says nothing about the slope
across it. A plane fit over the window, rather than neighbour differences, averages the noise of
the cells and has the baseline of several rings; neighbour differences within one ring are
dominated by range noise moving points along the beam, which reads as the beam's own slope.

Step: per edge (``elevation``: height differences measured within one scan, so the drift of
the pose estimate between scans cancels), moved from its centroids to the cell centres along
the local plane (``dz - g . (s - nominal)``); on a 20-degree slope that is 0.036 m at 0.1 m
cells, so steps and slopes do not mix up below the robot's limits. An edge counts once
``step_min_votes`` scans measured it; its rise is charged to the higher cell only, the one the
robot cannot climb onto, so a single bad cell flags one cell, and a real step edge becomes a
one-cell line, not a two-cell wall. Edges touching an occupied cell are left out: that boundary
is already an obstacle, and ground next to a face (noise-displaced face points) would otherwise
make it one cell thicker.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter

from robot_agent.mapping.elevation import EDGE_X, EDGE_Y

UNKNOWN = -1
NOT_TRAVERSABLE = 0
TRAVERSABLE = 1


def edge_mask(edge_n: np.ndarray, blocked: np.ndarray, *, min_votes: int) -> np.ndarray:
    """(2, rows, cols) bool: edges with ``min_votes`` scans and neither cell ``blocked``."""
    ok = edge_n >= max(min_votes, 1)
    ok[EDGE_X, :, :-1] &= ~blocked[:, :-1] & ~blocked[:, 1:]
    ok[EDGE_X, :, -1] = False
    ok[EDGE_Y, :-1, :] &= ~blocked[:-1, :] & ~blocked[1:, :]
    ok[EDGE_Y, -1, :] = False
    return ok


def plane_gradient(
    elevation: np.ndarray,
    offset_x: np.ndarray,
    offset_y: np.ndarray,
    *,
    resolution: float,
    half_window: int,
    min_cells: int,
    min_spread: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Ground gradient (dz/dx, dz/dy) per cell from a window plane fit; NaN where not estimable.

    ``elevation`` is NaN where unknown; each known cell's sample sits at its centre plus
    ``offset_x/y`` (metres, the measured centroid).
    """
    gx = np.full(elevation.shape, np.nan, dtype=np.float32)
    gy = np.full(elevation.shape, np.nan, dtype=np.float32)
    known = np.isfinite(elevation)
    if not known.any():
        return gx, gy
    # Work on the bounding box of known cells plus the window
    rr, cc = np.nonzero(known)
    r0, r1 = max(rr.min() - half_window, 0), min(rr.max() + half_window + 1, elevation.shape[0])
    c0, c1 = max(cc.min() - half_window, 0), min(cc.max() + half_window + 1, elevation.shape[1])
    k = known[r0:r1, c0:c1]
    w = k.astype(np.float64)
    z = np.where(k, elevation[r0:r1, c0:c1], 0.0).astype(np.float64)
    # Sample positions in cells, relative to the box corner
    y, x = np.mgrid[0 : r1 - r0, 0 : c1 - c0].astype(np.float64)
    x = np.where(k, x + offset_x[r0:r1, c0:c1] / resolution, 0.0)
    y = np.where(k, y + offset_y[r0:r1, c0:c1] / resolution, 0.0)

    # Window sums (as means; the common factor cancels) of the fit's moments
    size = 2 * half_window + 1

    def box(a: np.ndarray) -> np.ndarray:
        return uniform_filter(a, size=size, mode="constant", cval=0.0)

    n = box(w)
    sx, sy, sz = box(x), box(y), box(z)
    sxx, sxy, syy = box(x * x), box(x * y), box(y * y)
    sxz, syz = box(x * z), box(y * z)
    with np.errstate(invalid="ignore", divide="ignore"):
        cxx = sxx - sx * sx / n
        cxy = sxy - sx * sy / n
        cyy = syy - sy * sy / n
        cxz = sxz - sx * sz / n
        cyz = syz - sy * sz / n
        # Reject fits on too few cells or on (nearly) one line
        tr, det = cxx + cyy, cxx * cyy - cxy * cxy
        lam_min = 0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4 * det, 0.0))) / n
        ok = (n * size * size >= min_cells - 0.5) & (lam_min >= min_spread)
        a = (cyy * cxz - cxy * cyz) / det / resolution
        b = (cxx * cyz - cxy * cxz) / det / resolution
    gx[r0:r1, c0:c1] = np.where(ok, a, np.nan)
    gy[r0:r1, c0:c1] = np.where(ok, b, np.nan)
    return gx, gy


def slope_deg(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan(np.hypot(gx, gy))).astype(np.float32)


def centre_heights(
    elevation: np.ndarray,
    offset_x: np.ndarray,
    offset_y: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
) -> np.ndarray:
    """Heights moved from the measured centroids to the cell centres along the local plane.

    Without a gradient estimate the centroid height is used as is (the correction is at most
    half a cell times the gradient).
    """
    corr = np.nan_to_num(gx) * offset_x + np.nan_to_num(gy) * offset_y
    return (elevation - corr).astype(np.float32)


def step_onto(
    use: np.ndarray,
    edge_dz: np.ndarray,
    edge_sx: np.ndarray,
    edge_sy: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    *,
    resolution: float,
) -> np.ndarray:
    """(rows, cols) float32: the largest rise onto each cell over its ``use``d edges, NaN
    without one (0 when every such edge falls towards the cell)."""
    step = np.full(gx.shape, np.nan, dtype=np.float32)
    g_x, g_y = np.nan_to_num(gx), np.nan_to_num(gy)
    for k, (nominal_x, nominal_y) in ((EDGE_X, (resolution, 0.0)), (EDGE_Y, (0.0, resolution))):
        # The edge's gradient: the mean of its two cells'
        if k == EDGE_X:
            ex = 0.5 * (g_x[:, :-1] + g_x[:, 1:])
            ey = 0.5 * (g_y[:, :-1] + g_y[:, 1:])
            sl_a, sl_b = (slice(None), slice(None, -1)), (slice(None), slice(1, None))
        else:
            ex = 0.5 * (g_x[:-1, :] + g_x[1:, :])
            ey = 0.5 * (g_y[:-1, :] + g_y[1:, :])
            sl_a, sl_b = (slice(None, -1), slice(None)), (slice(1, None), slice(None))
        u = use[k][sl_a]
        d = (
            edge_dz[k][sl_a]
            - ex * (edge_sx[k][sl_a] - nominal_x)
            - ey * (edge_sy[k][sl_a] - nominal_y)
        )
        # A rise (d > 0) is onto the second cell, a fall onto the first
        onto_b = np.where(u, np.maximum(d, 0.0), np.nan).astype(np.float32)
        onto_a = np.where(u, np.maximum(-d, 0.0), np.nan).astype(np.float32)
        step[sl_b] = np.fmax(step[sl_b], onto_b)
        step[sl_a] = np.fmax(step[sl_a], onto_a)
    return step


def traversability(
    state: np.ndarray,
    slope_deg: np.ndarray,
    step_m: np.ndarray,
    *,
    max_slope_deg: float,
    max_step_m: float,
) -> np.ndarray:
    """Tri-state int8: -1 unknown, 0 not traversable, 1 traversable.

    0: occupied, or slope / step above the robot's limits where they are known.
    1: free and not flagged (a free cell without a slope estimate counts: beams passed just
       above it, and the robot's own surroundings are seen only from a distance).
    -1: neither (unknown occupancy and no flag).
    """
    out = np.full(state.shape, UNKNOWN, dtype=np.int8)
    out[state == 0] = TRAVERSABLE
    with np.errstate(invalid="ignore"):
        flagged = (slope_deg > max_slope_deg) | (step_m > max_step_m)
    out[flagged] = NOT_TRAVERSABLE
    out[state == 1] = NOT_TRAVERSABLE
    return out
