"""Traversability from the fused edges: slope from a gradient fit, steps per edge.

Both work on height differences measured within one scan (``elevation``), so the drift of the
pose estimate between scans (in z, roll and pitch) cancels; absolute heights fused at different
times disagree by that drift, and a fit or a difference across them invents slopes and steps
wherever cells seen at different times meet (on hills, every revisit).

Slope: a least-squares gradient g with ``dz = g . s`` over the long edges (cells ``slope_k``
apart: height difference dz, centroid offset s) in a square window around each cell: box sums
of the offsets' second moments and of ``s dz``, so the whole grid costs six box filters per
window. The fit is rejected when it has too few edges or when their offsets all point one way
(the smallest eigenvalue of the mean ``s s^T``): edges along one lidar ring say nothing about the
slope across it. A cell whose fit is rejected takes the fit of a wider window (``WIDEN``), so
ground seen only sparsely still gets a slope instead of counting as traversable.

Step: per neighbour edge, moved from its centroids to the cell centres along the local gradient
(``dz - g . (s - nominal)``); on a 20-degree slope that is 0.036 m at 0.1 m cells, so steps and
slopes do not mix up below the robot's limits. An edge counts once ``step_min_votes`` scans
measured it; its rise is charged to the higher cell only, the one the robot cannot climb onto,
so a single bad cell flags one cell, and a real step edge becomes a one-cell line, not a
two-cell wall. Edges touching an occupied cell are left out: that boundary is already an
obstacle, and ground next to a face (noise-displaced face points) would otherwise make it one
cell thicker.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robot_agent.mapping.elevation import EDGE_X, EDGE_Y

UNKNOWN = -1
NOT_TRAVERSABLE = 0
TRAVERSABLE = 1

# Wider fit windows (factors of the half width) tried, in turn, where the narrow fit is rejected:
# with a 0.2 m half width, 0.3 to 0.8 m (the 5 m mounds of the slopes world are smooth at that
# scale). (2.0, 4.0) alone marks the same share of steep cells offline in half the extra time.
WIDEN = (1.5, 2.0, 3.0, 4.0)


def edge_mask(edge_n: np.ndarray, blocked: np.ndarray, *, min_votes: int, k: int = 1) -> np.ndarray:
    """(2, rows, cols) bool: edges (to the cell ``k`` away) with ``min_votes`` scans and
    neither end ``blocked``."""
    ok = np.empty(edge_n.shape, dtype=np.bool_)
    _edge_mask(edge_n, blocked, max(min_votes, 1), k, ok)
    return ok


@njit(cache=True)
def _edge_mask(edge_n: np.ndarray, blocked: np.ndarray, votes: int, k: int, ok: np.ndarray) -> None:
    """``edge_mask`` into ``ok``, one pass over the cells."""
    _, rows, cols = edge_n.shape
    for i in range(rows):
        for j in range(cols):
            free = not blocked[i, j]
            ok[EDGE_X, i, j] = (
                edge_n[EDGE_X, i, j] >= votes and j + k < cols and free and not blocked[i, j + k]
            )
            ok[EDGE_Y, i, j] = (
                edge_n[EDGE_Y, i, j] >= votes and i + k < rows and free and not blocked[i + k, j]
            )


def edge_gradient(
    use: np.ndarray,
    edge_dz: np.ndarray,
    edge_sx: np.ndarray,
    edge_sy: np.ndarray,
    *,
    resolution: float,
    half_window: int,
    min_edges: int,
    min_spread: float,
    widen: tuple[float, ...] = WIDEN,
    cells: tuple[int, int, int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Ground gradient (dz/dx, dz/dy) per cell from a window fit on edges; NaN where not
    estimable. ``use`` (2, rows, cols) selects the edges (indexed by their first cell);
    offsets in metres, ``min_spread`` in cells^2. ``cells`` (r0, r1, c0, c1): fit only the
    cells in rows r0:r1, cols c0:c1 (NaN elsewhere), each to the bit what the fit of every
    cell gives it.

    A cell whose fit is rejected tries wider windows, ``half_window`` times each factor of
    ``widen`` in turn, and takes the first fit accepted. Ground seen from afar is crossed by
    one or two rings per cell, too few edges or all along the ring for the narrow window; left
    without a slope, such a cell would count as traversable, and about half of the seen steep
    cells would go unmarked. The narrow window still decides wherever it can (the robot's
    surroundings), so the wide ones smooth only what would otherwise have no slope at all.
    """
    shape = use.shape[1:]
    gx = np.full(shape, np.nan, dtype=np.float32)
    gy = np.full(shape, np.nan, dtype=np.float32)
    box = np.empty(4, dtype=np.int64)
    if not _edge_box(use, box):
        return gx, gy
    halves = [half_window] + [max(half_window, int(round(half_window * f))) for f in widen]
    halves = sorted(set(halves), key=halves.index)
    # Work on the bounding box of the edges plus the widest window
    h = max(halves)
    r0, r1 = max(int(box[0]) - h, 0), min(int(box[1]) + h + 1, shape[0])
    c0, c1 = max(int(box[2]) - h, 0), min(int(box[3]) + h + 1, shape[1])
    # The cells to fit, in the box. The window sums run from the box's first row and column
    # and round with where they start, so the box is cut at its far end only: nothing beyond
    # the last cell to fit plus the widest window is read.
    a0, a1, b0, b1 = 0, r1 - r0, 0, c1 - c0
    if cells is not None:
        a0, a1 = max(cells[0] - r0, 0), min(cells[1] - r0, a1)
        b0, b1 = max(cells[2] - c0, 0), min(cells[3] - c0, b1)
        if a0 >= a1 or b0 >= b1:
            return gx, gy
        r1, c1 = min(r1, r0 + a1 + h), min(c1, c0 + b1 + h)
    moments = edge_moments(
        use[:, r0:r1, c0:c1],
        edge_dz[:, r0:r1, c0:c1],
        edge_sx[:, r0:r1, c0:c1],
        edge_sy[:, r0:r1, c0:c1],
        resolution=resolution,
    )
    out_x = np.full(moments[0].shape, np.nan, dtype=np.float32)
    out_y = np.full(moments[0].shape, np.nan, dtype=np.float32)
    _fit_windows(
        *moments,
        np.asarray(halves, dtype=np.int64),
        float(min_edges),
        float(min_spread),
        np.array([resolution], dtype=moments[1].dtype),
        np.array([a0, a1, b0, b1], dtype=np.int64),
        out_x,
        out_y,
    )
    gx[r0:r1, c0:c1] = out_x
    gy[r0:r1, c0:c1] = out_y
    return gx, gy


