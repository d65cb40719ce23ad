"""Traversability from the elevation layer: slope from a local plane fit, steps from neighbours.

Slope: a least-squares plane z = a x + b y + c through the known elevation samples (at their
measured centroids, see ``elevation``) in a square window around each cell (box sums of x, y,
z and their products, so the whole grid costs nine box filters). The fit is rejected when it
has too few cells or when they lie nearly on a line (the smallest eigenvalue of their xy
covariance is the test): a single lidar ring crossing the window says nothing about the slope
across it. A plane fit, rather than a finite difference, averages the noise of the elevation
cells, which a 2-cell difference would turn into several degrees.

Step: the largest height difference to a 4-neighbour, both known, after moving each sample from
its centroid to its cell centre along the local plane. On a 20-degree slope that is 0.036 m at
0.1 m cells, so steps and slopes do not mix up below the robot's limits.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter

UNKNOWN = -1
NOT_TRAVERSABLE = 0
TRAVERSABLE = 1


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

    Without a gradient estimate the centroid height is used as is; the correction is at most
    half a cell times the gradient, so a bad gradient next to a real step cannot hide it.
    """
    corr = np.nan_to_num(gx) * offset_x + np.nan_to_num(gy) * offset_y
    return (elevation - corr).astype(np.float32)


def max_step_m(heights: np.ndarray) -> np.ndarray:
    """Largest |height difference| to a known 4-neighbour; NaN without one."""
    step = np.full(heights.shape, np.nan, dtype=np.float32)
    dx = np.abs(heights[:, 1:] - heights[:, :-1])
    dy = np.abs(heights[1:, :] - heights[:-1, :])
    # fmax ignores NaN, so unknown neighbours do not count
    step[:, 1:] = np.fmax(step[:, 1:], dx)
    step[:, :-1] = np.fmax(step[:, :-1], dx)
    step[1:, :] = np.fmax(step[1:, :], dy)
    step[:-1, :] = np.fmax(step[:-1, :], dy)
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
