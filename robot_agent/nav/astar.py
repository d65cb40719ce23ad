"""Cost-aware 8-connected A* over the inflated costmap (the seed's global planner).

Moving into cell ``b`` over a step of length ``l`` (1 or sqrt 2 cells) costs
``l * (1 + cost_weight * cost[b] / 252)``; cells with ``cost >= lethal_threshold`` are walls, and a
diagonal step may not cut the corner of a wall cell. The octile distance never overestimates that
cost, so A* returns an optimal path (``heuristic_weight`` > 1 trades optimality for speed).

The search runs in numba (``cache=True``: compiled once per machine, loaded from disk after) with
an indexed binary heap that supports decrease-key, so the heap never holds more than one entry per
cell: a corner-to-corner search over 600 x 600 cells is a few tens of milliseconds where the
obvious ``heapq`` loop takes seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

_SQRT2 = math.sqrt(2.0)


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


@njit(cache=True)
def _astar_kernel(cost, threshold, cost_weight, h_weight, start, goal):  # noqa: ANN001, ANN202
    # Work on a copy padded with a wall ring: no bounds checks in the inner loop
    rows, cols = cost.shape
    pc = cols + 2
    n = (rows + 2) * pc
    flat = np.full(n, 255, dtype=np.uint8)
    for r in range(rows):
        for c in range(cols):
            flat[(r + 1) * pc + c + 1] = cost[r, c]
    thr = min(threshold, 255)
    s = (start // cols + 1) * pc + start % cols + 1
    t = (goal // cols + 1) * pc + goal % cols + 1
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int32)
    status = np.zeros(n, dtype=np.uint8)  # 0 unseen, 1 open, 2 closed
    heap = np.empty(n, dtype=np.int32)
    hf = np.empty(n)
    hg = np.empty(n)
    pos = np.empty(n, dtype=np.int32)
    off = np.array([-pc, pc, -1, 1, -pc - 1, -pc + 1, pc - 1, pc + 1])
    dr = np.array([-1, 1, 0, 0, -1, -1, 1, 1])
    dc = np.array([0, 0, -1, 1, -1, 1, -1, 1])
    step = np.array([1.0, 1.0, 1.0, 1.0, _SQRT2, _SQRT2, _SQRT2, _SQRT2])
    tr, tc = t // pc, t % pc
    scale = cost_weight / 252.0
    octile = _SQRT2 - 1.0

    # Seed the open set with the start
    g[s] = 0.0
    ddr, ddc = abs(s // pc - tr), abs(s % pc - tc)
    heap[0], hf[0], hg[0], pos[s] = s, h_weight * (max(ddr, ddc) + octile * min(ddr, ddc)), 0.0, 0
    status[s] = 1
    size = 1
    expanded = 0

    while size > 0:
        # Pop the best open cell
        cur = heap[0]
        size -= 1
        if size > 0:
            heap[0], hf[0], hg[0] = heap[size], hf[size], hg[size]
            pos[heap[0]] = 0
            _sift_down(heap, hf, hg, pos, 0, size)
        status[cur] = 2
        expanded += 1
        if cur == t:
            break
        r, c = cur // pc, cur % pc
        gcur = g[cur]

        # Relax the 8 neighbours
        for k in range(8):
            nb = cur + off[k]
            if status[nb] == 2 or flat[nb] >= thr:
                continue
            if k >= 4 and (flat[cur + dr[k] * pc] >= thr or flat[cur + dc[k]] >= thr):
                continue  # no corner cutting
            cand = gcur + step[k] * (1.0 + scale * flat[nb])
            if cand >= g[nb]:
                continue
            g[nb] = cand
            parent[nb] = cur
            ddr, ddc = abs(r + dr[k] - tr), abs(c + dc[k] - tc)
            fnew = cand + h_weight * (max(ddr, ddc) + octile * min(ddr, ddc))
            if status[nb] == 1:
                i = pos[nb]
            else:
                status[nb] = 1
                i = size
                size += 1
            heap[i], hf[i], hg[i] = nb, fnew, cand
            pos[nb] = i
            _sift_up(heap, hf, hg, pos, i)

    if status[t] != 2:
        return np.empty(0, dtype=np.int64), np.inf, expanded

    # Walk the parents back to the start, unpadding the indices
    length = 1
    node = t
    while node != s:
        node = parent[node]
        length += 1
    path = np.empty(length, dtype=np.int64)
    node = t
    for i in range(length - 1, -1, -1):
        path[i] = (node // pc - 1) * cols + node % pc - 1
        node = parent[node]
    return path, g[t], expanded


def astar_cells(
    cost: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    lethal_threshold: int = 253,
    cost_weight: float = 3.0,
    heuristic_weight: float = 1.0,
) -> tuple[np.ndarray, float, int] | None:
    """A* between two cells (row, col) of a uint8 costmap.

    Returns ``(path [K, 2] int rows/cols from start to goal, cost in cell units, expanded)`` or
    None when the goal cannot be reached. Start and goal must be free (see ``AStarPlanner`` for
    snapping).
    """
    rows, cols = cost.shape
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(f"{name} cell {(r, c)} outside the {rows}x{cols} grid")
        if cost[r, c] >= lethal_threshold:
            return None
    grid = np.ascontiguousarray(cost, dtype=np.uint8)
    flat, total, expanded = _astar_kernel(
        grid,
        int(lethal_threshold),
        float(cost_weight),
        float(heuristic_weight),
        int(start[0]) * cols + int(start[1]),
        int(goal[0]) * cols + int(goal[1]),
    )
    if flat.size == 0:
        return None
    return np.stack(np.divmod(flat, cols), axis=1), float(total), int(expanded)


def snap_to_free(
    cost: np.ndarray, cell: tuple[int, int], *, radius_cells: int, lethal_threshold: int
) -> tuple[int, int] | None:
    """The free cell nearest to ``cell`` (which may lie outside the grid) within the radius."""
    rows, cols = cost.shape
    r, c = cell
    if 0 <= r < rows and 0 <= c < cols and cost[r, c] < lethal_threshold:
        return r, c
    r0, r1 = max(r - radius_cells, 0), min(r + radius_cells + 1, rows)
    c0, c1 = max(c - radius_cells, 0), min(c + radius_cells + 1, cols)
    if r0 >= r1 or c0 >= c1:
        return None
    window = cost[r0:r1, c0:c1] < lethal_threshold
    rr, cc = np.nonzero(window)
    if rr.size == 0:
        return None
    d2 = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
    best = int(np.argmin(d2))
    if d2[best] > radius_cells**2:
        return None
    return int(rr[best] + r0), int(cc[best] + c0)


@dataclass(frozen=True)
class PlanResult:
    """A global path. ``xy`` are cell centres except that the last point is the goal itself
    when the goal did not need snapping."""

    cells: np.ndarray  # [K, 2] int (row, col)
    xy: np.ndarray  # [K, 2] float (x, y) in metres
    cost: float  # in metres-equivalent (cell cost units times resolution)
    expanded: int
    start_snapped: bool
    goal_snapped: bool

    @property
    def goal_xy(self) -> np.ndarray:
        return self.xy[-1]

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.xy, axis=0), axis=1).sum())


class AStarPlanner:
    """World-frame wrapper of ``astar_cells``: metres in, metres out, with start/goal snapping.

    Snapping matters in practice: a robot that brushed an obstacle sits in inscribed cells, and
    an exploration goal on a frontier often lies in inflation of a wall; move_base's planners
    look for the nearest valid cell in the same way (``default_tolerance``).
    """

    def __init__(
        self,
        *,
        lethal_threshold: int = 253,
        cost_weight: float = 3.0,
        heuristic_weight: float = 1.0,
        snap_radius_m: float = 0.6,
    ) -> None:
        self.lethal_threshold = lethal_threshold
        self.cost_weight = cost_weight
        self.heuristic_weight = heuristic_weight
        self.snap_radius_m = snap_radius_m

    def plan(
        self,
        cost: np.ndarray,
        *,
        origin: tuple[float, float],
        resolution: float,
        start_xy: tuple[float, float],
        goal_xy: tuple[float, float],
    ) -> PlanResult | None:
        """Path from ``start_xy`` to ``goal_xy`` or None when no path exists."""
        ox, oy = origin
        radius = int(math.ceil(self.snap_radius_m / resolution))

        def to_cell(p: tuple[float, float]) -> tuple[int, int]:
            row, col = (p[1] - oy) / resolution, (p[0] - ox) / resolution
            return int(math.floor(row)), int(math.floor(col))

        s_raw, g_raw = to_cell(start_xy), to_cell(goal_xy)
        s = snap_to_free(cost, s_raw, radius_cells=radius, lethal_threshold=self.lethal_threshold)
        g = snap_to_free(cost, g_raw, radius_cells=radius, lethal_threshold=self.lethal_threshold)
        if s is None or g is None:
            return None
        found = astar_cells(
            cost,
            s,
            g,
            lethal_threshold=self.lethal_threshold,
            cost_weight=self.cost_weight,
            heuristic_weight=self.heuristic_weight,
        )
        if found is None:
            return None
        cells, total, expanded = found
        xy = np.empty((len(cells), 2))
        xy[:, 0] = ox + (cells[:, 1] + 0.5) * resolution
        xy[:, 1] = oy + (cells[:, 0] + 0.5) * resolution
        goal_snapped = g != g_raw
        if not goal_snapped:
            xy[-1] = goal_xy
        return PlanResult(
            cells=cells,
            xy=xy,
            cost=total * resolution,
            expanded=expanded,
            start_snapped=s != s_raw,
            goal_snapped=goal_snapped,
        )


GLOBAL_PLANNERS: dict[str, type[AStarPlanner]] = {"astar": AStarPlanner}
