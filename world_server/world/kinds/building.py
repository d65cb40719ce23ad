"""``building``: one floor of rooms and corridors on the world's footprint (``world.building``).

How a floor is made:

1. The floor inside the boundary walls is split recursively (a binary space partition). A
   block longer than ``corridor_spacing_m`` is split by a corridor (two walls ``corridor_width_m``
   apart); smaller blocks are split by single walls until rooms are at most the largest room
   size. No split line comes near a start-layout centre, so each start lies in a hall at least
   the start disc across.
2. Regions that share a wall are neighbours. Corridors that meet end to side are joined by an
   open junction. A random spanning tree over the neighbours (corridor links first) gets open
   doors, so every room is reachable; more doors are added on the other links and
   ``door_closed_share`` of all doors are closed (a closed door is never a room's only way in).
3. ``collapse_share`` of the walls between two rooms lose a section; its broken pieces lie on
   both sides of the breach, and may or may not leave a way through.
4. Rooms receive furniture (desks, shelves, cabinets, crates) and debris up to ``clutter`` of
   their floor, never in front of a doorway or in a start disc. Corridors stay clear.

Walls are boxes of real thickness in ``WorldSpec.walls``; closed doors and all loose bodies are
obstacles (kinds ``door``, ``desk``, ``rubble``, ...), so pictures and contacts tell them apart.
The free space is one connected region for the robot's footprint; ``info["building"]`` lists
rooms, corridors and doors with their geometry, which the tests check by rasterising.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from world_server.world.footprint import (
    Footprint,
    obstacle_footprints,
    part_footprint,
    point_polygon_distance,
    polygon_distance,
    wall_footprints,
)
from world_server.world.kinds.base import (
    Built,
    Request,
    Site,
    WorldGenerator,
    WorldRequestError,
    density_tolerance,
    require_passable,
)
from world_server.world.kinds.scatter import catalog_sampler
from world_server.world.placement import (
    AreaCounter,
    KeepOut,
    Placed,
    Region,
    connect,
    near_rect,
    place,
)
from world_server.world.spec import Obstacle, Part

EPS = 1e-6
DOOR_CORNER_M = 0.3  # a doorway keeps this far from the ends of its wall run
EXTRA_OPEN_SHARE = 0.25  # of the links off the spanning tree, this share gets an open door
SPLIT_TRIES = 40
FURNITURE = {"desk": 1.0, "bookshelf": 1.0, "cabinet": 1.0, "crate": 0.6}
DEBRIS = {"rubble": 1.0, "block": 0.7}
DEBRIS_SHARE = 0.35  # of the clutter area, this share is debris, the rest furniture

Rect = tuple[float, float, float, float]


@dataclass
class _Wall:
    vertical: bool  # runs along y at x = c (else along x at y = c)
    c: float
    lo: float
    hi: float
    openings: list[tuple[float, float, str]] = field(default_factory=list)


@dataclass
class _Region:
    rect: Rect
    kind: str  # "room" | "corridor" | "hall"


@dataclass
class _Link:
    a: int
    b: int
    wall: _Wall
    lo: float
    hi: float

    @property
    def length(self) -> float:
        return self.hi - self.lo


class _Plan:
    """The partition: regions, walls, and the split rules."""

    def __init__(self, site: Site):
        b = site.cfg.building
        self.t = b.wall_thickness_m
        self.cw = b.corridor_width_m
        self.room_min, self.room_max = b.room_size_m
        self.spacing = b.corridor_spacing_m
        self.rng = site.rng
        self.starts = list(site.centres.values())
        self.clear = site.start_clear_radius_m
        self.regions: list[_Region] = []
        self.walls: list[_Wall] = []

    def _position(self, rect: Rect, *, vertical: bool, half: float, middle: bool) -> float | None:
        """A split line's centre: both sides keep a room, no start disc is crossed."""
        x0, y0, x1, y1 = rect
        a0, a1 = (x0, x1) if vertical else (y0, y1)
        b0, b1 = (y0, y1) if vertical else (x0, x1)
        lo, hi = a0 + self.room_min + half, a1 - self.room_min - half
        if lo > hi:
            return None
        banned = []
        for cx, cy in self.starts:
            ca, cb = (cx, cy) if vertical else (cy, cx)
            if b0 - self.clear < cb < b1 + self.clear:
                banned.append((ca - self.clear - half, ca + self.clear + half))
        for k in range(SPLIT_TRIES):
            if middle and k < SPLIT_TRIES // 2:
                q = (hi - lo) / 4
                s = float(self.rng.uniform(lo + q, hi - q))
            else:
                s = float(self.rng.uniform(lo, hi))
            if not any(u < s < v for u, v in banned):
                return s
        return None

    def split(self, rect: Rect, *, corridors: bool) -> None:
        x0, y0, x1, y1 = rect
        w, h = x1 - x0, y1 - y0
        vertical = w >= h  # a vertical line halves the longer side
        long = max(w, h)
        t, cw = self.t, self.cw

        # Corridor across a long block
        if corridors and long > self.spacing:
            half = cw / 2 + t
            s = self._position(rect, vertical=vertical, half=half, middle=True)
            if s is not None:
                if vertical:
                    self.walls += [
                        _Wall(True, s - cw / 2 - t / 2, y0, y1),
                        _Wall(True, s + cw / 2 + t / 2, y0, y1),
                    ]
                    self.regions.append(_Region((s - cw / 2, y0, s + cw / 2, y1), "corridor"))
                    self.split((x0, y0, s - half, y1), corridors=True)
                    self.split((s + half, y0, x1, y1), corridors=True)
                else:
                    self.walls += [
                        _Wall(False, s - cw / 2 - t / 2, x0, x1),
                        _Wall(False, s + cw / 2 + t / 2, x0, x1),
                    ]
                    self.regions.append(_Region((x0, s - cw / 2, x1, s + cw / 2), "corridor"))
                    self.split((x0, y0, x1, s - half), corridors=True)
                    self.split((x0, s + half, x1, y1), corridors=True)
                return

        # A single wall between rooms
        if long > self.room_max or (long > 2 * self.room_min + t and self.rng.random() < 0.3):
            s = self._position(rect, vertical=vertical, half=t / 2, middle=False)
            if s is not None:
                if vertical:
                    self.walls.append(_Wall(True, s, y0, y1))
                    self.split((x0, y0, s - t / 2, y1), corridors=False)
                    self.split((s + t / 2, y0, x1, y1), corridors=False)
                else:
                    self.walls.append(_Wall(False, s, x0, x1))
                    self.split((x0, y0, x1, s - t / 2), corridors=False)
                    self.split((x0, s + t / 2, x1, y1), corridors=False)
                return

        # A room; the one holding a start is a hall
        hall = any(x0 <= cx <= x1 and y0 <= cy <= y1 for cx, cy in self.starts)
        self.regions.append(_Region(rect, "hall" if hall else "room"))

    def links(self) -> list[_Link]:
        """Pairs of regions facing each other across one interior wall, with the overlap."""
        out = []
        t = self.t
        for i, a in enumerate(self.regions):
            for j in range(i + 1, len(self.regions)):
                b = self.regions[j]
                for first, second in ((a, b), (b, a)):
                    f, s = first.rect, second.rect
                    k0, k1 = (i, j) if first is a else (j, i)
                    if abs(f[2] + t - s[0]) < EPS:  # first left of second
                        lo, hi = max(f[1], s[1]), min(f[3], s[3])
                        wall = self._wall(True, f[2] + t / 2, lo, hi)
                    elif abs(f[3] + t - s[1]) < EPS:  # first below second
                        lo, hi = max(f[0], s[0]), min(f[2], s[2])
                        wall = self._wall(False, f[3] + t / 2, lo, hi)
                    else:
                        continue
                    if hi - lo > EPS and wall is not None:
                        out.append(_Link(k0, k1, wall, lo, hi))
        return out

    def _wall(self, vertical: bool, c: float, lo: float, hi: float) -> _Wall | None:
        for w in self.walls:
            if w.vertical == vertical and abs(w.c - c) < EPS and w.lo <= lo + EPS:
                if w.hi >= hi - EPS:
                    return w
        return None


