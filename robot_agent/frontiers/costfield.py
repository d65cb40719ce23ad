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

_SQRT2 = float(np.sqrt(2.0))


@numba.njit(cache=True, inline="always")
def _before(da: float, ia: int, db: float, ib: int) -> bool:
    return da < db or (da == db and ia < ib)


@numba.njit(cache=True, inline="always")
def _sift_up(heap, hd, pos, i, node, nd):  # noqa: ANN001, ANN202 (numba kernel)
    while i > 0:
        p = (i - 1) >> 1
        if not _before(nd, node, hd[p], heap[p]):
            break
        heap[i], hd[i] = heap[p], hd[p]
        pos[heap[i]] = i
        i = p
    heap[i], hd[i] = node, nd
    pos[node] = i


@numba.njit(cache=True, inline="always")
def _sift_down(heap, hd, pos, size, node, nd):  # noqa: ANN001, ANN202 (numba kernel)
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _before(hd[c + 1], heap[c + 1], hd[c], heap[c]):
            c += 1
        if not _before(hd[c], heap[c], nd, node):
            break
        heap[i], hd[i] = heap[c], hd[c]
        pos[heap[i]] = i
        i = c
    heap[i], hd[i] = node, nd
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
    starts from. Moving into a cell costs step length x (1 + step_weight[cell]); an empty
    ``step_weight`` means all zero (the sums are the same: step x 1.0 is step).

    An indexed binary heap with decrease-key (one entry per cell), keyed (distance, flat
    index): the order ``heapq`` gives ``(distance, flat index)`` tuples, so cells are settled
    in the order a lazy ``heapq`` loop settles them, and distances and anchors (ties keep the
    first path found) are that loop's. Keys are unique, so the pop order does not depend on
    the heap's layout, only on the keys.
    """
    h, w = open_.shape
    n = h * w
    of = open_.reshape(-1)
    weighted = step_weight.size > 0
    wf = step_weight.reshape(-1)
    heap = np.empty(n, dtype=np.int64)
    hd = np.empty(n, dtype=np.float64)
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
            _sift_up(heap, hd, pos, i, s, source_cost[k])
    drs = (-1, 1, 0, 0, -1, -1, 1, 1)
    dcs = (0, 0, -1, 1, -1, 1, -1, 1)
    while size > 0:
        idx, d = heap[0], hd[0]
        pos[idx] = -1
        size -= 1
        if size > 0:
            _sift_down(heap, hd, pos, size, heap[size], hd[size])
        r, c = idx // w, idx % w
        for k in range(8):
            nr, nc = r + drs[k], c + dcs[k]
            if nr < 0 or nr >= h or nc < 0 or nc >= w:
                continue
            j = nr * w + nc
            if not of[j]:
                continue
            if k >= 4:
                # Diagonal: both cut-past cells must be open
                if not of[r * w + nc] or not of[nr * w + c]:
                    continue
                step = _SQRT2
            else:
                step = 1.0
            nd = d + step * (1.0 + wf[j]) if weighted else d + step
            if nd < dflat[j] and nd <= max_cost:
                dflat[j] = nd
                aflat[j] = aflat[idx]
                i = pos[j]
                if i < 0:
                    i = size
                    size += 1
                _sift_up(heap, hd, pos, i, j, nd)


_NO_WEIGHT = np.zeros((0, 0))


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
    weight = _NO_WEIGHT if step_weight is None else np.ascontiguousarray(step_weight, np.float64)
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
    # Cells too close to an occupied one: the occupied cells dilated by the disk of offsets
    # too close to the centre, as a union of rectangles (OpenCV dilates by a rectangle in two
    # 1-D passes), a fraction of a distance transform's time
    blocked = None
    for half_rows, half_cols in _disk_rectangles(resolution, robot_radius_m):
        kernel = np.ones((2 * half_rows + 1, 2 * half_cols + 1), np.uint8)
        near = cv2.dilate(occupied.view(np.uint8), kernel)
        blocked = near if blocked is None else np.maximum(blocked, near, out=blocked)
    assert blocked is not None  # the offset (0, 0) is always too close
    return free & (blocked == 0)


def _disk_rectangles(resolution: float, robot_radius_m: float) -> list[tuple[int, int]]:
    """(half rows, half columns) of rectangles whose union is the set of cell offsets a cell's
    centre must keep an occupied cell beyond: those whose Euclidean distance, as the exact
    distance transform gives it (the float32 square root of the squared cell distance), times
    the resolution is not above the radius. The test is written as the one on a distance
    transform would be, so both agree to the last bit (a distance exactly at the radius too).
    It is monotone in the distance, so each row offset's half-width shrinks with the row and
    the rectangles of the rows where it shrinks cover the disk exactly."""
    reach = int(np.ceil(robot_radius_m / resolution)) + 1
    d = np.arange(reach + 1)
    dist = np.sqrt((d[:, None] ** 2 + d[None, :] ** 2).astype(np.float32))
    too_close = ~(dist * resolution > robot_radius_m)
    half = too_close.sum(axis=1) - 1  # per row offset, the largest column offset too close
    return [(int(r), int(half[r])) for r in range(reach + 1) if half[r] >= 0 and (
        r == reach or half[r] > half[r + 1]
    )]  # fmt: skip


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
    reachable, extend_into, dist, anchor = _approach_search(
        cost_m, region, resolution=resolution, max_m=max_m, targets=targets
    )
    h, w = reachable.shape
    extra = np.where(reachable, 0.0, dist * resolution)
    anchor = np.where(reachable, np.arange(h * w).reshape(h, w), anchor)
    extra[~(reachable | extend_into)] = np.inf
    anchor[~np.isfinite(extra)] = -1
    return extra, anchor


def approach_anchors(
    cost_m: np.ndarray,
    region: np.ndarray,
    cells: np.ndarray,
    *,
    resolution: float,
    max_m: float,
    targets: np.ndarray,
) -> np.ndarray:
    """``approach_field``'s anchor at some (N, 2) ``cells`` of ``region`` (the frontier cells),
    without the whole-grid arrays: the cell's own flat index where it is reachable, else the
    search's anchor (-1 beyond ``max_m``)."""
    reachable, _, _, anchor = _approach_search(
        cost_m, region, resolution=resolution, max_m=max_m, targets=targets
    )
    rr, cc = cells[:, 0], cells[:, 1]
    return np.where(reachable[rr, cc], rr * reachable.shape[1] + cc, anchor[rr, cc])


def _approach_search(
    cost_m: np.ndarray,
    region: np.ndarray,
    *,
    resolution: float,
    max_m: float,
    targets: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(reachable, cells to extend into, the search's distance in cells and anchor)."""
    reachable = np.isfinite(cost_m)
    extend_into = region & ~reachable
    if targets is not None:
        k = 2 * int(np.ceil(max_m / resolution)) + 1
        window = cv2.dilate(targets.view(np.uint8), np.ones((k, k), np.uint8))
        extend_into &= window.view(bool)
    # Sources: reachable cells touching a cell to extend into, in row-major order
    touch = cv2.dilate(extend_into.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    sources = reachable & touch
    src = np.flatnonzero(sources)
    dist = np.full(reachable.shape, np.inf)
    anchor = np.full(reachable.shape, -1, dtype=np.int64)
    if len(src):
        open_ = extend_into | sources
        _dijkstra(open_, _NO_WEIGHT, src, np.zeros(len(src)), max_m / resolution, dist, anchor)
    return reachable, extend_into, dist, anchor
