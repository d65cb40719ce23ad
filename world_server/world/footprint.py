"""Planar footprints of world bodies: polygons, distances and exact rasterisation.

Generation needs distances between obstacles (the gap rule), the start poses need clearances,
and the ground-truth grid needs cells marked exactly where a body stands. All three work on the
same description: each part seen from above is a rotated rectangle or a circle in world
coordinates (``Footprint``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world_server.world.spec import Obstacle, Part, WorldSpec

CIRCLE_SIDES = 16


@dataclass(frozen=True)
class Footprint:
    """A part seen from above, in world coordinates: a rotated rectangle or a circle."""

    shape: str  # "box" or "cylinder"
    cx: float
    cy: float
    yaw: float
    hx: float  # half length along the part's x (radius for a circle)
    hy: float

    @property
    def bound_radius(self) -> float:
        return math.hypot(self.hx, self.hy) if self.shape == "box" else self.hx

    def polygon(self) -> np.ndarray:
        """Vertices [k, 2], counter-clockwise; circles are circumscribed polygons (conservative)."""
        if self.shape == "box":
            local = np.array(
                [[-self.hx, -self.hy], [self.hx, -self.hy], [self.hx, self.hy], [-self.hx, self.hy]]
            )
        else:
            a = (np.arange(CIRCLE_SIDES) + 0.5) * (2 * np.pi / CIRCLE_SIDES)
            r = self.hx / math.cos(math.pi / CIRCLE_SIDES)
            local = r * np.stack([np.cos(a), np.sin(a)], axis=1)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + (self.cx, self.cy)

    def signed_distance(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Exact signed distance from points to the footprint (negative inside)."""
        dx, dy = px - self.cx, py - self.cy
        if self.shape == "cylinder":
            return np.hypot(dx, dy) - self.hx
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        qx = np.abs(c * dx + s * dy) - self.hx
        qy = np.abs(-s * dx + c * dy) - self.hy
        outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
        return outside + np.minimum(np.maximum(qx, qy), 0.0)

    def area(self) -> float:
        return 4.0 * self.hx * self.hy if self.shape == "box" else math.pi * self.hx**2


def part_footprint(part: Part, *, x: float, y: float, yaw: float) -> Footprint:
    """Footprint of ``part`` on a body at planar pose (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    ox, oy = part.offset[0], part.offset[1]
    return Footprint(
        part.shape,
        x + c * ox - s * oy,
        y + s * ox + c * oy,
        yaw + part.yaw,
        part.half_extents[0],
        part.half_extents[1],
    )


def obstacle_footprints(obstacle: Obstacle) -> list[Footprint]:
    return [part_footprint(p, x=obstacle.x, y=obstacle.y, yaw=obstacle.yaw) for p in obstacle.parts]


def wall_footprints(spec: WorldSpec) -> list[Footprint]:
    return [part_footprint(p, x=0.0, y=0.0, yaw=0.0) for p in spec.walls]


def all_footprints(spec: WorldSpec) -> list[Footprint]:
    fps = wall_footprints(spec)
    for o in spec.obstacles:
        fps.extend(obstacle_footprints(o))
    return fps


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull [k, 2] counter-clockwise (Andrew's monotone chain; small inputs)."""
    pts = sorted(set(map(tuple, np.round(points, 12).tolist())))
    if len(pts) <= 2:
        return np.array(pts, dtype=float)

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def hull_of(footprints: list[Footprint]) -> np.ndarray:
    """Convex hull of several footprints: conservative outline of a multi-part obstacle."""
    if len(footprints) == 1:
        return footprints[0].polygon()  # already convex and counter-clockwise
    return convex_hull(np.concatenate([f.polygon() for f in footprints]))


