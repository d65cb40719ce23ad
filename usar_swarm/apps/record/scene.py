"""What the viewer draws, as numpy arrays: world boxes and cylinders, maps merged into a team
map, its frontier cells, lidar points in the world frame. Pure: no Zenoh, no Rerun."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from usar_swarm.apps.record.mounts import mount_matrix
from usar_swarm.base.messages import LocalMap, Scan, unpack_layer
from world_server.world.spec import WorldSpec

# Map colours (RGB): unknown, free, occupied
MAP_COLOURS = np.array([[40, 40, 48], [235, 235, 235], [20, 20, 20]], dtype=np.uint8)
# Link causes (link_table.causes order is the table's own; these go by name)
CAUSE_COLOURS = {
    "ok": (60, 200, 80),
    "range": (240, 160, 30),
    "occlusion": (220, 50, 50),
    "loss": (170, 80, 220),
    "injected": (60, 120, 255),
}


@dataclass
class WorldShapes:
    box_centers: np.ndarray  # [N, 3]
    box_half_sizes: np.ndarray  # [N, 3]
    box_yaws: np.ndarray  # [N]
    cyl_centers: np.ndarray  # [M, 3]
    cyl_radii: np.ndarray  # [M]
    cyl_lengths: np.ndarray  # [M]


def world_shapes(spec: WorldSpec) -> WorldShapes:
    """Walls and every obstacle part, placed in the world frame."""
    boxes: list[tuple[tuple[float, float, float], tuple[float, float, float], float]] = []
    cyls: list[tuple[tuple[float, float, float], float, float]] = []
    bodies = [(0.0, 0.0, 0.0, 0.0, spec.walls)]
    bodies += [(o.x, o.y, o.z, o.yaw, list(o.parts)) for o in spec.obstacles]
    for bx, by, bz, byaw, parts in bodies:
        c, s = math.cos(byaw), math.sin(byaw)
        for part in parts:
            ox, oy, oz = part.offset
            centre = (bx + c * ox - s * oy, by + s * ox + c * oy, bz + oz)
            if part.shape == "box":
                boxes.append((centre, part.half_extents, byaw + part.yaw))
            else:
                cyls.append((centre, part.half_extents[0], 2.0 * part.half_extents[2]))
    return WorldShapes(
        box_centers=np.array([b[0] for b in boxes], dtype=np.float32).reshape(-1, 3),
        box_half_sizes=np.array([b[1] for b in boxes], dtype=np.float32).reshape(-1, 3),
        box_yaws=np.array([b[2] for b in boxes], dtype=np.float32),
        cyl_centers=np.array([c[0] for c in cyls], dtype=np.float32).reshape(-1, 3),
        cyl_radii=np.array([c[1] for c in cyls], dtype=np.float32),
        cyl_lengths=np.array([c[2] for c in cyls], dtype=np.float32),
    )


@dataclass
class Grid:
    """A tri-state grid (-1 unknown, 0 free, 1 occupied) on the world-aligned lattice."""

    state: np.ndarray
    origin: tuple[float, float]
    resolution: float

    @staticmethod
    def of(m: LocalMap) -> Grid:
        return Grid(unpack_layer(m.state, m.shape), (m.origin[0], m.origin[1]), m.resolution)

    def image(self) -> np.ndarray:
        """RGB, first row = largest y (north up)."""
        return MAP_COLOURS[(self.state + 1).clip(0, 2)][::-1]


def merge(grids: list[Grid]) -> Grid | None:
    """The team map: the union of the robots' maps (occupied wins over free over unknown)."""
    if not grids:
        return None
    res = grids[0].resolution
    same = [g for g in grids if abs(g.resolution - res) < 1e-9]
    x0 = min(g.origin[0] for g in same)
    y0 = min(g.origin[1] for g in same)
    offs = [(round((g.origin[1] - y0) / res), round((g.origin[0] - x0) / res)) for g in same]
    rows = max(r + g.state.shape[0] for (r, _), g in zip(offs, same, strict=True))
    cols = max(c + g.state.shape[1] for (_, c), g in zip(offs, same, strict=True))
    out = np.full((rows, cols), -1, dtype=np.int8)
    for (r, c), g in zip(offs, same, strict=True):
        h, w = g.state.shape
        np.maximum(out[r : r + h, c : c + w], g.state, out=out[r : r + h, c : c + w])
    return Grid(out, (x0, y0), res)


def frontier_points(grid: Grid) -> np.ndarray:
    """Centres [K, 2] of free cells with an unknown 4-neighbour."""
    s = grid.state
    free = s == 0
    unknown = np.pad(s == -1, 1, constant_values=True)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    rows, cols = np.nonzero(free & near)
    xs = grid.origin[0] + (cols + 0.5) * grid.resolution
    ys = grid.origin[1] + (rows + 0.5) * grid.resolution
    return np.stack([xs, ys], axis=1).astype(np.float32)


def scan_world(scan: Scan, base_in_world: np.ndarray, *, stride: int = 1) -> np.ndarray:
    """The scan's returns [K, 3] in the world frame, seen from ``base_in_world``."""
    r = scan.ranges[:, ::stride]
    e = scan.elevation[:, None]
    a = scan.azimuth[None, ::stride]
    valid = r > 0
    pts = np.stack(
        [
            (r * np.cos(e) * np.cos(a))[valid],
            (r * np.cos(e) * np.sin(a))[valid],
            (r * np.sin(e) * np.ones_like(a))[valid],
        ],
        axis=1,
    )
    m = base_in_world @ mount_matrix(scan.mount)
    return (pts @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def depth_world(
    depth: np.ndarray,
    hfov_deg: float,
    camera_in_world: np.ndarray,
    *,
    far_m: float = float("inf"),
    stride: int = 4,
) -> np.ndarray:
    """Depth pixels [K, 3] in the world frame, those at the far plane (no hit) left out; the
    camera frame is x forward, y left, z up."""
    d = depth[::stride, ::stride].astype(np.float32)
    h, w = depth.shape
    f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    v, u = np.mgrid[0:h:stride, 0:w:stride].astype(np.float32)
    valid = np.isfinite(d) & (d > 0) & (d < 0.999 * far_m)
    x = d[valid]
    y = -(u[valid] - w / 2.0) / f * x
    z = -(v[valid] - h / 2.0) / f * x
    pts = np.stack([x, y, z], axis=1)
    return (pts @ camera_in_world[:3, :3].T + camera_in_world[:3, 3]).astype(np.float32)
