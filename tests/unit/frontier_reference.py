"""The frontier search as it was before its speed-up, kept as the reference it must equal.

Copied from ``robot_agent.frontiers`` (costfield, detect) and the explorer's field pipeline:
whole-grid passes, the kernel's original heap. ``test_frontier_equivalence`` checks the fast
versions give bit-identical fields, anchors, clusters, goals and gains.
"""

# ruff: noqa
# fmt: off
from __future__ import annotations

import cv2
import numba
import numpy as np
from numba import njit
from scipy import ndimage

from robot_agent.mapping.grid import FREE, OCCUPIED, UNKNOWN, cell_to_world, in_bounds, world_to_cell

_SQRT2 = float(np.sqrt(2.0))
_EIGHT = np.ones((3, 3), dtype=bool)


@njit(cache=True, inline="always")
def _less(fa: float, ga: float, fb: float, gb: float) -> bool:
    # Ties on f go to the deeper node: fewer expansions on open ground
    return fa < fb or (fa == fb and ga > gb)


@njit(cache=True, inline="always")
def _sift_up(heap, hf, hg, pos, i):  # noqa: ANN001, ANN202 (numba kernel)
    node, nf, ng = heap[i], hf[i], hg[i]
    while i > 0:
        p = (i - 1) >> 1
        if not _less(nf, ng, hf[p], hg[p]):
            break
        heap[i], hf[i], hg[i] = heap[p], hf[p], hg[p]
        pos[heap[i]] = i
        i = p
    heap[i], hf[i], hg[i] = node, nf, ng
    pos[node] = i