@njit(cache=True)
def _edge_box(use: np.ndarray, box: np.ndarray) -> bool:
    """The first and last row and column holding a ``use``d edge into ``box``; False if none."""
    _, rows, cols = use.shape
    r_min, r_max, c_min, c_max = rows, -1, cols, -1
    for i in range(rows):
        for j in range(cols):
            if use[0, i, j] or use[1, i, j]:
                r_min, r_max = min(r_min, i), i
                c_min, c_max = min(c_min, j), max(c_max, j)
    box[0], box[1], box[2], box[3] = r_min, r_max, c_min, c_max
    return r_max >= 0


def edge_moments(
    use: np.ndarray,
    edge_dz: np.ndarray,
    edge_sx: np.ndarray,
    edge_sy: np.ndarray,
    *,
    resolution: float,
) -> tuple[np.ndarray, ...]:
    """Per cell, over its ``use``d edges of both directions: the edge count (float64) and the
    sums of ``sx sx``, ``sx sy``, ``sy sy``, ``sx dz``, ``sy dz`` (offsets in cells), each in
    the dtype numpy gives the product and to the bit numpy's
    ``(np.where(use, a, 0) * np.where(use, b, 0)).sum(axis=0)``."""
    shape = use.shape[1:]
    t_x = np.result_type(edge_sx.dtype, np.float32)  # edge_sx / resolution, a weak float
    t_y = np.result_type(edge_sy.dtype, np.float32)
    t_z = np.result_type(edge_dz.dtype, np.float32)
    out = (
        np.empty(shape, dtype=np.float64),
        np.empty(shape, dtype=t_x),
        np.empty(shape, dtype=np.result_type(t_x, t_y)),
        np.empty(shape, dtype=t_y),
        np.empty(shape, dtype=np.result_type(t_x, t_z)),
        np.empty(shape, dtype=np.result_type(t_y, t_z)),
    )
    _edge_moments(
        use, edge_dz.astype(t_z, copy=False), edge_sx.astype(t_x, copy=False),
        edge_sy.astype(t_y, copy=False), np.array([resolution], dtype=t_x),
        np.array([resolution], dtype=t_y), np.zeros(1, dtype=t_z), *out,
    )  # fmt: skip
    return out


