"""Victims in the world: human-sized bodies placed after the world's walls and obstacles.

A victim is a static obstacle of kind ``victim``, so the scene builds it like any body (the
lidar sees it, robots bump into it, the truth grid marks it) and world files keep it. It lies
on the floor (a 1.7 x 0.5 x 0.25 m box) or sits with its back to a wall (torso and legs).
Where it goes follows ``world.victims.placement``: inside a room (the building generator's
regions; the open floor in other kinds), against a wall, beside debris or furniture (partly
hidden by it), or anywhere on the open floor. A victim never overlaps a body, keeps out of
the start discs, the doorways and their approaches (a robot drives through every doorway as
before) and off the other victims, and never cuts the robots' free space in two, judged with
a passage's margin beside the robot's radius.

``spec.info["victims"]`` lists each one's id, place, posture and where it lies;
:func:`victims_of` gives them back from any world, saved or generated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from usar_swarm.base.config.victims import VictimsConfig
from world_server.world.footprint import (
    Footprint,
    all_footprints,
    hull_of,
    obstacle_footprints,
    polygon_distance,
)
from world_server.world.kinds.base import PASS_MARGIN_M
from world_server.world.placement import free_components
from world_server.world.spec import Obstacle, Part, WorldSpec

VICTIM_KIND = "victim"
PLACES = ("rooms", "walls", "rubble", "open")
TRIES_PER_VICTIM = 300
CLEARANCE_M = 0.02  # a victim's outline keeps this far from any body it does not lean on
CONNECTIVITY_RES_M = 0.1
LIE_LENGTH_M, LIE_WIDTH_M, LIE_HEIGHT_M = 1.7, 0.5, 0.25


@dataclass(frozen=True)
class Victim:
    """A victim of a world: its id (``v1``, ``v2``, ...), body and how it was placed."""

    id: str
    body: Obstacle
    posture: str  # "lying" | "sitting"
    place: str  # one of PLACES

    @property
    def xy(self) -> tuple[float, float]:
        """The centre of its footprint (what a detection is scored against)."""
        hull = hull_of(obstacle_footprints(self.body))
        lo, hi = hull.min(axis=0), hull.max(axis=0)
        return float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1]))


def lying_parts() -> tuple[Part, ...]:
    return (Part.box(LIE_LENGTH_M / 2, LIE_WIDTH_M / 2, LIE_HEIGHT_M / 2),)


def sitting_parts() -> tuple[Part, ...]:
    """Back to a wall at the body's x = 0, facing +x: torso, then the legs on the floor."""
    return (
        Part.box(0.15, 0.22, 0.45, x=0.15),
        Part.box(0.25, 0.2, 0.1, x=0.55),
    )


def victims_of(spec: WorldSpec) -> list[Victim]:
    """The world's victims, in id order (empty for a world without any)."""
    bodies = [o for o in spec.obstacles if o.kind == VICTIM_KIND]
    notes = spec.info.get("victims") or []
    out = []
    for k, body in enumerate(bodies):
        note = notes[k] if k < len(notes) else {}
        posture = note.get("posture", "sitting" if len(body.parts) > 1 else "lying")
        out.append(Victim(str(note.get("id", f"v{k + 1}")), body, posture, note.get("place", "")))
    return out