class _Forest:
    def __init__(self, n: int):
        self.parent = list(range(n))

    def find(self, k: int) -> int:
        while self.parent[k] != k:
            self.parent[k] = self.parent[self.parent[k]]
            k = self.parent[k]
        return k

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[ra] = rb
        return True


def _door_interval(link: _Link, width: float, rng: np.random.Generator) -> tuple[float, float]:
    lo, hi = link.lo + DOOR_CORNER_M, link.hi - DOOR_CORNER_M - width
    a = float(rng.uniform(lo, hi)) if hi > lo else 0.5 * (link.lo + link.hi - width)
    return a, a + width


def _solid_runs(wall: _Wall, lo: float, hi: float) -> list[tuple[float, float]]:
    """Stretches of ``[lo, hi]`` on the wall not cut by an opening."""
    runs, cur = [], lo
    for a, b, _ in sorted(wall.openings):
        if b <= lo or a >= hi:
            continue
        if a > cur:
            runs.append((cur, a))
        cur = max(cur, b)
    if cur < hi:
        runs.append((cur, hi))
    return runs


def _wall_point(wall: _Wall, along: float, across: float = 0.0) -> tuple[float, float]:
    return (wall.c + across, along) if wall.vertical else (along, wall.c + across)


def _opening_box(wall: _Wall, a: float, b: float, *, half_depth: float) -> np.ndarray:
    """Rectangle [4, 2] over an opening, ``half_depth`` to each side of the wall line."""
    pts = [(a, -half_depth), (b, -half_depth), (b, half_depth), (a, half_depth)]
    return np.array([_wall_point(wall, s, d) for s, d in pts], dtype=float)