def _next(poly: np.ndarray) -> np.ndarray:
    """Each vertex's successor (cheaper than np.roll on tiny arrays)."""
    return np.concatenate([poly[1:], poly[:1]])


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [n, m] from points p [n, 2] to segments a[m]->b[m]."""
    ab = b - a
    ap = p[:, None, :] - a[None, :, :]
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / denom, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=2)


def _separated(p: np.ndarray, q: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons."""
    for poly in (p, q):
        edges = _next(poly) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        pp, qq = p @ normals.T, q @ normals.T
        if np.any((pp.max(axis=0) < qq.min(axis=0)) | (qq.max(axis=0) < pp.min(axis=0))):
            return True
    return False


def polygon_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Distance between two convex polygons, 0 when they touch or overlap."""
    if not _separated(p, q):
        return 0.0
    d1 = _point_segment_distance(p, q, _next(q)).min()
    d2 = _point_segment_distance(q, p, _next(p)).min()
    return float(min(d1, d2))


def point_polygon_distance(point: tuple[float, float], poly: np.ndarray) -> float:
    """Distance from a point to a convex polygon, 0 inside."""
    p = np.asarray(point, dtype=float)
    edges = _next(poly) - poly
    cross = edges[:, 0] * (p[1] - poly[:, 1]) - edges[:, 1] * (p[0] - poly[:, 0])
    if np.all(cross >= 0):
        return 0.0
    return float(_point_segment_distance(p[None], poly, _next(poly)).min())


def points_polygon_distance(px: np.ndarray, py: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distances from points (flat arrays) to a convex polygon, 0 inside."""
    pts = np.stack([np.ravel(px), np.ravel(py)], axis=1).astype(float)
    nxt = _next(poly)
    edges = nxt - poly
    cross = edges[None, :, 0] * (pts[:, None, 1] - poly[None, :, 1]) - edges[None, :, 1] * (
        pts[:, None, 0] - poly[None, :, 0]
    )
    d = _point_segment_distance(pts, poly, nxt).min(axis=1)
    d[np.all(cross >= 0, axis=1)] = 0.0
    return d


def rasterize(
    footprints: list[Footprint],
    *,
    shape: tuple[int, int],
    origin: tuple[float, float],
    resolution: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Mark cells whose centre lies inside (or on the edge of) any footprint.

    Cell (row, col) has its centre at ``origin + ((col + 0.5) * res, (row + 0.5) * res)``. Only
    the window around each footprint is tested, so the cost grows with the bodies, not the grid.
    """
    rows, cols = shape
    grid = np.zeros(shape, dtype=bool) if out is None else out
    eps = 1e-9
    for f in footprints:
        # Window of cells that may hold the footprint
        r = f.bound_radius
        c0 = max(int(math.floor((f.cx - r - origin[0]) / resolution - 0.5)), 0)
        c1 = min(int(math.ceil((f.cx + r - origin[0]) / resolution - 0.5)) + 1, cols)
        r0 = max(int(math.floor((f.cy - r - origin[1]) / resolution - 0.5)), 0)
        r1 = min(int(math.ceil((f.cy + r - origin[1]) / resolution - 0.5)) + 1, rows)
        if c0 >= c1 or r0 >= r1:
            continue
        # Exact inside test at the cell centres of the window
        xs = origin[0] + (np.arange(c0, c1) + 0.5) * resolution
        ys = origin[1] + (np.arange(r0, r1) + 0.5) * resolution
        inside = f.signed_distance(xs[None, :], ys[:, None]) <= eps
        grid[r0:r1, c0:c1] |= inside
    return grid


def footprint_area(footprints: list[Footprint], *, resolution: float = 0.01) -> float:
    """Area of the union of footprints (exact for one part, rasterised for several)."""
    if len(footprints) == 1:
        return footprints[0].area()
    hull = hull_of(footprints)
    lo, hi = hull.min(axis=0) - resolution, hull.max(axis=0) + resolution
    n = np.ceil((hi - lo) / resolution).astype(int)
    grid = rasterize(
        footprints, shape=(int(n[1]), int(n[0])), origin=(lo[0], lo[1]), resolution=resolution
    )
    return float(grid.sum()) * resolution**2
