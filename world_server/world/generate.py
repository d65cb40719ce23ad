"""Random world generation from a ``WorldConfig`` and a seed.

Obstacles are placed by rejection sampling until their footprints cover the requested share of
the floor. Every candidate must keep ``gap`` metres from the walls and from every other obstacle
(measured between convex outlines, so a robot fits between any two), and stay out of the discs
kept free around all three start-layout centres, so one world serves every start layout. A final
check rasterises the floor, inflates the obstacles by the robot radius and drops obstacles until
the free space is one connected region (a pocket inside a rubble pile would otherwise count as
floor no robot can reach).

The terrain and the obstacles draw from separate child streams of the seed, so changing the
terrain settings leaves the obstacle layout alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from usar_swarm.base.config.models import TeamConfig, WorldConfig

from .catalog import CORE_RADIUS_M, get_kind
from .footprint import (
    Footprint,
    footprint_area,
    hull_of,
    obstacle_footprints,
    part_footprint,
    point_polygon_distance,
    points_polygon_distance,
    polygon_distance,
    rasterize,
    wall_footprints,
)
from .layout import layout_centres, team_extent_m
from .spec import Obstacle, WorldSpec
from .terrain import generate_terrain, height_at, slope_deg_at

__all__ = [
    "generate_world",
    "world_from_config",
    "height_at",
    "slope_deg_at",
    "gap_m",
    "start_clear_radius_m",
]

PASS_MARGIN_M = 0.1  # a gap is the robot's diameter plus this
PLANNED_TEAM = 6  # start discs hold a team this large at the default spacing
MAX_CONSECUTIVE_FAILS = 400  # placement stops after this many rejections in a row
PROPOSAL_RES_M = 0.2  # cell size of the grid that proposes candidate centres


def gap_m(cfg: WorldConfig, robot_radius_m: float) -> float:
    """Clearance kept between any two obstacles and between obstacles and walls."""
    return max(cfg.obstacles.min_gap_m, 2.0 * robot_radius_m + PASS_MARGIN_M)


def start_clear_radius_m(cfg: WorldConfig, robot_radius_m: float) -> float:
    """Radius of the obstacle-free disc at each layout centre.

    At least ``start_clearance_m``, and always enough for a team of ``PLANNED_TEAM`` robots at
    the default spacing plus one obstacle gap around them.
    """
    spacing = TeamConfig.model_fields["spacing_m"].default
    team = team_extent_m(PLANNED_TEAM, spacing=spacing, robot_radius_m=robot_radius_m)
    return max(cfg.obstacles.start_clearance_m, team + gap_m(cfg, robot_radius_m))


@dataclass
class _Placed:
    obstacle: Obstacle
    hull: np.ndarray
    reach: float  # radius around (x, y) that holds the hull
    area: float


class _Proposal:
    """Cells where a candidate's centre may still go, so sampling skips certain rejections.

    A candidate whose centre lies within ``gap + CORE_RADIUS_M`` of a placed outline (or inside
    a start disc) is always rejected; such cells are closed. Only cells wholly inside such a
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


def _place_obstacles(
    cfg: WorldConfig, spec: WorldSpec, *, gap: float, clear_r: float, rng: np.random.Generator
) -> list[_Placed]:
    ocfg = cfg.obstacles
    kinds = [k for k, wgt in ocfg.kinds.items() if wgt > 0]
    if not kinds or ocfg.density <= 0:
        return []
    probs = np.array([ocfg.kinds[k] for k in kinds], dtype=float)
    probs /= probs.sum()
    for k in kinds:
        get_kind(k)  # unknown kinds fail before any sampling
    x0, y0, x1, y1 = spec.interior
    if x1 - x0 <= 2 * gap or y1 - y0 <= 2 * gap:
        return []
    centres = list(layout_centres(spec.size).values())
    target = ocfg.density * spec.floor_area_m2

    proposal = _Proposal((x0 + gap, y0 + gap), (x1 - gap, y1 - gap), PROPOSAL_RES_M)
    for c in centres:
        proposal.close_near(np.array([c], dtype=float), clear_r)

    placed: list[_Placed] = []
    pos = np.empty((0, 2))
    reach = np.empty(0)
    total, fails = 0.0, 0
    while total < target and fails < MAX_CONSECUTIVE_FAILS:
        fails += 1
        # Draw a candidate: kind, shape, pose
        xy = proposal.sample(rng)
        if xy is None:
            break
        x, y = float(xy[0]), float(xy[1])
        kind = kinds[int(rng.choice(len(kinds), p=probs))]
        parts = get_kind(kind).sample(rng)
        yaw = float(rng.uniform(0.0, 2.0 * np.pi))
        fps = [part_footprint(p, x=x, y=y, yaw=yaw) for p in parts]
        hull = hull_of(fps)

        # Walls: the outline stays a gap inside them
        lo, hi = hull.min(axis=0), hull.max(axis=0)
        if lo[0] < x0 + gap or lo[1] < y0 + gap or hi[0] > x1 - gap or hi[1] > y1 - gap:
            continue
        # Start discs stay empty (bounding circles screen first)
        r = float(np.hypot(hull[:, 0] - x, hull[:, 1] - y).max())
        if any(
            math.hypot(c[0] - x, c[1] - y) < r + clear_r
            and point_polygon_distance(c, hull) < clear_r
            for c in centres
        ):
            continue
        # Other obstacles: a gap between outlines
        near = np.nonzero(np.hypot(pos[:, 0] - x, pos[:, 1] - y) < reach + r + gap)[0]
        if any(polygon_distance(hull, placed[k].hull) < gap for k in near):
            continue
        # Do not overshoot the requested density by more than half this obstacle
        area = footprint_area(fps)
        if total + 0.5 * area > target:
            continue

        placed.append(_Placed(Obstacle(kind, x, y, yaw, parts), hull, r, area))
        pos = np.vstack([pos, (x, y)])
        reach = np.append(reach, r)
        proposal.close_near(hull, gap + CORE_RADIUS_M)
        total += area
        fails = 0
    return placed