@njit(cache=True)
def _edge_moments(
    use: np.ndarray, dz: np.ndarray, sx: np.ndarray, sy: np.ndarray, res_x: np.ndarray,
    res_y: np.ndarray, zero_z: np.ndarray, count: np.ndarray, sxx: np.ndarray, sxy: np.ndarray,
    syy: np.ndarray, sxz: np.ndarray, syz: np.ndarray,
) -> None:  # fmt: skip
    """``edge_moments`` in one pass, each operation in numpy's dtype for it (the sum over the
    two directions is numpy's too: the first plus the second)."""
    _, rows, cols = use.shape
    rx, ry = res_x[0], res_y[0]
    zx, zy, zz = rx - rx, ry - ry, zero_z[0]
    for i in range(rows):
        for j in range(cols):
            u0, u1 = use[0, i, j], use[1, i, j]
            x0 = sx[0, i, j] / rx if u0 else zx
            x1 = sx[1, i, j] / rx if u1 else zx
            y0 = sy[0, i, j] / ry if u0 else zy
            y1 = sy[1, i, j] / ry if u1 else zy
            z0 = dz[0, i, j] if u0 else zz
            z1 = dz[1, i, j] if u1 else zz
            count[i, j] = np.float64(np.int64(u0) + np.int64(u1))
            sxx[i, j] = x0 * x0 + x1 * x1
            sxy[i, j] = x0 * y0 + x1 * y1
            syy[i, j] = y0 * y0 + y1 * y1
            sxz[i, j] = x0 * z0 + x1 * z1
            syz[i, j] = y0 * z0 + y1 * z1


@njit(cache=True)
def _box_mean(
    src: np.ndarray,
    size: int,
    tmp: np.ndarray,
    dst: np.ndarray,
    i0: int,
    i_end: int,
    ends: np.ndarray,
    j_end: int,
) -> None:
    """``scipy.ndimage.uniform_filter(src, size, mode="constant", cval=0)`` into ``dst``, with
    its arithmetic (rows then columns, a running sum in float64 divided at each cell, each
    pass stored in the array's dtype), so the results are the same to the bit.

    Only the cells wanted are written: rows ``i0:i_end``, in row ``i`` the columns before
    ``ends[i]`` (none when 0), ``j_end`` the largest of these ends. The running sums still
    start at row and column 0: their rounding depends on where they start."""
    rows, cols = src.shape
    s1 = size // 2
    s2 = size - s1 - 1
    n_acc = min(cols, j_end + s2)  # the columns the second pass reads
    acc = np.zeros(cols, dtype=np.float64)  # one running sum per column, row by row
    for k in range(max(-s1, 0), min(s2 + 1, rows)):
        for j in range(n_acc):
            acc[j] += np.float64(src[k, j])
    if i0 == 0 and ends[0] > 0:
        for j in range(n_acc):
            tmp[0, j] = acc[j] / size
    for i in range(1, i_end):
        hi, lo = i + s2, i - s1 - 1
        for j in range(n_acc):
            add = np.float64(src[hi, j]) if hi < rows else 0.0
            sub = np.float64(src[lo, j]) if lo >= 0 else 0.0
            acc[j] += add - sub
        if i >= i0 and ends[i] > 0:
            for j in range(n_acc):
                tmp[i, j] = acc[j] / size
    for i in range(i0, i_end):
        if ends[i] == 0:
            continue
        run = 0.0
        for k in range(max(-s1, 0), min(s2 + 1, cols)):
            run += np.float64(tmp[i, k])
        dst[i, 0] = run / size
        for j in range(1, ends[i]):
            hi, lo = j + s2, j - s1 - 1
            add = np.float64(tmp[i, hi]) if hi < cols else 0.0
            sub = np.float64(tmp[i, lo]) if lo >= 0 else 0.0
            run += add - sub
            dst[i, j] = run / size