class BuildingGenerator(WorldGenerator):
    kind = "building"

    def check(self, cfg, *, robot_radius_m: float) -> None:
        b = cfg.building
        require_passable(
            "building.corridor_width_m", b.corridor_width_m, robot_radius_m=robot_radius_m
        )
        require_passable("building.door_width_m", b.door_width_m, robot_radius_m=robot_radius_m)
        need = b.door_width_m + 2 * DOOR_CORNER_M
        if b.room_size_m[0] < need:
            raise WorldRequestError(
                key="building.room_size_m",
                requested=b.room_size_m[0],
                achievable=need,
                detail="the smallest room side must hold a doorway and its corners",
            )

    def build(self, site: Site) -> Built:
        b = site.cfg.building
        spec, rng = site.spec, site.rng
        height = spec.wall_height_m

        # Partition the floor
        plan = _Plan(site)
        plan.split(spec.interior, corridors=True)
        regions = plan.regions
        links = plan.links()

        # Junctions between corridors; doors on a spanning tree, then more doors
        forest = _Forest(len(regions))
        door_links: list[_Link] = []
        for link in links:
            kinds = {regions[link.a].kind, regions[link.b].kind}
            if kinds == {"corridor"} and link.length <= plan.cw + 2 * plan.t + EPS:
                link.wall.openings.append((link.lo, link.hi, "junction"))
                forest.union(link.a, link.b)
            elif link.length >= b.door_width_m + 2 * DOOR_CORNER_M:
                door_links.append(link)
        order = rng.permutation(len(door_links))
        door_links = [door_links[k] for k in order]
        door_links.sort(
            key=lambda lk: 0 if "corridor" in (regions[lk.a].kind, regions[lk.b].kind) else 1
        )
        tree: list[_Link] = []
        rest: list[_Link] = []
        for link in door_links:
            (tree if forest.union(link.a, link.b) else rest).append(link)
        share = b.door_closed_share
        n_closed = min(len(rest), int(math.ceil(share * len(tree) / (1 - share) - 1e-9)))
        closed_links = rest[:n_closed]
        spare = rest[n_closed:]
        if share > 0 and n_closed > 0:
            n_open = int(math.floor(n_closed / share - n_closed - len(tree) + 1e-9))
        else:
            n_open = len(spare)
        n_open = max(0, min(n_open, int(round(EXTRA_OPEN_SHARE * len(spare)))))
        open_links = tree + spare[:n_open]
        doors: list[dict] = []
        door_keep: list[KeepOut] = []
        fixed: list[Obstacle] = []
        approach = site.passage_m / 2 + plan.t / 2 + 0.3
        for state, group in (("open", open_links), ("closed", closed_links)):
            for link in group:
                a, z = _door_interval(link, b.door_width_m, rng)
                link.wall.openings.append((a, z, "door"))
                cx, cy = _wall_point(link.wall, 0.5 * (a + z))
                doors.append(
                    {
                        "x": cx,
                        "y": cy,
                        "width_m": b.door_width_m,
                        "vertical": link.wall.vertical,
                        "state": state,
                        "rooms": sorted([link.a, link.b]),
                    }
                )
                box = _opening_box(link.wall, a - 0.1, z + 0.1, half_depth=approach)
                # Loose bodies keep half a passage off the approach: the way along the wall
                # into it is then a passage and more wide, as the planners' padded footprint
                # needs (a heap just off it left 0.7-0.8 m on both sides, and shut the door)
                door_keep.append(KeepOut(box, site.passage_m / 2))
                if state == "closed":
                    yaw = math.pi / 2 if link.wall.vertical else 0.0
                    leaf = Part.box(b.door_width_m / 2, plan.t / 2, height / 2)
                    fixed.append(Obstacle("door", cx, cy, yaw, (leaf,)))
        unreached = len({forest.find(k) for k in range(len(regions))}) - 1

        # Collapsed sections between rooms, their pieces on both sides
        room_links = [
            lk
            for lk in links
            if "corridor" not in (regions[lk.a].kind, regions[lk.b].kind)
            and lk.length >= 1.0 + 2 * DOOR_CORNER_M
        ]
        n_collapse = int(round(b.collapse_share * len(room_links)))
        collapses = []
        for k in rng.permutation(len(room_links))[:n_collapse]:
            link = room_links[int(k)]
            runs = [
                (u, v)
                for u, v in _solid_runs(link.wall, link.lo + DOOR_CORNER_M, link.hi - DOOR_CORNER_M)
                if v - u >= 1.0
            ]
            if not runs:
                continue
            u, v = max(runs, key=lambda r: r[1] - r[0])
            length = float(rng.uniform(1.0, min(2.5, v - u)))
            a = float(rng.uniform(u, v - length))
            link.wall.openings.append((a, a + length, "collapse"))
            collapses.append((link, a, a + length))

        # Walls as boxes: every solid run of every interior wall
        for w in plan.walls:
            for u, v in _solid_runs(w, w.lo, w.hi):
                if v - u < 1e-3:
                    continue
                mid = 0.5 * (u + v)
                hx, hy = (plan.t / 2, (v - u) / 2) if w.vertical else ((v - u) / 2, plan.t / 2)
                x, y = _wall_point(w, mid)
                spec.walls.append(Part.box(hx, hy, height / 2, x=x, y=y))

        # Loose bodies: collapse debris, then furniture and debris in the rooms
        fixed_fps: list[Footprint] = wall_footprints(spec)
        for o in fixed:
            fixed_fps.extend(obstacle_footprints(o))
        starts = [
            KeepOut(np.array([c], dtype=float), site.start_clear_radius_m)
            for c in site.centres.values()
        ]
        placed: list[Placed] = []
        for link, a, z in collapses:
            near = near_rect(door_keep + starts, _rect_of(link, a, z))
            placed = self._collapse_debris(site, regions, link, a, z, placed, near)
        furniture = catalog_sampler(FURNITURE)
        debris = catalog_sampler(DEBRIS)
        room_area = 0.0
        counter = AreaCounter(spec.interior)
        for p in placed:
            counter.commit(counter.added(p.footprints)[1])
        gap = site.gap_m
        for reg in regions:
            if reg.kind == "corridor":
                continue
            x0, y0, x1, y1 = reg.rect
            area = (x1 - x0) * (y1 - y0)
            room_area += area
            region = Region(
                reg.rect, edge_gap=0.02, keep_out=near_rect(door_keep + starts, reg.rect)
            )
            for sampler, part in ((furniture, 1 - DEBRIS_SHARE), (debris, DEBRIS_SHARE)):
                goal = counter.area + part * b.clutter * area
                placed, counter = place(
                    region,
                    sample=sampler,
                    target_m2=goal,
                    gap=gap,
                    rng=rng,
                    touch=True,
                    placed=placed,
                    counter=counter,
                )

        # One free region: drop loose bodies that wall a pocket off
        placed, dropped = connect(
            spec, fixed_fps, placed, robot_radius_m=site.robot_radius_m, resolution=0.05
        )
        kept = AreaCounter(spec.interior)
        for p in placed:
            kept.commit(kept.added(p.footprints)[1])
        achieved_clutter = kept.area / room_area if room_area > 0 else 0.0

        # What was built
        n_doors = len(doors)
        closed = sum(d["state"] == "closed" for d in doors)
        achieved_closed = closed / n_doors if n_doors else 0.0
        report = {
            "rooms": sum(r.kind != "corridor" for r in regions),
            "halls": sum(r.kind == "hall" for r in regions),
            "corridors": sum(r.kind == "corridor" for r in regions),
            "doors": n_doors,
            "doors_closed": closed,
            "door_closed_share": achieved_closed,
            "collapses": len(collapses),
            "clutter_pieces": len(placed),
            "clutter_share": achieved_clutter,
            "wall_boxes": len(spec.walls),
            "regions_unreached": unreached,
            "regions": [{"kind": r.kind, "rect": [round(v, 4) for v in r.rect]} for r in regions],
            "door_list": doors,
            "corridor_width_m": plan.cw,
            "door_width_m": b.door_width_m,
            "interior_wall_thickness_m": plan.t,
        }
        requests = [
            Request(
                key="building.clutter",
                requested=b.clutter,
                achieved=achieved_clutter,
                tolerance=max(density_tolerance(b.clutter), 0.01),
                detail=f"{len(placed)} pieces in {report['rooms']} rooms",
                at_least=True,
            ),
            Request(
                key="building.door_closed_share",
                requested=share,
                achieved=achieved_closed,
                tolerance=0.05 if n_doors >= 10 else 0.5 / max(n_doors, 1) + 0.05,
                detail=f"{closed} of {n_doors} doors; a closed door is never a room's only way in",
                at_least=True,
            ),
            Request(
                key="building.collapse_share",
                requested=b.collapse_share,
                achieved=len(collapses) / len(room_links) if room_links else 0.0,
                tolerance=0.05 + 0.5 / max(len(room_links), 1),
                detail=f"{len(collapses)} of {len(room_links)} walls between rooms",
                at_least=True,
            ),
        ]
        return Built(
            placed=placed,
            fixed=fixed,
            report=report,
            requests=requests,
            dropped_for_connectivity=dropped,
        )

    def _collapse_debris(
        self,
        site: Site,
        regions: list[_Region],
        link: _Link,
        a: float,
        z: float,
        placed: list[Placed],
        keep_out: list[KeepOut],
    ) -> list[Placed]:
        """Broken wall pieces heaped on both sides of a breach, inside the two rooms."""
        rng = site.rng
        wall = link.wall
        t = site.cfg.building.wall_thickness_m
        scale = min(site.spec.wall_height_m, 2.5) / 2.5
        for reg in (regions[link.a], regions[link.b]):
            # The side of the wall line this room lies on
            cx, cy = 0.5 * (reg.rect[0] + reg.rect[2]), 0.5 * (reg.rect[1] + reg.rect[3])
            sgn = math.copysign(1.0, (cx if wall.vertical else cy) - wall.c)
            x0, y0, x1, y1 = reg.rect
            for _ in range(int(rng.integers(2, 5))):
                for _try in range(20):
                    along = float(rng.uniform(a, z))
                    across = sgn * (t / 2 + float(rng.uniform(0.2, 1.1)))
                    x, y = _wall_point(wall, along, across)
                    piece = Part.box(
                        float(rng.uniform(0.15, 0.45)),
                        float(rng.uniform(0.1, 0.2)),
                        float(rng.uniform(0.1, 0.3)) * scale + 0.05,
                    )
                    yaw = float(rng.uniform(0, math.pi))
                    fp = part_footprint(piece, x=x, y=y, yaw=yaw)
                    poly = fp.polygon()
                    lo, hi = poly.min(axis=0), poly.max(axis=0)
                    inside = lo[0] > x0 + 0.02 and lo[1] > y0 + 0.02
                    inside = inside and hi[0] < x1 - 0.02 and hi[1] < y1 - 0.02
                    if not inside or any(
                        _keep_out_hit(k, poly, x=x, y=y, r=fp.bound_radius) for k in keep_out
                    ):
                        continue
                    placed.append(
                        Placed(Obstacle("rubble", x, y, yaw, (piece,)), poly, fp.bound_radius, [fp])
                    )
                    break
        return placed


def _rect_of(link: _Link, a: float, z: float) -> Rect:
    """A rectangle holding a breach and the debris on both sides of it."""
    p0 = _wall_point(link.wall, a, -2.0)
    p1 = _wall_point(link.wall, z, 2.0)
    return (min(p0[0], p1[0]), min(p0[1], p1[1]), max(p0[0], p1[0]), max(p0[1], p1[1]))


def _keep_out_hit(k: KeepOut, poly: np.ndarray, *, x: float, y: float, r: float) -> bool:
    if len(k.shape) == 1:
        c = (float(k.shape[0, 0]), float(k.shape[0, 1]))
        return math.hypot(c[0] - x, c[1] - y) < r + k.clearance and (
            point_polygon_distance(c, poly) < k.clearance
        )
    return polygon_distance(poly, k.shape) < k.clearance