@njit(cache=True, inline="always")
def _sift_down(heap, hf, hg, pos, i, size):  # noqa: ANN001, ANN202 (numba kernel)
    node, nf, ng = heap[i], hf[i], hg[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _less(hf[c + 1], hg[c + 1], hf[c], hg[c]):
            c += 1
        if not _less(hf[c], hg[c], nf, ng):
            break
        heap[i], hf[i], hg[i] = heap[c], hf[c], hg[c]
        pos[heap[i]] = i
        i = c
    heap[i], hf[i], hg[i] = node, nf, ng
    pos[node] = i



@numba.njit(cache=True)
def _dijkstra(
    open_: np.ndarray,
    step_weight: np.ndarray,
    sources: np.ndarray,
    source_cost: np.ndarray,
    max_cost: float,
    dist: np.ndarray,
    anchor: np.ndarray,
) -> None:
    """Multi-source Dijkstra over ``open_`` (2-D bool); fills ``dist`` and ``anchor`` in place.

    ``anchor`` holds, for every settled cell, the flat index of the source its shortest path
    starts from. Moving into a cell costs step length x (1 + step_weight[cell]).

    A*'s indexed binary heap with decrease-key (one entry per cell), keyed (distance, minus
    the flat index): the order ``heapq`` gives ``(distance, flat index)`` tuples, so cells are
    settled in the order a lazy ``heapq`` loop settles them, and distances and anchors (ties
    keep the first path found) are that loop's.
    """
    h, w = open_.shape
    n = h * w
    heap = np.empty(n, dtype=np.int64)
    hd = np.empty(n, dtype=np.float64)
    hi = np.empty(n, dtype=np.float64)  # minus the index: equal distances pop by index
    pos = np.full(n, -1, dtype=np.int64)  # the cell's heap slot; -1 when not in the heap
    size = 0
    dflat = dist.reshape(-1)
    aflat = anchor.reshape(-1)
    for k in range(sources.shape[0]):
        s = sources[k]
        if source_cost[k] < dflat[s]:
            dflat[s] = source_cost[k]
            aflat[s] = s
            i = pos[s]
            if i < 0:
                i = size
                size += 1
            heap[i], hd[i], hi[i] = s, source_cost[k], -float(s)
            _sift_up(heap, hd, hi, pos, i)
    drs = (-1, 1, 0, 0, -1, -1, 1, 1)
    dcs = (0, 0, -1, 1, -1, 1, -1, 1)
    while size > 0:
        idx, d = heap[0], hd[0]
        pos[idx] = -1
        size -= 1
        if size > 0:
            heap[0], hd[0], hi[0] = heap[size], hd[size], hi[size]
            pos[heap[0]] = 0
            _sift_down(heap, hd, hi, pos, 0, size)
        r, c = idx // w, idx % w
        for k in range(8):
            nr, nc = r + drs[k], c + dcs[k]
            if nr < 0 or nr >= h or nc < 0 or nc >= w or not open_[nr, nc]:
                continue
            if k >= 4:
                # Diagonal: both cut-past cells must be open
                if not open_[r, nc] or not open_[nr, c]:
                    continue
                step = _SQRT2
            else:
                step = 1.0
            nd = d + step * (1.0 + step_weight[nr, nc])
            j = nr * w + nc
            if nd < dflat[j] and nd <= max_cost:
                dflat[j] = nd
                aflat[j] = aflat[idx]
                i = pos[j]
                if i < 0:
                    i = size
                    size += 1
                heap[i], hd[i], hi[i] = j, nd, -float(j)
                _sift_up(heap, hd, hi, pos, i)


def multi_source_dijkstra(
    open_: np.ndarray,
    sources_rc: np.ndarray,
    *,
    source_cost: np.ndarray | None = None,
    step_weight: np.ndarray | None = None,
    max_cost: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Distances in cells (inf where unreached) and the flat index of each cell's source (-1).

    Sources are seeded even when not in ``open_``, so a robot standing on a cell the map calls
    blocked still gets a field.
    """
    open_ = np.ascontiguousarray(open_, dtype=np.bool_)
    h, w = open_.shape
    src = np.asarray(sources_rc, dtype=np.int64).reshape(-1, 2)
    flat = src[:, 0] * w + src[:, 1]
    cost0 = np.zeros(len(flat)) if source_cost is None else np.asarray(source_cost, np.float64)
    weight = (
        np.zeros((h, w)) if step_weight is None else np.ascontiguousarray(step_weight, np.float64)
    )
    dist = np.full((h, w), np.inf)
    anchor = np.full((h, w), -1, dtype=np.int64)
    _dijkstra(open_, weight, flat, cost0, float(max_cost), dist, anchor)
    return dist, anchor


def passable_mask(
    team_map: np.ndarray,
    traversable: np.ndarray | None,
    *,
    resolution: float,
    robot_radius_m: float,
) -> np.ndarray:
    """Known-free, traversable cells whose centre is farther than the robot radius from any
    occupied cell: where the robot's centre may go. Unknown cells do not count as obstacles,
    otherwise every cell next to a frontier would be blocked."""
    free = team_map == FREE
    if traversable is not None:
        free &= traversable.astype(bool)
    occupied = team_map == OCCUPIED
    if robot_radius_m <= 0 or not occupied.any():
        return free
    # Exact Euclidean distance to the nearest occupied cell centre (OpenCV: ~20x scipy's speed)
    clearance = cv2.distanceTransform(
        (~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )
    return free & (clearance * resolution > robot_radius_m)


def snap_to_open(
    open_: np.ndarray, rc: tuple[int, int], *, max_cells: float
) -> tuple[int, int] | None:
    """Nearest open cell to ``rc`` within ``max_cells`` (Euclidean), or None."""
    h, w = open_.shape
    r, c = rc
    if 0 <= r < h and 0 <= c < w and open_[r, c]:
        return int(r), int(c)
    m = int(np.ceil(max_cells))
    r0, r1 = max(r - m, 0), min(r + m + 1, h)
    c0, c1 = max(c - m, 0), min(c + m + 1, w)
    if r0 >= r1 or c0 >= c1:
        return None
    rr, cc = np.nonzero(open_[r0:r1, c0:c1])
    if len(rr) == 0:
        return None
    d2 = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
    k = int(np.argmin(d2))
    if d2[k] > max_cells**2:
        return None
    return int(rr[k] + r0), int(cc[k] + c0)


def cost_to_go(
    passable: np.ndarray,
    start_rc: tuple[int, int],
    *,
    resolution: float,
    step_weight: np.ndarray | None = None,
    snap_radius_m: float = 0.5,
) -> np.ndarray:
    """Path length in metres from the robot to every cell (inf where unreachable).

    The start is snapped to the nearest passable cell within ``snap_radius_m`` (a robot beside
    a wall sits inside its own clearance margin); the snap distance is included in the cost.
    Returns an all-inf field when no passable cell is near the start.
    """
    start = snap_to_open(passable, start_rc, max_cells=snap_radius_m / resolution)
    if start is None:
        return np.full(passable.shape, np.inf)
    offset = float(np.hypot(start[0] - start_rc[0], start[1] - start_rc[1]))
    dist, _ = multi_source_dijkstra(
        passable, np.array([start]), source_cost=np.array([offset]), step_weight=step_weight
    )
    return dist * resolution


def approach_field(
    cost_m: np.ndarray,
    region: np.ndarray,
    *,
    resolution: float,
    max_m: float,
    targets: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Extend a cost-to-go field a short way into ``region`` cells the robot cannot stand on.

    Returns (extra, anchor): ``extra`` is the geodesic distance in metres, through ``region``,
    from the nearest reachable cell (0 on reachable cells, inf beyond ``max_m``); ``anchor`` is
    the flat index of that reachable cell: the place the robot drives to in order to see the
    cell. Geodesic rather than Euclidean so a pocket behind a wall is never "near". When only
    some cells matter (the frontier), pass them as ``targets``: the search then stays within
    ``max_m`` of them, which is exact (a path of that length cannot leave the window) and much
    cheaper than extending along every wall.
    """
    reachable = np.isfinite(cost_m)
    h, w = reachable.shape
    anchor0 = np.where(reachable, np.arange(h * w).reshape(h, w), -1)
    extend_into = region & ~reachable
    if targets is not None:
        k = 2 * int(np.ceil(max_m / resolution)) + 1
        window = cv2.dilate(targets.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        extend_into &= window
    # Sources: reachable cells touching a cell to extend into
    touch = cv2.dilate(extend_into.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    sources = reachable & touch
    src = np.argwhere(sources)
    if len(src) == 0:
        return np.where(reachable, 0.0, np.inf), anchor0
    dist, anchor = multi_source_dijkstra(extend_into | sources, src, max_cost=max_m / resolution)
    extra = np.where(reachable, 0.0, dist * resolution)
    anchor = np.where(reachable, anchor0, anchor)
    extra[~(reachable | extend_into)] = np.inf
    anchor[~np.isfinite(extra)] = -1
    return extra, anchor


def frontier_mask(team_map: np.ndarray, traversable: np.ndarray | None = None) -> np.ndarray:
    """Free (and traversable) cells 8-adjacent to unknown ones. Outside the grid is not unknown,
    so the grid's border never makes a frontier."""
    free = team_map == FREE
    if traversable is not None:
        free &= traversable.astype(bool)
    # OpenCV's dilation (outside the image counts as nothing): 40x scipy's binary_dilation
    unknown = (team_map == UNKNOWN).view(np.uint8)
    near_unknown = cv2.dilate(unknown, _EIGHT.view(np.uint8)).view(bool)
    return free & near_unknown


def cluster_frontiers(
    mask: np.ndarray, *, max_extent_cells: float, min_cells: int = 1
) -> tuple[np.ndarray, int]:
    """Label frontier cells: 8-connected components, each cut into equal tiles no longer than
    ``max_extent_cells`` per axis; clusters smaller than ``min_cells`` are dropped.

    Returns (labels, count): labels is int32, 0 off the frontier, 1..count for the clusters.
    """
    comp, n = ndimage.label(mask, structure=_EIGHT)
    labels = np.zeros(mask.shape, dtype=np.int32)
    if n == 0:
        return labels, 0
    rr, cc = np.nonzero(comp)
    lab = comp[rr, cc] - 1
    # Bounding box of every component
    rmin = np.full(n, np.iinfo(np.int64).max)
    cmin = rmin.copy()
    rmax = np.full(n, -1)
    cmax = rmax.copy()
    np.minimum.at(rmin, lab, rr)
    np.minimum.at(cmin, lab, cc)
    np.maximum.at(rmax, lab, rr)
    np.maximum.at(cmax, lab, cc)
    # Equal tiles per axis, as few as keep each tile within the extent
    ext_r, ext_c = rmax - rmin + 1, cmax - cmin + 1
    n_r = np.maximum(np.ceil(ext_r / max_extent_cells), 1).astype(np.int64)
    n_c = np.maximum(np.ceil(ext_c / max_extent_cells), 1).astype(np.int64)
    tr = np.minimum(((rr - rmin[lab]) * n_r[lab]) // ext_r[lab], n_r[lab] - 1)
    tc = np.minimum(((cc - cmin[lab]) * n_c[lab]) // ext_c[lab], n_c[lab] - 1)
    offset = np.concatenate([[0], np.cumsum(n_r * n_c)[:-1]])
    chunk = offset[lab] + tr * n_c[lab] + tc
    # Compact ids and drop small clusters
    uniq, inv, counts = np.unique(chunk, return_inverse=True, return_counts=True)
    keep = counts >= min_cells
    new_id = np.cumsum(keep).astype(np.int32) * keep
    labels[rr, cc] = new_id[inv]
    return labels, int(keep.sum())


def unknown_gain(
    team_map: np.ndarray, rc: np.ndarray, *, radius_cells: int, resolution: float
) -> np.ndarray:
    """Unknown area (m^2) in the (2r+1)^2 square around each (row, col), by an integral image
    (OpenCV's: exact integer sums, a tenth of the time of two numpy cumsums)."""
    unknown = (team_map == UNKNOWN).view(np.uint8)
    h, w = unknown.shape
    integral = cv2.integral(unknown, sdepth=cv2.CV_32S).astype(np.int64)
    rc = np.asarray(rc, dtype=np.int64).reshape(-1, 2)
    r0 = np.clip(rc[:, 0] - radius_cells, 0, h)
    r1 = np.clip(rc[:, 0] + radius_cells + 1, 0, h)
    c0 = np.clip(rc[:, 1] - radius_cells, 0, w)
    c1 = np.clip(rc[:, 1] + radius_cells + 1, 0, w)
    count = integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0]
    return count * resolution**2


def find_frontiers(
    team_map: np.ndarray,
    traversable: np.ndarray | None,
    cost_m: np.ndarray,
    *,
    origin: tuple[float, float],
    resolution: float,
    max_extent_m: float = 2.0,
    min_cells: int = 3,
    approach_m: float = 1.0,
    gain_radius_m: float = 2.5,
) -> dict:
    """Frontier clusters of ``team_map`` with goal points, path costs and gains.

    ``cost_m`` is a cost-to-go field in metres from the robot (inf where unreachable), e.g. from
    ``costfield.cost_to_go`` or the planner.
    """
    # Detect and cluster
    mask = frontier_mask(team_map, traversable)
    labels, k = cluster_frontiers(
        mask, max_extent_cells=max_extent_m / resolution, min_cells=min_cells
    )
    cell_rc = np.argwhere(labels > 0)
    cell_label = labels[cell_rc[:, 0], cell_rc[:, 1]] - 1
    cell_xy = cell_to_world(cell_rc, origin=origin, resolution=resolution).reshape(-1, 2)

    # Size and centroid
    size = np.bincount(cell_label, minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.stack(
            [np.bincount(cell_label, cell_xy[:, i], minlength=k) / size for i in (0, 1)], axis=-1
        ).reshape(k, 2)

    # Approachability of every frontier cell through free space
    region = team_map == FREE
    if traversable is not None:
        region &= traversable.astype(bool)
    extra, anchor = approach_field(
        cost_m, region, resolution=resolution, max_m=approach_m, targets=mask
    )
    cell_anchor = anchor[cell_rc[:, 0], cell_rc[:, 1]]

    # Goal: the approachable cell nearest the centroid of its cluster
    d2 = ((cell_xy - centroid[cell_label]) ** 2).sum(axis=1) if k else np.zeros(0)
    d2 = np.where(cell_anchor >= 0, d2, np.inf)
    order = np.lexsort((d2, cell_label))
    _, first = np.unique(cell_label[order], return_index=True)
    best = order[first]
    frontier_rc = cell_rc[best].reshape(k, 2)
    ok = np.isfinite(d2[best])
    w = team_map.shape[1]
    best_anchor = cell_anchor[best]
    goal_rc = np.where(ok[:, None], np.stack([best_anchor // w, best_anchor % w], -1), -1)
    goal_rc = goal_rc.reshape(k, 2)
    goal_xy = np.where(
        ok[:, None],
        cell_to_world(goal_rc, origin=origin, resolution=resolution).reshape(k, 2),
        np.nan,
    )
    cost = np.where(ok, cost_m[goal_rc[:, 0], goal_rc[:, 1]], np.inf)

    # Information gain around where the robot will stand
    gain = unknown_gain(
        team_map,
        np.where(ok[:, None], goal_rc, frontier_rc),
        radius_cells=int(round(gain_radius_m / resolution)),
        resolution=resolution,
    )
    return dict(
        labels=labels,
        cell_rc=cell_rc,
        cell_xy=cell_xy,
        cell_label=cell_label,
        size=size,
        centroid_xy=centroid,
        frontier_rc=frontier_rc,
        frontier_xy=cell_to_world(frontier_rc, origin=origin, resolution=resolution).reshape(k, 2),
        goal_rc=goal_rc,
        goal_xy=goal_xy,
        cost_m=cost,
        gain_m2=gain,
    )


def frontier_set(team_map, traversable, xy, cfg, *, origin, resolution):
    """``FrontierExplorer.select``'s frontier set (as a dict), or None where select returns
    before searching."""
    if not (team_map == FREE).any():
        return None
    passable = passable_mask(
        team_map, traversable, resolution=resolution, robot_radius_m=cfg.robot_radius_m
    )
    row, col = (int(v) for v in world_to_cell(np.asarray(xy, dtype=np.float64)[:2], origin=origin, resolution=resolution))
    if not in_bounds(np.array((row, col)), team_map.shape):
        return None
    field = cost_to_go(passable, (row, col), resolution=resolution, snap_radius_m=cfg.start_snap_m)
    return find_frontiers(
        team_map, traversable, field,
        max_extent_m=cfg.max_cluster_extent_m, min_cells=cfg.min_cluster_cells,
        approach_m=cfg.approach_m, gain_radius_m=cfg.gain_radius_m,
        origin=origin, resolution=resolution,
    )
