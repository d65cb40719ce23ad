"""Free space between the columns of a coarse lidar: virtual beams in the gaps of a sweep.

A beam clears the cells it crosses, so a sweep of C columns leaves unknown wedges between its
beams wherever they are more than a cell apart: beyond ``resolution * C / 2 pi`` metres (7 m for
450 columns on 0.1 m cells, 29 m for 1800). A coarse profile then sees less of the world per
scan than the full sensor, although nothing stood between its beams.

``gap_beams`` sorts the beams by azimuth around the sensor and groups them into columns
(the rings of one column share an azimuth); a column reaches as far as its farthest free beam,
no further than its nearest obstacle hit. A gap between two neighbouring columns wider than
the fill ``step``, up to ``max_gap``, gets virtual beams ``step`` apart, each reaching as far
as the nearer of the two columns, less ``back_off``: the space between two beams that both
ran free past that distance, and passed no obstacle before it, is taken to be free (an
obstacle narrower than the gap there goes unseen, as it would between the beams of a real
sensor of that spacing). Wider gaps are left alone: there the sensor had no returns, or looked
through an opening.
The virtual beams only clear space: they add no hits and no ground heights.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robot_agent.mapping.ground import PointClass

_IGNORED = np.uint8(PointClass.IGNORED)
_OBSTACLE = np.uint8(PointClass.OBSTACLE)


@njit(cache=True)
def _bucket_sort(ang: np.ndarray) -> np.ndarray:
    """Indices that sort the azimuths ``ang`` (in [-pi, pi]) ascending: a counting sort into
    about one bucket per beam, then a swapping sort inside each bucket. The bucket index
    ``int((a + pi) * scale)`` never decreases as ``a`` grows (each rounding is monotone), so
    bucket order and the sort inside them together order every pair."""
    m = ang.shape[0]
    buckets = max(m, 1)
    scale = buckets / (2.0 * math.pi)
    key = np.empty(m, np.int64)
    edge = np.zeros(buckets + 1, np.int64)  # bucket b's start, then its end after the scatter
    for i in range(m):
        b = min(max(int((ang[i] + math.pi) * scale), 0), buckets - 1)
        key[i] = b
        edge[b + 1] += 1
    for b in range(buckets):
        edge[b + 1] += edge[b]
    order = np.empty(m, np.int64)
    for i in range(m):
        order[edge[key[i]]] = i
        edge[key[i]] += 1
    # Inside each bucket (one beam on average): swap a beam back while it is smaller
    lo = 0
    for b in range(buckets):
        hi = edge[b]
        k = lo + 1
        while k < hi:
            if k > lo and ang[order[k - 1]] > ang[order[k]]:
                order[k - 1], order[k] = order[k], order[k - 1]
                k -= 1
            else:
                k += 1
        lo = hi
    return order


@njit(cache=True)
def gap_beams(
    pts: np.ndarray,
    origin: np.ndarray,
    cls: np.ndarray,
    t_free: np.ndarray,
    step: float,
    max_gap: float,
    back_off: float,
) -> np.ndarray:
    """(M, 2) map-frame ends of the virtual beams from ``origin`` (3,) that fill the gaps.

    ``pts`` (N, 3) map-frame points, ``cls`` their ``PointClass``, ``t_free`` the share of each
    beam that is free (as the classifier gives them); ``step`` and ``max_gap`` in radians,
    ``back_off`` in metres.
    """
    ox, oy = origin[0], origin[1]
    if not step > 0.0:  # no angular step: no virtual beam (and no division by it)
        return np.empty((0, 2))
    n = pts.shape[0]
    ang = np.empty(n)
    free = np.empty(n)
    hit = np.empty(n)
    m = 0
    for i in range(n):
        if cls[i] == _IGNORED:
            continue
        dx = pts[i, 0] - ox
        dy = pts[i, 1] - oy
        d = math.sqrt(dx * dx + dy * dy)
        ang[m] = math.atan2(dy, dx)
        free[m] = t_free[i] * d if t_free[i] > 0.0 else 0.0
        hit[m] = d if cls[i] == _OBSTACLE else np.inf
        m += 1
    # Any sort gives the same columns: beams of equal azimuth fall into one column, whose
    # reach does not depend on the order its beams come in
    order = _bucket_sort(ang[:m])
    # Columns: beams less than a quarter step apart in azimuth (the rings of one column).
    # A column reaches as far as its farthest free beam, but not past its nearest hit
    col_a = np.empty(m)
    col_r = np.empty(m)
    k = -1
    last = -np.inf
    for j in range(m):
        i = order[j]
        if ang[i] - last >= 0.25 * step:
            k += 1
            col_a[k] = ang[i]
            col_r[k] = free[i]
            col_b = hit[i]
        else:
            col_r[k] = max(col_r[k], free[i])
            col_b = min(col_b, hit[i])
        col_r[k] = min(col_r[k], col_b)
        last = ang[i]
    n_col = k + 1
    out = np.empty((max(int(2.0 * math.pi / step) + 1, 1), 2))
    if n_col < 2:
        return out[:0]
    # Virtual beams, ``step`` apart, in each gap between neighbouring columns (round the turn)
    v = 0
    for c in range(n_col):
        d = c + 1 if c + 1 < n_col else 0
        gap = col_a[d] - col_a[c] + (2.0 * math.pi if d == 0 else 0.0)
        if gap <= 1.5 * step or gap > max_gap:
            continue
        r = min(col_r[c], col_r[d]) - back_off
        if r <= 0.0:
            continue
        parts = int(round(gap / step))
        for p in range(1, parts):
            if v == out.shape[0]:
                return out[:v]
            a = col_a[c] + gap * p / parts
            out[v, 0] = ox + r * math.cos(a)
            out[v, 1] = oy + r * math.sin(a)
            v += 1
    return out[:v]
