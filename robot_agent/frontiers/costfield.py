"""Cost-to-go fields: one Dijkstra from the robot gives the path cost to every cell at once.

The explorer scores dozens of frontier goals per tick; asking a planner for one path per goal
would cost dozens of A* runs, whereas one multi-target Dijkstra over the grid costs about one.
The same kernel, started from the edge of the reachable set instead of the robot, answers
"how far is this frontier cell from where the robot can stand" (see ``approach_field``), which
is how frontiers just beside walls, where the robot's body does not fit, still get a goal.

Moves are 8-connected with true step lengths (1 or sqrt 2 cells); a diagonal move is allowed
only when both cells it cuts past are open, so paths never squeeze through a corner.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from robot_agent.mapping.grid import FREE, OCCUPIED
from robot_agent.nav.astar import _sift_down, _sift_up

_SQRT2 = float(np.sqrt(2.0))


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
