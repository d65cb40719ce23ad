"""Load a ``WorldSpec`` into a PyBullet client as static bodies.

Every call names its ``physicsClientId`` because one process may hold several clients (one per
world, or a separate client for lidar casting). Each obstacle is one multibody with a
collision/visual shape per part, so a contact or ray hit maps straight back to an obstacle and
its kind through ``Scene.body_info``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from world_server.world.catalog import CATALOG
from world_server.world.spec import Part, WorldSpec

WALL_COLOR = (0.70, 0.70, 0.72, 1.0)
GROUND_COLOR = (0.42, 0.40, 0.36, 1.0)
FLAT_GROUND_DEPTH_M = 0.1
GROUND_MARGIN_M = 1.0  # flat ground reaches this far beyond the walls

BodyClass = tuple[str, str]  # ("wall" | "obstacle" | "ground", kind)

OTHER_COLORS = {"victim": (0.95, 0.35, 0.1, 1.0)}  # bodies the catalogue does not hold


@dataclass
class Scene:
    """Body ids of one loaded world; ``body_info`` classifies any body id the world owns."""

    client_id: int
    ground_id: int
    wall_ids: list[int]
    obstacle_ids: list[int]
    body_info: dict[int, BodyClass] = field(default_factory=dict)

    def classify(self, body_id: int) -> BodyClass | None:
        """("wall" | "obstacle" | "ground", kind) for a world body; None for anything else."""
        return self.body_info.get(body_id)

    def remove(self) -> None:
        for b in [self.ground_id, *self.wall_ids, *self.obstacle_ids]:
            p.removeBody(b, physicsClientId=self.client_id)
        self.body_info.clear()


def _yaw_quat(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def _part_shapes(
    parts: tuple[Part, ...] | list[Part], color: tuple[float, ...], cid: int
) -> tuple[int, int]:
    """One collision and one visual shape array for the parts of a body."""
    kw_c: dict[str, list] = {
        "shapeTypes": [],
        "radii": [],
        "halfExtents": [],
        "lengths": [],
        "collisionFramePositions": [],
        "collisionFrameOrientations": [],
    }
    kw_v: dict[str, list] = {
        "shapeTypes": [],
        "radii": [],
        "halfExtents": [],
        "lengths": [],
        "visualFramePositions": [],
        "visualFrameOrientations": [],
        "rgbaColors": [],
    }
    for part in parts:
        kind = p.GEOM_BOX if part.shape == "box" else p.GEOM_CYLINDER
        for kw in (kw_c, kw_v):
            kw["shapeTypes"].append(kind)
            kw["radii"].append(part.radius)
            kw["halfExtents"].append(list(part.half_extents))
            kw["lengths"].append(part.height)
        kw_c["collisionFramePositions"].append(list(part.offset))
        kw_c["collisionFrameOrientations"].append(_yaw_quat(part.yaw))
        kw_v["visualFramePositions"].append(list(part.offset))
        kw_v["visualFrameOrientations"].append(_yaw_quat(part.yaw))
        kw_v["rgbaColors"].append(list(color))
    col = p.createCollisionShapeArray(physicsClientId=cid, **kw_c)
    vis = p.createVisualShapeArray(physicsClientId=cid, **kw_v)
    return col, vis


def _static_body(col: int, vis: int, pos: tuple[float, float, float], yaw: float, cid: int) -> int:
    return p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=list(pos),
        baseOrientation=_yaw_quat(yaw),
        physicsClientId=cid,
    )


def _ground(spec: WorldSpec, cid: int) -> int:
    """Heightfield whose surface is ``height_at``, or flat ground with its top at z = 0.

    Flat ground collides as a plane and looks like a slab reaching ``GROUND_MARGIN_M`` past the
    walls: Bullet's convex-plane contacts cost less than its box-box ones, about a seventh of a
    physics step with four robots (their 16 wheels are always touching the ground)."""
    if spec.terrain is None:
        w, h = spec.size
        he = [w / 2 + GROUND_MARGIN_M, h / 2 + GROUND_MARGIN_M, FLAT_GROUND_DEPTH_M / 2]
        col = p.createCollisionShape(p.GEOM_PLANE, planeNormal=[0, 0, 1], physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=he,
            rgbaColor=list(GROUND_COLOR),
            visualFramePosition=[0.0, 0.0, -FLAT_GROUND_DEPTH_M / 2],
            physicsClientId=cid,
        )
        return _static_body(col, vis, (0.0, 0.0, 0.0), 0.0, cid)
    heights = spec.terrain.heights
    ny, nx = heights.shape
    dx, dy = spec.terrain.spacing
    # Bullet indexes heightfield data as [x + y * rows] and centres the shape on the middle of
    # its height range, so the body goes at z = (min + max) / 2 to keep world z = height.
    col = p.createCollisionShape(
        p.GEOM_HEIGHTFIELD,
        meshScale=[dx, dy, 1.0],
        heightfieldData=heights.astype(np.float64).ravel().tolist(),
        numHeightfieldRows=nx,
        numHeightfieldColumns=ny,
        physicsClientId=cid,
    )
    z_mid = 0.5 * (float(heights.min()) + float(heights.max()))
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        basePosition=[0.0, 0.0, z_mid],
        physicsClientId=cid,
    )
    p.changeVisualShape(body, -1, rgbaColor=list(GROUND_COLOR), physicsClientId=cid)
    return body


def build_scene(client_id: int, spec: WorldSpec) -> Scene:
    """Create the ground, walls and obstacles of ``spec`` in ``client_id``; all static."""
    cid = client_id
    ground = _ground(spec, cid)
    info: dict[int, BodyClass] = {
        ground: ("ground", "flat" if spec.terrain is None else "heightfield")
    }
    # Walls (world-frame parts on an identity pose)
    walls = []
    for part in spec.walls:
        col, vis = _part_shapes(
            [Part(part.shape, part.half_extents, (0.0, 0.0, 0.0), part.yaw)], WALL_COLOR, cid
        )
        body = _static_body(col, vis, part.offset, 0.0, cid)
        walls.append(body)
        info[body] = ("wall", "wall")
    # Obstacles, one body each, at their base height
    obstacles = []
    for o in spec.obstacles:
        kind = CATALOG.get(o.kind)
        color = kind.color if kind is not None else OTHER_COLORS.get(o.kind, (0.5, 0.5, 0.5, 1.0))
        col, vis = _part_shapes(o.parts, color, cid)
        body = _static_body(col, vis, (o.x, o.y, o.z), o.yaw, cid)
        obstacles.append(body)
        info[body] = ("obstacle", o.kind)
    return Scene(cid, ground, walls, obstacles, info)