@njit(cache=True, error_model="numpy")
def _fit_windows(
    count: np.ndarray,
    sxx: np.ndarray,
    sxy: np.ndarray,
    syy: np.ndarray,
    sxz: np.ndarray,
    syz: np.ndarray,
    halves: np.ndarray,
    min_edges: float,
    min_spread: float,
    resolution: np.ndarray,
    part: np.ndarray,
    out_x: np.ndarray,
    out_y: np.ndarray,
) -> None:
    """The window fits of ``edge_gradient``, narrowest first, into ``out_x``/``out_y`` where a
    fit is accepted, for the cells in rows ``part[0]:part[1]``, cols ``part[2]:part[3]``:
    numpy's arithmetic, each operation in the dtype numpy gives it (``count`` float64, the
    other moments and ``resolution``, one element, in the offsets' dtype).

    A window fit needs ``min_edges`` edges: a cell whose window holds fewer (an integer count,
    from an integral image of ``count``) is rejected by the fit's own test, so its window
    sums are not formed at all, nor those of rows without a cell left to fit."""
    rows, cols = count.shape
    i0, i1, j0, j1 = part[0], part[1], part[2], part[3]
    # Edges up to each cell (counts are whole numbers: exact)
    sat = np.zeros((rows + 1, cols + 1), dtype=np.int64)
    for i in range(rows):
        for j in range(cols):
            sat[i + 1, j + 1] = sat[i, j + 1] + sat[i + 1, j] - sat[i, j] + np.int64(count[i, j])
    todo = np.zeros((rows, cols), dtype=np.bool_)
    todo[i0:i1, j0:j1] = True
    fit = np.zeros((rows, cols), dtype=np.bool_)  # cells this window may accept
    ends = np.zeros(rows, dtype=np.int64)  # per row, one past its last cell to fit
    tmp64 = np.empty((rows, cols), dtype=np.float64)
    n = np.empty((rows, cols), dtype=np.float64)
    tmp32 = np.empty_like(sxx)
    axx, axy, ayy = np.empty_like(sxx), np.empty_like(sxx), np.empty_like(sxx)
    bx, by = np.empty_like(sxx), np.empty_like(sxx)
    res32 = resolution[0]
    four, half_f = np.float32(4.0), np.float32(0.5)
    zero = np.float32(0.0)
    need = min_edges - 0.5
    left = (i1 - i0) * (j1 - j0)
    for half in halves:
        size = 2 * half + 1
        # The cells still to fit with enough edges in this window
        i_end, j_end = 0, 0
        for i in range(i0, i1):
            ends[i] = 0
            ra, rb = max(i - half, 0), min(i + half + 1, rows)
            for j in range(j0, j1):
                ok = False
                if todo[i, j]:
                    ca, cb = max(j - half, 0), min(j + half + 1, cols)
                    edges = sat[rb, cb] - sat[ra, cb] - sat[rb, ca] + sat[ra, ca]
                    ok = edges >= need
                fit[i, j] = ok
                if ok:
                    ends[i] = j + 1
            if ends[i] > 0:
                i_end, j_end = i + 1, max(j_end, ends[i])
        if i_end == 0:
            continue
        _box_mean(count, size, tmp64, n, i0, i_end, ends, j_end)
        _box_mean(sxx, size, tmp32, axx, i0, i_end, ends, j_end)
        _box_mean(sxy, size, tmp32, axy, i0, i_end, ends, j_end)
        _box_mean(syy, size, tmp32, ayy, i0, i_end, ends, j_end)
        _box_mean(sxz, size, tmp32, bx, i0, i_end, ends, j_end)
        _box_mean(syz, size, tmp32, by, i0, i_end, ends, j_end)
        area = size * size
        for i in range(i0, i_end):
            for j in range(j0, ends[i]):
                if not fit[i, j]:
                    continue
                xx, xy, yy = axx[i, j], axy[i, j], ayy[i, j]
                tr = xx + yy
                det = xx * yy - xy * xy
                q = tr * tr - four * det
                if q < zero:  # np.maximum(q, 0): NaN stays NaN
                    q = zero
                lam_min = np.float64(half_f * (tr - np.sqrt(q))) / n[i, j]
                if n[i, j] * area >= need and lam_min >= min_spread:
                    out_x[i, j] = (yy * bx[i, j] - xy * by[i, j]) / det / res32
                    out_y[i, j] = (xx * by[i, j] - xy * bx[i, j]) / det / res32
                    todo[i, j] = False
                    left -= 1
        if left == 0:
            break