class _Placer:
    """Rejection sampling of one victim at a time against the world's bodies."""

    def __init__(
        self,
        spec: WorldSpec,
        cfg: VictimsConfig,
        rng: np.random.Generator,
        *,
        robot_radius_m: float,
        keep_out: list[tuple[float, float, float]],
    ) -> None:
        self.spec, self.cfg, self.rng = spec, cfg, rng
        self.robot_radius_m = robot_radius_m
        self.keep_out = keep_out  # (x, y, radius) discs: the starts
        self.fps: list[Footprint] = all_footprints(spec)
        self.n_walls = len(spec.walls)
        self.placed: list[Victim] = []
        rep = spec.info.get("building") or {}
        self.rooms = [
            tuple(r["rect"]) for r in rep.get("regions", []) if r.get("kind") != "corridor"
        ]
        self.loose = [o for o in spec.obstacles if o.kind not in ("door", VICTIM_KIND)]
        self.doorways = doorway_boxes(rep, robot_radius_m=robot_radius_m)
        self.margin_m = PASS_MARGIN_M / 2
        _, self.components, _ = free_components(
            spec,
            self.fps,
            [],
            robot_radius_m=robot_radius_m,
            resolution=CONNECTIVITY_RES_M,
            margin=self.margin_m,
        )

    def place(self, place: str, posture: str) -> Victim | None:
        for _ in range(TRIES_PER_VICTIM):
            body = self._candidate(place, posture)
            if body is not None and self._fits(body):
                victim = Victim(f"v{len(self.placed) + 1}", body, posture, place)
                self.placed.append(victim)
                self.fps.extend(obstacle_footprints(body))
                return victim
        return None

    def _candidate(self, place: str, posture: str) -> Obstacle | None:
        rng = self.rng
        x0, y0, x1, y1 = self.spec.interior
        if place == "walls" or posture == "sitting":
            return self._at_wall(posture)
        if place == "rooms" and self.rooms:
            x0, y0, x1, y1 = self.rooms[int(rng.integers(len(self.rooms)))]
        elif place == "rubble" and self.loose:
            o = self.loose[int(rng.integers(len(self.loose)))]
            hull = hull_of(obstacle_footprints(o))
            reach = float(np.max(np.hypot(hull[:, 0] - o.x, hull[:, 1] - o.y)))
            a = float(rng.uniform(0, 2 * math.pi))
            d = reach + LIE_WIDTH_M / 2 + float(rng.uniform(0.03, 0.25))
            x, y = o.x + d * math.cos(a), o.y + d * math.sin(a)
            return Obstacle(VICTIM_KIND, x, y, a + math.pi / 2, lying_parts())
        x = float(rng.uniform(x0 + 0.3, x1 - 0.3))
        y = float(rng.uniform(y0 + 0.3, y1 - 0.3))
        return Obstacle(VICTIM_KIND, x, y, float(rng.uniform(0, math.pi)), lying_parts())

    def _at_wall(self, posture: str) -> Obstacle | None:
        """Back to a face of a random wall box (boundary or interior), facing away from it."""
        rng = self.rng
        part = self.spec.walls[int(rng.integers(len(self.spec.walls)))]
        (hx, hy, _), (cx, cy, _) = part.half_extents, part.offset
        along_x = hx >= hy
        side = 1.0 if rng.random() < 0.5 else -1.0
        if along_x:
            u = float(rng.uniform(cx - hx + 0.3, cx + hx - 0.3)) if hx > 0.3 else cx
            px, py, normal = u, cy + side * (hy + CLEARANCE_M), (0.0, side)
        else:
            u = float(rng.uniform(cy - hy + 0.3, cy + hy - 0.3)) if hy > 0.3 else cy
            px, py, normal = cx + side * (hx + CLEARANCE_M), u, (side, 0.0)
        yaw = math.atan2(normal[1], normal[0])
        if posture == "sitting":
            return Obstacle(VICTIM_KIND, px, py, yaw, sitting_parts())
        # Lying along the wall, its long side to it
        off = LIE_WIDTH_M / 2
        return Obstacle(
            VICTIM_KIND,
            px + off * normal[0],
            py + off * normal[1],
            yaw + math.pi / 2,
            lying_parts(),
        )

    def _fits(self, body: Obstacle) -> bool:
        fps = obstacle_footprints(body)
        polys = [f.polygon() for f in fps]
        x0, y0, x1, y1 = self.spec.interior
        pts = np.vstack(polys)
        if pts[:, 0].min() < x0 or pts[:, 1].min() < y0 or pts[:, 0].max() > x1:
            return False
        if pts[:, 1].max() > y1:
            return False
        cx, cy = float(pts[:, 0].mean()), float(pts[:, 1].mean())
        for kx, ky, kr in self.keep_out:
            if math.hypot(cx - kx, cy - ky) < kr + LIE_LENGTH_M / 2:
                return False
        for v in self.placed:
            vx, vy = v.xy
            if math.hypot(cx - vx, cy - vy) < self.cfg.min_separation_m:
                return False
        for other in self.fps:
            op = other.polygon()
            if abs(other.cx - cx) > other.bound_radius + 1.2 or abs(other.cy - cy) > (
                other.bound_radius + 1.2
            ):
                continue
            if any(polygon_distance(p, op) < CLEARANCE_M * 0.5 for p in polys):
                return False
        if any(polygon_distance(p, box) < CLEARANCE_M for p in polys for box in self.doorways):
            return False
        # The free space stays in as many pieces as it was
        _, n, _ = free_components(
            self.spec,
            [*self.fps, *fps],
            [],
            robot_radius_m=self.robot_radius_m,
            resolution=CONNECTIVITY_RES_M,
            margin=self.margin_m,
        )
        return n <= self.components


def doorway_boxes(building: dict, *, robot_radius_m: float) -> list[np.ndarray]:
    """Rectangles [4, 2] over the building's doorways (open or shut) and their approaches on
    both sides, where no victim may lie: one lying in a doorway's mouth narrows it below what
    the robots' planners pass (their clearance is wider than the bare radius), cutting off
    every room behind it. Empty for a world that is not a building."""
    t = float(building.get("interior_wall_thickness_m", 0.15))
    depth = t / 2 + 2.0 * robot_radius_m + PASS_MARGIN_M / 2  # a robot square in the mouth
    out = []
    for d in building.get("door_list", []):
        along, across = float(d["width_m"]) / 2 + 0.1, depth
        hx, hy = (across, along) if d["vertical"] else (along, across)
        x, y = float(d["x"]), float(d["y"])
        out.append(
            np.array([(x - hx, y - hy), (x + hx, y - hy), (x + hx, y + hy), (x - hx, y + hy)])
        )
    return out


def place_victims(
    spec: WorldSpec,
    cfg: VictimsConfig,
    rng: np.random.Generator,
    *,
    robot_radius_m: float,
    keep_out: list[tuple[float, float, float]],
) -> list[Victim]:
    """``cfg.count`` victims for ``spec`` (not yet added to it), drawn from ``rng``.

    ``keep_out`` discs (x, y, radius) stay free (the start discs). A victim whose place has
    no room left goes on the open floor; fewer than asked for is the caller's to report."""
    if cfg.count == 0:
        return []
    placer = _Placer(spec, cfg, rng, robot_radius_m=robot_radius_m, keep_out=keep_out)
    shares = cfg.placement
    weights = np.array([shares.rooms, shares.walls, shares.rubble, shares.open], dtype=float)
    weights /= weights.sum()
    for _ in range(cfg.count):
        place = PLACES[int(rng.choice(len(PLACES), p=weights))]
        posture = "sitting" if rng.random() < cfg.sitting_share else "lying"
        place = "walls" if posture == "sitting" else place  # one sits with its back to a wall
        if placer.place(place, posture) is None and placer.place("open", "lying") is None:
            break
    return placer.placed


def victim_notes(victims: list[Victim]) -> list[dict]:
    """``spec.info["victims"]``: one entry per victim."""
    out = []
    for v in victims:
        x, y = v.xy
        out.append(
            {"id": v.id, "place": v.place, "posture": v.posture, "x": round(x, 4), "y": round(y, 4)}
        )
    return out
