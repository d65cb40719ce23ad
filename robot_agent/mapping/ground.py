"""Per-point classification of a scan: ground, obstacle in the robot's height band, or neither.

The ground is found by a ray-chain filter in the spirit of Autoware's ``ray_ground_filter``:
points are binned by azimuth around their sensor origin, sorted by horizontal range, and walked
outward from the ground under the robot. A point is ground when both hold (s =
``ground_max_slope_deg``, tol = ``ground_tolerance_m``):

1. chain: it rises by at most ``tan(s)`` per metre, plus ``tol``, from *every* earlier ground point
   of the sector. With ``u = z - tan(s) r`` that is ``u <= min(u of the chain) + tol``, one
   running minimum. Being against all earlier points, not the last one, a vertical face cannot
   "creep" up as ground from one close ring to the next (the rings are 5 cm apart at 1.4 m).
2. not stacked: no point of the sector within ``ground_window_m`` in range lies lower by more
   than ``stack_tol + tan(s) |dr|``. Range noise (3 cm) can put a face point *before* the
   ground hits in front of it, where the chain alone would take it for a hillside.

The tolerances trade phantom obstacles on steep hills (noise read as a rise) against face points
taken for ground; the defaults (chain 0.08 m, stack 0.06 m) give about one phantom cell on a
30-degree ramp at 3 cm noise. A face point taken for ground costs little: the face's higher
points still hit its cell, and a hit beats a miss in the same scan. Inside the lowest ring's
blind radius (about 1.1 m) the face has no ground in front, and about a third of its points
between 0.12 m and the robot's height pass as ground; the rest still mark it.

Hills up to ``s`` stay ground; the traversability layer then judges their slope.

The lower point of such a stacked pair is the *foot* of a vertical structure: the lowest ring on
a face (the -1 degree ring meets a face 3 m away 0.1 m above the floor, with no ground hit in
between) passes the chain as ground. It still clears space like ground, but it is class FOOT and
kept out of the elevation layer, where it would read as a step in front of every obstacle and
make the obstacle one cell thicker. Real ground is never under another ground point at the same
range, so nothing is lost.

A point that is not ground is measured against the chain's last ground height:
    h <= max_step           LOW       (a climbable lip: clears space, no evidence of obstacle)
    h <= band top           OBSTACLE  (in the robot's height band)
    above                   HIGH      (passes over the robot)
Each point also gets the fraction ``t`` of its beam (sensor -> point) that proves free space
in the robot's band; see ``free_fraction`` rules in ``classify_points``.

Known limit: the top of a low obstacle (rubble 0.2 m) seen from a distance can pass as ground,
since it lies within ``s`` of the ground in front of it. Its front face is still an obstacle and
its elevation a step, so the traversability layer still rejects it.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit


class PointClass(IntEnum):
    IGNORED = 0  # closer than min_range, not finite, or a no-return that proves nothing
    GROUND = 1
    LOW = 2  # rises steeper than ground, by at most max_step
    OBSTACLE = 3  # in the height band: a hit
    HIGH = 4  # above the band
    FAR = 5  # beyond max_range: only clears space up to max_range
    NO_RETURN = 6  # a virtual endpoint along a beam that returned nothing
    FOOT = 7  # passes as ground, but a stacked point stands on it: the base of a face


_IGNORED = np.uint8(PointClass.IGNORED)
_GROUND = np.uint8(PointClass.GROUND)
_LOW = np.uint8(PointClass.LOW)
_OBSTACLE = np.uint8(PointClass.OBSTACLE)
_HIGH = np.uint8(PointClass.HIGH)
_FAR = np.uint8(PointClass.FAR)
_NO_RETURN = np.uint8(PointClass.NO_RETURN)
_FOOT = np.uint8(PointClass.FOOT)


@njit(cache=True)
def _band_exit(oz: float, pz: float, z_top: float) -> float:
    """Fraction of the beam oz -> pz spent below z_top (the beam starts below it)."""
    dz = pz - oz
    if oz >= z_top:
        return 0.0
    if dz <= 0.0:
        return 1.0
    t = (z_top - oz) / dz
    return 1.0 if t > 1.0 else t


# atan on [0, 1] to 1.2e-5 rad (Abramowitz & Stegun 4.4.49), and the margin around a sector
# border inside which the sector is taken from atan2 itself
_ATAN = (0.9998660, -0.3302995, 0.1801410, -0.0851330, 0.0208351)
_ATAN_MARGIN_RAD = 1e-4


@njit(cache=True)
def _sector(dx: float, dy: float, sectors: int) -> int:
    """``int((atan2(dy, dx) + pi) / (2 pi) * sectors)``, clipped to the last sector.

    libm's atan2 is a third of the classification's cost; a polynomial gets the same sector
    for all but the points within ``_ATAN_MARGIN_RAD`` of a border (3 % at 900 sectors), and
    those take atan2, so the result is the formula's exactly.
    """
    ax = abs(dx)
    ay = abs(dy)
    if ax == 0.0 and ay == 0.0:  # no direction: the formula's sector, without a 0 / 0
        s = int((np.arctan2(dy, dx) + np.pi) / (2.0 * np.pi) * sectors)
        return s if s < sectors else sectors - 1
    swap = ay > ax
    z = ax / ay if swap else ay / ax
    z2 = z * z
    a = z * (_ATAN[0] + z2 * (_ATAN[1] + z2 * (_ATAN[2] + z2 * (_ATAN[3] + z2 * _ATAN[4]))))
    if swap:
        a = 0.5 * np.pi - a
    if dx < 0.0:
        a = np.pi - a
    if dy < 0.0:
        a = -a
    x = (a + np.pi) / (2.0 * np.pi) * sectors
    s = int(x)
    margin = _ATAN_MARGIN_RAD / (2.0 * np.pi) * sectors
    if x - s < margin or x - s > 1.0 - margin:
        # Near a border (or on the -pi / pi seam, where the sign of a zero dy decides)
        s = int((np.arctan2(dy, dx) + np.pi) / (2.0 * np.pi) * sectors)
    return s if s < sectors else sectors - 1


@njit(cache=True)
def _stack_flags(
    rs: np.ndarray,
    zs: np.ndarray,
    nrs: np.ndarray,
    a: int,
    b: int,
    k: int,
    window: float,
    stack_tol: float,
    tan_ground: float,
) -> tuple[bool, bool]:
    """(stacked, foot) of the sector's point ``k`` (sorted order, indices ``a:b``, a return).

    Stacked: a point ``q`` in its window (``q`` after ``k`` within ``window`` above ``rs[k]``,
    before it within ``window`` below) lies lower by more than ``stack_tol + tan_ground |dr|``.
    Foot: ``k`` is in the window of a point that lies higher by more than that. Each pair's
    tests are written as for the pair ``(earlier, later)`` in sorted order (the later point's
    range against the earlier one's window bounds), so float rounding decides every pair as a
    test of all pairs would. The chain walk asks only for the points it would take as ground,
    a fraction of the sector: the faces' points, which hold most pairs, fail the chain first.
    """
    rk = rs[k]
    zk = zs[k]
    stacked = False
    foot = False
    # Later points: within the window of k, or k within theirs; both tests only turn false
    # as the range grows
    up = rk + window
    for q in range(k + 1, b):
        rq = rs[q]
        below = rq <= up  # q in k's window
        above = rk >= rq - window  # k in q's window
        if not (below or above):
            break
        if nrs[q]:
            continue
        dz = zk - zs[q]
        allow = stack_tol + tan_ground * abs(rk - rq)
        stacked |= below and dz > allow
        foot |= above and -dz > allow
        if stacked:
            return True, foot
    # Earlier points (the pair is (q, k)): k within q's window, or q within k's
    for q in range(k - 1, a - 1, -1):
        rq = rs[q]
        in_q = rk <= rq + window  # k in q's window
        in_k = rq >= rk - window  # q in k's window
        if not (in_q or in_k):
            break
        if nrs[q]:
            continue
        dz = zs[q] - zk
        allow = stack_tol + tan_ground * abs(rq - rk)
        foot |= in_q and dz > allow
        stacked |= in_k and -dz > allow
        if stacked:
            return True, foot
    return stacked, foot


@njit(cache=True)
def classify_points(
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

    After the sort every sector's range, height and no-return flag are copied into arrays in
    sorted order, so the stack test and the chain walk read memory in sequence rather than
    through the permutation (about a third of the cost of reading through it, same results).
    The stack test is made only for the points the chain would take (``_stack_flags``).
    """
    n = pts.shape[0]
    per_point = origins.shape[0] > 1
    r = np.empty(n)
    sec = np.empty(n, np.int32)
    counts = np.zeros(sectors + 1, np.int64)

    # Range and azimuth sector of every point
    for i in range(n):
        o = i if per_point else 0
        dx = pts[i, 0] - origins[o, 0]
        dy = pts[i, 1] - origins[o, 1]
        ri = np.sqrt(dx * dx + dy * dy)
        r[i] = ri
        t_out[i] = 0.0
        cls_out[i] = _IGNORED
        if not (np.isfinite(ri) and np.isfinite(pts[i, 2])) or ri <= min_range or ri == 0.0:
            s = sectors
        else:
            s = _sector(dx, dy, sectors)
        sec[i] = s
        counts[s] += 1

    # Counting sort by sector (stable: point order inside a sector)
    start = np.zeros(sectors + 2, np.int64)
    for s in range(sectors + 1):
        start[s + 1] = start[s] + counts[s]
    fill = start[:-1].copy()
    order = np.empty(n, np.int32)
    rs = np.empty(n)
    for i in range(n):
        k = fill[sec[i]]
        order[k] = i
        rs[k] = r[i]
        fill[sec[i]] += 1

    # Insertion sort by range inside each sector (a few dozen points, nearly sorted already)
    for s in range(sectors):
        a, b = start[s], start[s + 1]
        for k in range(a + 1, b):
            key = order[k]
            rk = rs[k]
            j = k - 1
            while j >= a and rs[j] > rk:
                order[j + 1] = order[j]
                rs[j + 1] = rs[j]
                j -= 1
            order[j + 1] = key
            rs[j + 1] = rk

    # Heights and no-return flags in sorted order
    m = start[sectors]
    zs = np.empty(m)
    nrs = np.empty(m, np.bool_)
    for k in range(m):
        zs[k] = pts[order[k], 2]
        nrs[k] = no_return[order[k]]

    # Walk each sector outward from the ground under the sensor
    for s in range(sectors):
        a, b = start[s], start[s + 1]
        if a == b:
            continue
        o0 = order[a] if per_point else 0
        last_gz = origins[o0, 2] - sensor_height
        u_min = last_gz
        for k in range(a, b):
            i = order[k]
            o = i if per_point else 0
            oz = origins[o, 2]
            pz = zs[k]
            ri = rs[k]
            if nrs[k]:
                # A beam through the band that met nothing clears it, up to a limited range
                cls_out[i] = _NO_RETURN
                if pz >= oz:
                    t = _band_exit(oz, pz, oz - sensor_height + band_top)
                    t_out[i] = min(t, no_return_range / ri)
                continue
            u = pz - tan_ground * ri
            ground = False
            foot = False
            if u <= u_min + tol:  # the chain takes it: ground unless it stands on a point
                stacked, foot = _stack_flags(rs, zs, nrs, a, b, k, window, stack_tol, tan_ground)
                ground = not stacked
            if ground:
                cls_out[i] = _FOOT if foot else _GROUND
                t_out[i] = 1.0
                last_gz = pz
                if u < u_min:
                    u_min = u
            else:
                h = pz - last_gz
                if h <= max_step:
                    cls_out[i] = _LOW
                    t_out[i] = 1.0
                elif h <= band_top:
                    cls_out[i] = _OBSTACLE
                    t_out[i] = 1.0
                else:
                    cls_out[i] = _HIGH
                    t_out[i] = _band_exit(oz, pz, last_gz + band_top)
            if ri > max_range:
                cls_out[i] = _FAR
                t_out[i] = min(t_out[i], max_range / ri)