def slope_deg(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Degrees (float32) of the gradients' steepest slope; NaN where both are NaN (most of
    a map: computed only where a fit gave a gradient)."""
    out = np.full(gx.shape, np.nan, dtype=np.float32)  # gy has the same shape
    fit = ~(np.isnan(gx) & np.isnan(gy))
    out[fit] = np.degrees(np.arctan(np.hypot(gx[fit], gy[fit])))
    return out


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
    out = np.empty(elevation.shape, dtype=np.float32)  # the inputs share its shape
    big_x = np.array([np.finfo(gx.dtype).max], dtype=gx.dtype)
    big_y = np.array([np.finfo(gy.dtype).max], dtype=gy.dtype)
    _centre_heights(
        elevation.reshape(-1), offset_x.reshape(-1), offset_y.reshape(-1), gx.reshape(-1),
        gy.reshape(-1), big_x, big_y, out.reshape(-1),
    )  # fmt: skip
    return out


@njit(cache=True)
def _centre_heights(
    elevation: np.ndarray, offset_x: np.ndarray, offset_y: np.ndarray, gx: np.ndarray,
    gy: np.ndarray, big_x: np.ndarray, big_y: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """``centre_heights`` on flat arrays, each operation in numpy's dtype for it."""
    for i in range(out.size):
        corr = _unnan(gx[i], big_x[0]) * offset_x[i] + _unnan(gy[i], big_y[0]) * offset_y[i]
        out[i] = elevation[i] - corr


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
    dtype = np.result_type(gx, gy)
    consts = np.array([0.5, np.finfo(dtype).max], dtype=dtype)
    nominal = np.array([resolution], dtype=np.result_type(edge_sx, edge_sy))
    _step_onto(use, edge_dz, edge_sx, edge_sy, gx, gy, consts, nominal, step)
    return step


@njit(cache=True)
def _unnan(g: float, big: float) -> float:
    """``np.nan_to_num`` of one value."""
    if g != g:
        return big - big
    if g > big:
        return big
    if g < -big:
        return -big
    return g


@njit(cache=True)
def _step_onto(
    use: np.ndarray, dz: np.ndarray, sx: np.ndarray, sy: np.ndarray, gx: np.ndarray,
    gy: np.ndarray, consts: np.ndarray, nominal: np.ndarray, step: np.ndarray,
) -> None:  # fmt: skip
    """``step_onto`` into ``step`` (float32, all NaN), edge by edge in numpy's dtypes:
    ``consts`` holds 0.5 and the largest finite value in the gradients' dtype, ``nominal``
    the resolution in the offsets'."""
    half, big = consts[0], consts[1]
    res = nominal[0]
    zero = res - res
    rows, cols = gx.shape
    for k in range(2):
        di, dj = (0, 1) if k == 0 else (1, 0)
        nominal_x, nominal_y = (res, zero) if k == 0 else (zero, res)
        for i in range(rows - di):
            for j in range(cols - dj):
                if not use[k, i, j]:
                    continue
                ib, jb = i + di, j + dj
                ex = half * (_unnan(gx[i, j], big) + _unnan(gx[ib, jb], big))
                ey = half * (_unnan(gy[i, j], big) + _unnan(gy[ib, jb], big))
                d = dz[k, i, j] - ex * (sx[k, i, j] - nominal_x) - ey * (sy[k, i, j] - nominal_y)
                rise = d if (d >= 0 or d != d) else zero  # np.maximum(d, 0)
                fall = -d if (-d >= 0 or d != d) else zero
                onto_b, onto_a = np.float32(rise), np.float32(fall)
                if onto_b == onto_b and not step[ib, jb] >= onto_b:  # np.fmax
                    step[ib, jb] = onto_b
                if onto_a == onto_a and not step[i, j] >= onto_a:
                    step[i, j] = onto_a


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
