"""Rejection sampling of obstacles in a region, and the pass that keeps free space connected.

Shared by every world kind that scatters bodies (obstacles on an open floor, debris fields,
furniture in rooms). A candidate is accepted when its convex outline lies inside the region,
keeps its clearance from the keep-out shapes (start discs, door approaches) and lies at least
``gap`` from every other obstacle's outline, so a robot fits between any two. With
``touch=True`` a candidate may instead overlap others: overlapping bodies form one pile, and the
gap rule still holds between separate piles. Covered area is counted on a raster of the union,
so overlaps are not counted twice.

The connectivity pass rasterises everything, inflates it by the robot radius and drops the
obstacle nearest each free region other than the largest until one region is left (a pocket
inside a pile would otherwise count as floor no robot can reach).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from world_server.world.catalog import CORE_RADIUS_M
from world_server.world.footprint import (
    Footprint,
    hull_of,
    part_footprint,
    point_polygon_distance,
    points_polygon_distance,
    polygon_distance,
    rasterize,
)
from world_server.world.spec import Obstacle, Part, WorldSpec

MAX_CONSECUTIVE_FAILS = 400  # placement stops after this many rejections in a row
PROPOSAL_RES_M = 0.2  # cell size of the grid that proposes candidate centres
AREA_RES_M = 0.05  # cell size of the raster that counts covered area
PILE_SHARE = 0.7  # with piles allowed, this share of candidates is drawn next to a placed one
MIN_NEW_SHARE = 0.4  # a body must add this share of its own footprint to the covered area
NEAR_STRAY_M = 3.0  # an obstacle farther than this from a stray region did not wall it off

Sampler = Callable[[np.random.Generator], tuple[str, tuple[Part, ...]]]


@dataclass
class Placed:
    """An accepted obstacle with its outline, bounding reach and footprints."""

    obstacle: Obstacle
    hull: np.ndarray
    reach: float  # radius around (x, y) that holds the hull
    footprints: list[Footprint]


@dataclass
class KeepOut:
    """A convex polygon (or a point [1, 2]) no obstacle outline may come within ``clearance``."""

    shape: np.ndarray
    clearance: float


@dataclass
class Region:
    """Where obstacles go: outlines stay ``edge_gap`` inside ``bounds`` (xmin, ymin, xmax, ymax)."""

    bounds: tuple[float, float, float, float]
    edge_gap: float
    keep_out: list[KeepOut] = field(default_factory=list)


class _Proposal:
    """Cells where a candidate's centre may still go, so sampling skips certain rejections.

    A candidate whose centre lies within ``gap + CORE_RADIUS_M`` of a placed outline (or inside
    a keep-out) is always rejected; such cells are closed. Only cells wholly inside such a
    region are closed, so sampling uniformly in the open cells is plain rejection sampling with
    fewer wasted draws (it matters near saturation, where most uniform draws would fail).
    """

    def __init__(self, lo: tuple[float, float], hi: tuple[float, float], resolution: float):
        self.lo, self.hi, self.res = lo, hi, resolution
        nx = max(int(math.ceil((hi[0] - lo[0]) / resolution)), 1)
        ny = max(int(math.ceil((hi[1] - lo[1]) / resolution)), 1)
        self.open = np.ones((ny, nx), dtype=bool)
        self._flat: np.ndarray | None = None
        self._half_diag = resolution * math.sqrt(0.5)

    def _window(self, xmin: float, ymin: float, xmax: float, ymax: float):
        ny, nx = self.open.shape
        c0 = max(int(math.floor((xmin - self.lo[0]) / self.res)), 0)
        c1 = min(int(math.ceil((xmax - self.lo[0]) / self.res)), nx)
        r0 = max(int(math.floor((ymin - self.lo[1]) / self.res)), 0)
        r1 = min(int(math.ceil((ymax - self.lo[1]) / self.res)), ny)
        xs = self.lo[0] + (np.arange(c0, c1) + 0.5) * self.res
        ys = self.lo[1] + (np.arange(r0, r1) + 0.5) * self.res
        return r0, r1, c0, c1, xs, ys

    def close_near(self, poly: np.ndarray, dist: float) -> None:
        """Close cells lying wholly within ``dist`` of a convex polygon (or a point)."""
        reach = dist - self._half_diag
        if reach <= 0:
            return
        lo, hi = poly.min(axis=0) - reach, poly.max(axis=0) + reach
        r0, r1, c0, c1, xs, ys = self._window(lo[0], lo[1], hi[0], hi[1])
        if r0 >= r1 or c0 >= c1:
            return
        gx, gy = np.meshgrid(xs, ys)
        if len(poly) == 1:
            d = np.hypot(gx - poly[0, 0], gy - poly[0, 1])
        else:
            d = points_polygon_distance(gx, gy, poly).reshape(gx.shape)
        self.open[r0:r1, c0:c1] &= d >= reach
        self._flat = None

    def sample(self, rng: np.random.Generator) -> tuple[float, float] | None:
        if self._flat is None:
            self._flat = np.flatnonzero(self.open)
        if len(self._flat) == 0:
            return None
        k = int(self._flat[int(rng.integers(len(self._flat)))])
        row, col = divmod(k, self.open.shape[1])
        u, v = rng.uniform(0.0, 1.0, 2)
        return (self.lo[0] + (col + u) * self.res, self.lo[1] + (row + v) * self.res)


class AreaCounter:
    """Covered floor on a fine raster of one region: the area a new body adds to the union."""

    def __init__(self, bounds: tuple[float, float, float, float], resolution: float = AREA_RES_M):
        x0, y0, x1, y1 = bounds
        self.origin = (x0, y0)
        self.res = resolution
        shape = (
            max(int(math.ceil((y1 - y0) / resolution)), 1),
            max(int(math.ceil((x1 - x0) / resolution)), 1),
        )
        self.grid = np.zeros(shape, dtype=bool)
        self._cells = 0

    def added(self, footprints: list[Footprint]) -> tuple[float, tuple[slice, slice, np.ndarray]]:
        """Area [m^2] the footprints add, and their raster window to ``commit``."""
        rows, cols = self.grid.shape
        lo = np.min([(f.cx - f.bound_radius, f.cy - f.bound_radius) for f in footprints], axis=0)
        hi = np.max([(f.cx + f.bound_radius, f.cy + f.bound_radius) for f in footprints], axis=0)
        c0 = max(int(math.floor((lo[0] - self.origin[0]) / self.res)) - 1, 0)
        r0 = max(int(math.floor((lo[1] - self.origin[1]) / self.res)) - 1, 0)
        c1 = min(int(math.ceil((hi[0] - self.origin[0]) / self.res)) + 1, cols)
        r1 = min(int(math.ceil((hi[1] - self.origin[1]) / self.res)) + 1, rows)
        window = (slice(r0, max(r1, r0)), slice(c0, max(c1, c0)))
        origin = (self.origin[0] + c0 * self.res, self.origin[1] + r0 * self.res)
        shape = (max(r1 - r0, 0), max(c1 - c0, 0))
        mask = rasterize(footprints, shape=shape, origin=origin, resolution=self.res)
        area = float((mask & ~self.grid[window]).sum()) * self.res**2
        return area, (window[0], window[1], mask)

    def commit(self, added: tuple[slice, slice, np.ndarray]) -> None:
        rs, cs, mask = added
        self._cells += int((mask & ~self.grid[rs, cs]).sum())
        self.grid[rs, cs] |= mask

    @property
    def area(self) -> float:
        return self._cells * self.res**2


def place(
    region: Region,
    *,
    sample: Sampler,
    target_m2: float,
    gap: float,
    rng: np.random.Generator,
    touch: bool = False,
    placed: Sequence[Placed] = (),
    counter: AreaCounter | None = None,
) -> tuple[list[Placed], AreaCounter]:
    """Add obstacles to ``placed`` until they cover ``target_m2`` of the region or none fits.

    ``sample(rng)`` draws a kind and its parts; the pose is drawn here. Returns every obstacle
    (the given ones first) and the area counter (its ``area`` is the union covered).
    """
    x0, y0, x1, y1 = region.bounds
    eg = region.edge_gap
    out = list(placed)
    counter = counter if counter is not None else AreaCounter(region.bounds)
    if target_m2 <= 0 or x1 - x0 <= 2 * eg or y1 - y0 <= 2 * eg:
        return out, counter

    # Candidate centres: closed inside keep-outs and (spaced placement) near placed outlines
    proposal = _Proposal((x0 + eg, y0 + eg), (x1 - eg, y1 - eg), PROPOSAL_RES_M)
    for k in region.keep_out:
        proposal.close_near(k.shape, k.clearance)
    if not touch:
        for p in out:
            proposal.close_near(p.hull, gap + CORE_RADIUS_M)
    pos = np.array([(p.obstacle.x, p.obstacle.y) for p in out], dtype=float).reshape(-1, 2)
    reach = np.array([p.reach for p in out], dtype=float)

    fails = 0
    max_fails = MAX_CONSECUTIVE_FAILS * (3 if touch else 1)
    while counter.area < target_m2 and fails < max_fails:
        fails += 1
        # Draw a candidate: kind, shape, pose
        if touch and len(out) and rng.random() < PILE_SHARE:
            # Grow a pile: a centre within reach of a placed obstacle's centre
            j = int(rng.integers(len(out)))
            ang, dist = rng.uniform(0.0, 2 * np.pi), rng.uniform(0.0, 1.0) * (reach[j] + 0.3)
            x, y = float(pos[j, 0] + dist * np.cos(ang)), float(pos[j, 1] + dist * np.sin(ang))
        else:
            xy = proposal.sample(rng)
            if xy is None:
                break
            x, y = float(xy[0]), float(xy[1])
        kind, parts = sample(rng)
        yaw = float(rng.uniform(0.0, 2.0 * np.pi))
        fps = [part_footprint(q, x=x, y=y, yaw=yaw) for q in parts]
        hull = hull_of(fps)

        # Region edges: the outline stays edge_gap inside them
        lo, hi = hull.min(axis=0), hull.max(axis=0)
        if lo[0] < x0 + eg or lo[1] < y0 + eg or hi[0] > x1 - eg or hi[1] > y1 - eg:
            continue
        # Keep-outs (bounding circles screen first)
        r = float(np.hypot(hull[:, 0] - x, hull[:, 1] - y).max())
        if any(_too_close(k, hull, x=x, y=y, r=r) for k in region.keep_out):
            continue
        # Other obstacles: a gap between outlines, or (piles) an overlap
        near = np.nonzero(np.hypot(pos[:, 0] - x, pos[:, 1] - y) < reach + r + gap)[0]
        dists = [polygon_distance(hull, out[k].hull) for k in near]
        if any(0.0 < d < gap if touch else d < gap for d in dists):
            continue
        # Do not overshoot the requested area by more than half this obstacle
        area, mask = counter.added(fps)
        if area < MIN_NEW_SHARE * mask[2].sum() * counter.res**2:
            continue  # mostly inside a pile already: adds bodies, not cover
        if counter.area + 0.5 * area > target_m2:
            continue

        out.append(Placed(Obstacle(kind, x, y, yaw, parts), hull, r, fps))
        counter.commit(mask)
        pos = np.vstack([pos, (x, y)])
        reach = np.append(reach, r)
        if not touch:
            proposal.close_near(hull, gap + CORE_RADIUS_M)
        fails = 0
    return out, counter


def _too_close(k: KeepOut, hull: np.ndarray, *, x: float, y: float, r: float) -> bool:
    if len(k.shape) == 1:
        c = (float(k.shape[0, 0]), float(k.shape[0, 1]))
        return math.hypot(c[0] - x, c[1] - y) < r + k.clearance and (
            point_polygon_distance(c, hull) < k.clearance
        )
    lo, hi = k.shape.min(axis=0) - k.clearance, k.shape.max(axis=0) + k.clearance
    if x + r < lo[0] or x - r > hi[0] or y + r < lo[1] or y - r > hi[1]:
        return False
    return polygon_distance(hull, k.shape) < k.clearance


def near_rect(keep_out: list[KeepOut], rect: tuple[float, float, float, float]) -> list[KeepOut]:
    """The keep-outs that reach into a rectangle."""
    x0, y0, x1, y1 = rect
    out = []
    for k in keep_out:
        lo, hi = k.shape.min(axis=0) - k.clearance, k.shape.max(axis=0) + k.clearance
        if lo[0] <= x1 and hi[0] >= x0 and lo[1] <= y1 and hi[1] >= y0:
            out.append(k)
    return out


def free_components(
    spec: WorldSpec,
    fixed: list[Footprint],
    placed: Sequence[Placed],
    *,
    robot_radius_m: float,
    resolution: float,
    margin: float = 0.0,
) -> tuple[np.ndarray, int, tuple[float, float]]:
    """Labels of the free space where the robot's centre fits (clearance above its radius plus
    ``margin``, 8-connected), their count and the grid origin (the truth grid's lattice)."""
    w, h = spec.size
    shape = (int(math.ceil(h / resolution)), int(math.ceil(w / resolution)))
    origin = (-w / 2, -h / 2)
    fps = list(fixed)
    for p in placed:
        fps.extend(p.footprints)
    occ = rasterize(fps, shape=shape, origin=origin, resolution=resolution)
    dist = ndimage.distance_transform_edt(~occ) * resolution
    labels, n = ndimage.label(dist > robot_radius_m + margin, structure=np.ones((3, 3), dtype=bool))
    return labels, n, origin


def stray_points(
    spec: WorldSpec,
    fixed: list[Footprint],
    placed: Sequence[Placed],
    *,
    robot_radius_m: float,
    resolution: float,
) -> list[tuple[float, float]]:
    """One world point in each free region other than the largest (empty when connected).

    Regions are looked for twice: on the raster as it is (what the truth grid at this
    resolution shows) and with the clearance raised by half a cell's diagonal (the raster's
    error), so neither a speck nor a passage narrower than it looks is left."""
    points = []
    for margin in (0.0, resolution * math.sqrt(0.5)):
        labels, n, origin = free_components(
            spec,
            fixed,
            placed,
            robot_radius_m=robot_radius_m,
            resolution=resolution,
            margin=margin,
        )
        if n <= 1:
            continue
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        main = int(np.argmax(sizes))
        for lab in range(1, n + 1):
            if lab == main:
                continue
            rr, cc = np.nonzero(labels == lab)
            k = len(rr) // 2
            points.append(
                (origin[0] + (cc[k] + 0.5) * resolution, origin[1] + (rr[k] + 0.5) * resolution)
            )
    return points


def connect(
    spec: WorldSpec,
    fixed: list[Footprint],
    placed: list[Placed],
    *,
    robot_radius_m: float,
    resolution: float,
) -> tuple[list[Placed], int]:
    """Drop the obstacle nearest each stray free region until the free space is connected.

    ``fixed`` (walls, closed doors) is never dropped. Returns the kept obstacles and how many
    were dropped.
    """
    dropped = 0
    while placed:
        strays = stray_points(
            spec, fixed, placed, robot_radius_m=robot_radius_m, resolution=resolution
        )
        if not strays:
            break
        drop = set()
        for pt in strays:
            dists = [point_polygon_distance(pt, q.hull) for q in placed]
            k = int(np.argmin(dists))
            if dists[k] <= NEAR_STRAY_M:
                drop.add(k)
        if not drop:
            break  # the strays are the fixed bodies' own (walls): nothing loose to drop
        placed = [p for k, p in enumerate(placed) if k not in drop]
        dropped += len(drop)
    return placed, dropped
