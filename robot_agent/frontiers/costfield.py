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


# Bucket queue: buckets 1/16 of a cell of distance wide, kept in a ring of 32 slots
_SUB = 16.0
_RING = 32  # > 16 x sqrt(2) + 1: a step never lands in the slot being settled, nor wraps
_MAX_SEED = 2.0**40  # seeds beyond this (a bucket index past int64's care) use the heap


@numba.njit(cache=True, inline="always")
def _bucket(d: float) -> np.int64:
    return np.int64(np.floor(d * _SUB))  # exact: d x 16 only shifts the exponent


@numba.njit(cache=True)
def _sort_by_key(cells: np.ndarray, keys: np.ndarray, m: int) -> None:
    """Sort the first m (cell, distance) pairs by (distance, cell), in place. Pairs are
    unique but for exact repeats, so any comparison sort gives this order: insertion sort
    for a bucket's few cells, heapsort for many (numba compiles both in a fraction of the
    time its stable argsort takes)."""
    ordered = True
    for a in range(1, m):
        if _before(keys[a], cells[a], keys[a - 1], cells[a - 1]):
            ordered = False
            break
    if ordered:
        return
    if m <= 32:
        for a in range(1, m):
            j, d = cells[a], keys[a]
            b = a - 1
            while b >= 0 and _before(d, j, keys[b], cells[b]):
                cells[b + 1], keys[b + 1] = cells[b], keys[b]
                b -= 1
            cells[b + 1], keys[b + 1] = j, d
        return
    # Heapsort: a max-heap by (distance, cell), then the largest moved to the end in turn
    for start in range(m // 2 - 1, -1, -1):
        _sift_max(cells, keys, start, m)
    for end in range(m - 1, 0, -1):
        cells[0], cells[end] = cells[end], cells[0]
        keys[0], keys[end] = keys[end], keys[0]
        _sift_max(cells, keys, 0, end)


@numba.njit(cache=True, inline="always")
def _sift_max(cells, keys, i, size):  # noqa: ANN001, ANN202 (numba kernel)
    node, nd = cells[i], keys[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _before(keys[c], cells[c], keys[c + 1], cells[c + 1]):
            c += 1
        if not _before(nd, node, keys[c], cells[c]):
            break
        cells[i], keys[i] = cells[c], keys[c]
        i = c
    cells[i], keys[i] = node, nd


@numba.njit(cache=True)
def _dijkstra_buckets(
    open_: np.ndarray,
    sources: np.ndarray,
    source_cost: np.ndarray,
    max_cost: float,
    dist: np.ndarray,
    anchor: np.ndarray,
) -> None:
    """``_dijkstra`` without step weights, for seed costs in [0, 2^40): the same cells settled
    in the same (distance, flat index) order, so the same distances and anchors, from a bucket
    queue instead of a heap (half the time).

    Every step costs at least one cell, so a bucket narrower than a cell gets no entry while
    its cells are settled: when a bucket's turn comes its distances are final, and settling
    them sorted by (distance, index) is the heap's order. Entries are singly linked lists
    in a pool (one per cell and bucket it entered; a cell that improves within its bucket
    keeps its entry), stale ones (the cell improved into an earlier bucket) are skipped.
    Arrays are sized once for the worst case and never reassigned: numba keeps those loops
    tight, where a growing array would cost a reference count per access.

    From a single seed (the robot's cost-to-go) a bucket is settled unsorted, which saves
    some 40 % of the time: no settle relaxes a cell of its own bucket, so every distance is
    the minimum of the same rounded sums whatever the order within it, and every anchor is
    the seed.
    """
    h, w = open_.shape
    n = h * w
    of = open_.reshape(-1)
    dflat = dist.reshape(-1)
    aflat = anchor.reshape(-1)
    # Seed as the heap kernel does, then take the seeds in bucket order
    ns = sources.shape[0]
    seeds_c = np.empty(ns, np.int64)
    seed_cost = np.empty(ns, np.float64)
    m = 0
    for k in range(ns):
        s = sources[k]
        if source_cost[k] < dflat[s]:
            dflat[s] = source_cost[k]
            aflat[s] = s
            seeds_c[m] = s
            seed_cost[m] = source_cost[k]
            m += 1
    _sort_by_key(seeds_c, seed_cost, m)  # by cost, so by bucket
    seeds_b = np.empty(m, np.int64)
    for k in range(m):
        seeds_b[k] = _bucket(seed_cost[k])
    # Entry pool (each push is a strict improvement: at most 8 per cell) with a free list
    entry_cell = np.empty(8 * n + 1, np.int64)
    entry_next = np.empty(8 * n + 1, np.int64)
    head = np.full(_RING, -1, np.int64)
    free, used, pending = -1, 0, 0
    cells = np.empty(n + ns + 1, np.int64)  # one bucket's cells: one live entry per cell
    keys = np.empty(n + ns + 1, np.float64)
    si = 0
    cur = seeds_b[0] if m > 0 else 0
    drs = (-1, 1, 0, 0, -1, -1, 1, 1)
    dcs = (0, 0, -1, 1, -1, 1, -1, 1)
    while pending > 0 or si < m:
        if pending == 0 and seeds_b[si] > cur:
            cur = seeds_b[si]
        slot = cur & (_RING - 1)
        # The bucket's live cells: its entries and seeds whose distance is still in it
        cnt = 0
        e = head[slot]
        head[slot] = -1
        while e >= 0 or (si < m and seeds_b[si] <= cur):
            if e >= 0:
                j = entry_cell[e]
                nxt = entry_next[e]
                entry_next[e] = free
                free = e
                e = nxt
                pending -= 1
            else:
                j = seeds_c[si]
                si += 1
            if _bucket(dflat[j]) == cur:
                cells[cnt] = j
                keys[cnt] = dflat[j]
                cnt += 1
        if m > 1:
            _sort_by_key(cells, keys, cnt)
        # Settle them in (distance, index) order, relaxing the neighbours into later buckets
        # (from one seed, in any order: see the docstring)
        prev = -1
        for q in range(cnt):
            idx = cells[q]
            if idx == prev:
                continue  # a source given twice
            prev = idx
            d = keys[q]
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
                nd = d + step
                old = dflat[j]
                if nd < old and nd <= max_cost:
                    dflat[j] = nd
                    aflat[j] = aflat[idx]
                    b = _bucket(nd)
                    if old < np.inf and _bucket(old) == b:
                        continue  # its entry in this bucket reads the new distance
                    if free >= 0:
                        ne = free
                        free = entry_next[ne]
                    else:
                        ne = used
                        used += 1
                    entry_cell[ne] = j
                    entry_next[ne] = head[b & (_RING - 1)]
                    head[b & (_RING - 1)] = ne
                    pending += 1
        cur += 1


def _run_dijkstra(
    open_: np.ndarray,
    step_weight: np.ndarray | None,
    sources: np.ndarray,
    source_cost: np.ndarray,
    max_cost: float,
    dist: np.ndarray,
    anchor: np.ndarray,
) -> None:
    """The bucket queue where it applies (no step weights, seed costs in [0, 2^40)), else the
    heap; both give the same result."""
    seeded = source_cost[source_cost < np.inf]
    if step_weight is None and not (seeded < 0).any() and not (seeded >= _MAX_SEED).any():
        _dijkstra_buckets(open_, sources, source_cost, max_cost, dist, anchor)
    else:
        weight = _NO_WEIGHT if step_weight is None else step_weight
        _dijkstra(open_, weight, sources, source_cost, max_cost, dist, anchor)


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
    weight = None if step_weight is None else np.ascontiguousarray(step_weight, np.float64)
    dist = np.full((h, w), np.inf)
    anchor = np.full((h, w), -1, dtype=np.int64)
    _run_dijkstra(open_, weight, flat, cost0, float(max_cost), dist, anchor)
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
        _run_dijkstra(open_, None, src, np.zeros(len(src)), max_m / resolution, dist, anchor)
    return reachable, extend_into, dist, anchor