def _stray_components(
    spec: WorldSpec, placed: list[_Placed], *, robot_radius_m: float, resolution: float
) -> list[tuple[float, float]]:
    """One world point in each free region other than the largest (empty when connected)."""
    w, h = spec.size
    shape = (int(math.ceil(h / resolution)), int(math.ceil(w / resolution)))
    origin = (-w / 2, -h / 2)
    fps: list[Footprint] = wall_footprints(spec)
    for p in placed:
        fps.extend(obstacle_footprints(p.obstacle))
    occ = rasterize(fps, shape=shape, origin=origin, resolution=resolution)
    # Inflate by the robot radius, conservatively for the raster's half-cell error
    dist = ndimage.distance_transform_edt(~occ) * resolution
    free = dist > robot_radius_m + resolution * math.sqrt(0.5)
    labels, n = ndimage.label(free, structure=np.ones((3, 3), dtype=bool))
    if n <= 1:
        return []
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = int(np.argmax(sizes))
    points = []
    for lab in range(1, n + 1):
        if lab == main:
            continue
        rr, cc = np.nonzero(labels == lab)
        k = len(rr) // 2
        points.append(
            (origin[0] + (cc[k] + 0.5) * resolution, origin[1] + (rr[k] + 0.5) * resolution)
        )
    return points


def _connect(
    spec: WorldSpec, placed: list[_Placed], *, robot_radius_m: float, gap: float
) -> tuple[list[_Placed], int]:
    """Drop the obstacle nearest each stray free region until the free space is connected."""
    resolution = float(np.clip((gap - 2 * robot_radius_m) / 4, 0.02, 0.1))
    dropped = 0
    while placed:
        strays = _stray_components(
            spec, placed, robot_radius_m=robot_radius_m, resolution=resolution
        )
        if not strays:
            break
        drop = {
            min(range(len(placed)), key=lambda k: point_polygon_distance(pt, placed[k].hull))
            for pt in strays
        }
        placed = [p for k, p in enumerate(placed) if k not in drop]
        dropped += len(drop)
    return placed, dropped


def generate_world(cfg: WorldConfig, *, seed: int, robot_radius_m: float) -> WorldSpec:
    """A random world for ``cfg``; the same seed gives the same world, bit for bit."""
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    obstacle_ss, terrain_ss = np.random.SeedSequence(seed).spawn(2)
    spec = WorldSpec.empty(
        cfg.size_m, wall_height_m=cfg.wall_height_m, wall_thickness_m=cfg.wall_thickness_m
    )
    spec.seed = int(seed)
    gap = gap_m(cfg, robot_radius_m)
    clear_r = start_clear_radius_m(cfg, robot_radius_m)
    centres = layout_centres(spec.size)

    # Terrain, level around the starts
    spec.terrain = generate_terrain(
        cfg.terrain,
        size=spec.size,
        wall_thickness_m=spec.wall_thickness_m,
        flat_discs=[(cx, cy, clear_r) for cx, cy in centres.values()],
        rng=np.random.default_rng(terrain_ss),
    )

    # Obstacles by rejection sampling, then make the free space one region
    placed = _place_obstacles(
        cfg, spec, gap=gap, clear_r=clear_r, rng=np.random.default_rng(obstacle_ss)
    )
    placed, dropped = _connect(spec, placed, robot_radius_m=robot_radius_m, gap=gap)

    # Rest each obstacle on the lowest ground under it (it sinks into a slope, never floats)
    for p in placed:
        o = p.obstacle
        pts = np.vstack([p.hull, (o.x, o.y)])
        z = float(height_at(spec, pts[:, 0], pts[:, 1]).min()) if spec.terrain else 0.0
        spec.obstacles.append(Obstacle(o.kind, o.x, o.y, o.yaw, o.parts, z))

    spec.info = {
        "density_requested": float(cfg.obstacles.density),
        "density_achieved": float(sum(p.area for p in placed) / spec.floor_area_m2),
        "obstacles": len(placed),
        "obstacles_dropped_for_connectivity": dropped,
        "gap_m": float(gap),
        "start_clear_radius_m": float(clear_r),
        "robot_radius_m": float(robot_radius_m),
        "max_slope_deg": 0.0 if spec.terrain is None else float(spec.terrain.slope_deg.max()),
        "config": cfg.model_dump(mode="json"),
    }
    return spec


def world_from_config(cfg: WorldConfig, *, seed: int, robot_radius_m: float) -> WorldSpec:
    """The saved world ``cfg.file`` when set, else a generated one (``cfg.seed`` wins over
    ``seed``, which is normally the run seed)."""
    if cfg.file is not None:
        return WorldSpec.load(cfg.file)
    return generate_world(
        cfg, seed=seed if cfg.seed is None else cfg.seed, robot_radius_m=robot_radius_m
    )
