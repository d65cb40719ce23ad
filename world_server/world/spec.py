"""The world description: everything needed to rebuild one world exactly, and its JSON file.

A world is a rectangle ``size = (W, H)`` metres centred on the origin. Boundary walls are boxes
whose outer faces lie on ``x = +-W/2`` and ``y = +-H/2``, so the walls sit inside the rectangle
and the ground-truth grid (origin ``(-W/2, -H/2)``) contains them. Obstacles are static rigid
bodies made of primitive parts (boxes and upright cylinders); terrain is an optional heightfield
sampled on a regular grid that spans the whole rectangle.

The file format is JSON with sorted keys and the heightfield as base64 little-endian float32, so
the same world always gives the same bytes and a load gives back exactly what was saved.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np

from usar_swarm.base import atomic

FORMAT_NAME = "usar-swarm-world"
FORMAT_VERSION = 1

PartShape = Literal["box", "cylinder"]


@dataclass(frozen=True)
class Part:
    """One primitive of a rigid body, placed in its body's frame.

    ``half_extents`` is (hx, hy, hz) for a box; for an upright cylinder it is (r, r, height/2).
    ``offset`` is the part's centre in the body frame (z measured up from the body's base), and
    ``yaw`` its rotation about z relative to the body.
    """

    shape: PartShape
    half_extents: tuple[float, float, float]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0

    @staticmethod
    def box(
        hx: float,
        hy: float,
        hz: float,
        *,
        x: float = 0.0,
        y: float = 0.0,
        z: float | None = None,
        yaw: float = 0.0,
    ) -> Part:
        """A box resting on the base unless ``z`` (its centre height) is given."""
        zc = hz if z is None else z
        return Part(
            "box", (float(hx), float(hy), float(hz)), (float(x), float(y), float(zc)), float(yaw)
        )

    @staticmethod
    def cylinder(
        radius: float, height: float, *, x: float = 0.0, y: float = 0.0, z: float | None = None
    ) -> Part:
        """An upright cylinder resting on the base unless ``z`` (its centre height) is given."""
        zc = 0.5 * height if z is None else z
        r = float(radius)
        return Part("cylinder", (r, r, 0.5 * float(height)), (float(x), float(y), float(zc)))

    @property
    def radius(self) -> float:
        return self.half_extents[0]

    @property
    def height(self) -> float:
        return 2.0 * self.half_extents[2]

    def to_dict(self) -> dict[str, Any]:
        return {
            "shape": self.shape,
            "half_extents": [float(v) for v in self.half_extents],
            "offset": [float(v) for v in self.offset],
            "yaw": float(self.yaw),
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Part:
        if d["shape"] not in ("box", "cylinder"):
            raise ValueError(f"unknown part shape {d['shape']!r}")
        he = tuple(float(v) for v in d["half_extents"])
        off = tuple(float(v) for v in d["offset"])
        return Part(d["shape"], he, off, float(d["yaw"]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: its catalogue kind, planar pose, base height and parts."""

    kind: str
    x: float
    y: float
    yaw: float
    parts: tuple[Part, ...]
    z: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "pose": [float(self.x), float(self.y), float(self.yaw)],
            "z": float(self.z),
            "parts": [p.to_dict() for p in self.parts],
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Obstacle:
        x, y, yaw = (float(v) for v in d["pose"])
        parts = tuple(Part.from_dict(p) for p in d["parts"])
        return Obstacle(str(d["kind"]), x, y, yaw, parts, float(d["z"]))


@dataclass(eq=False)
class Terrain:
    """Heights [ny, nx] (row = y index) sampled at x_i = -W/2 + i*dx, y_j = -H/2 + j*dy.

    The samples span the whole world rectangle, so ``dx = W / (nx - 1)``. Heights are float32
    because that is what the file stores and what PyBullet's heightfield takes.
    """

    heights: np.ndarray
    size: tuple[float, float]

    def __post_init__(self) -> None:
        self.heights = np.ascontiguousarray(self.heights, dtype=np.float32)
        if self.heights.ndim != 2 or min(self.heights.shape) < 2:
            raise ValueError(
                f"heights must be 2D with at least 2x2 samples, got {self.heights.shape}"
            )

    @property
    def spacing(self) -> tuple[float, float]:
        """(dx, dy) between neighbouring samples."""
        ny, nx = self.heights.shape
        return self.size[0] / (nx - 1), self.size[1] / (ny - 1)

    @cached_property
    def slope_deg(self) -> np.ndarray:
        """Slope at each sample in degrees, from central differences of the heights."""
        dx, dy = self.spacing
        gy, gx = np.gradient(self.heights.astype(np.float64), dy, dx)
        return np.degrees(np.arctan(np.hypot(gx, gy)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Terrain):
            return NotImplemented
        return tuple(self.size) == tuple(other.size) and np.array_equal(self.heights, other.heights)

    def to_dict(self) -> dict[str, Any]:
        data = self.heights.astype("<f4").tobytes()
        return {
            "shape": list(self.heights.shape),
            "dtype": "<f4",
            "heights_b64": base64.b64encode(data).decode("ascii"),
        }

    @staticmethod
    def from_dict(d: dict[str, Any], size: tuple[float, float]) -> Terrain:
        if d.get("dtype") != "<f4":
            raise ValueError(f"terrain dtype {d.get('dtype')!r}, expected '<f4'")
        raw = base64.b64decode(d["heights_b64"])
        heights = np.frombuffer(raw, dtype="<f4").reshape(tuple(d["shape"]))
        return Terrain(heights.astype(np.float32), size)


def make_walls(size: tuple[float, float], *, thickness: float, height: float) -> list[Part]:
    """Four boundary boxes with outer faces at +-W/2, +-H/2 (bottom, top, left, right).

    Bottom and top span the full width; left and right fit between them so no volume is doubled.
    Offsets are world coordinates (walls are placed with an identity body pose).
    """
    w, h = float(size[0]), float(size[1])
    t, hz = float(thickness), 0.5 * float(height)
    return [
        Part.box(w / 2, t / 2, hz, x=0.0, y=-h / 2 + t / 2),
        Part.box(w / 2, t / 2, hz, x=0.0, y=h / 2 - t / 2),
        Part.box(t / 2, h / 2 - t, hz, x=-w / 2 + t / 2, y=0.0),
        Part.box(t / 2, h / 2 - t, hz, x=w / 2 - t / 2, y=0.0),
    ]


@dataclass
class WorldSpec:
    """One world: size, walls, obstacles, terrain, and how it was made."""

    size: tuple[float, float]
    wall_height_m: float
    wall_thickness_m: float
    walls: list[Part]
    obstacles: list[Obstacle] = field(default_factory=list)
    terrain: Terrain | None = None
    seed: int | None = None
    info: dict[str, Any] = field(default_factory=dict)
    version: int = FORMAT_VERSION
    starts: dict[str, tuple[float, float]] | None = None  # layout centres, None: the defaults

    @staticmethod
    def empty(
        size: tuple[float, float], *, wall_height_m: float = 1.5, wall_thickness_m: float = 0.2
    ) -> WorldSpec:
        """A walled, flat, obstacle-free world (for hand-made worlds and tests)."""
        size = (float(size[0]), float(size[1]))
        walls = make_walls(size, thickness=wall_thickness_m, height=wall_height_m)
        return WorldSpec(size, float(wall_height_m), float(wall_thickness_m), walls)

    @property
    def interior(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the floor inside the walls."""
        w, h, t = self.size[0], self.size[1], self.wall_thickness_m
        return (-w / 2 + t, -h / 2 + t, w / 2 - t, h / 2 - t)

    @property
    def floor_area_m2(self) -> float:
        x0, y0, x1, y1 = self.interior
        return (x1 - x0) * (y1 - y0)

    # ----------------------------------------------------------------------------- file

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "version": self.version,
            "size": [float(self.size[0]), float(self.size[1])],
            "wall_height_m": float(self.wall_height_m),
            "wall_thickness_m": float(self.wall_thickness_m),
            "walls": [p.to_dict() for p in self.walls],
            "obstacles": [o.to_dict() for o in self.obstacles],
            "terrain": None if self.terrain is None else self.terrain.to_dict(),
            "seed": self.seed,
            "info": self.info,
            "starts": None
            if self.starts is None
            else {k: [float(v[0]), float(v[1])] for k, v in sorted(self.starts.items())},
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, indent=1, allow_nan=False) + "\n"

    @staticmethod
    def from_dict(d: dict[str, Any]) -> WorldSpec:
        if d.get("format") != FORMAT_NAME:
            raise ValueError(f"not a world file: format {d.get('format')!r}")
        if d.get("version") != FORMAT_VERSION:
            raise ValueError(
                f"world file version {d.get('version')!r}, this code reads version {FORMAT_VERSION}"
            )
        size = (float(d["size"][0]), float(d["size"][1]))
        terrain = None if d["terrain"] is None else Terrain.from_dict(d["terrain"], size)
        return WorldSpec(
            size=size,
            wall_height_m=float(d["wall_height_m"]),
            wall_thickness_m=float(d["wall_thickness_m"]),
            walls=[Part.from_dict(p) for p in d["walls"]],
            obstacles=[Obstacle.from_dict(o) for o in d["obstacles"]],
            terrain=terrain,
            seed=None if d["seed"] is None else int(d["seed"]),
            info=dict(d.get("info", {})),
            version=int(d["version"]),
            starts=None
            if d.get("starts") is None
            else {str(k): (float(v[0]), float(v[1])) for k, v in d["starts"].items()},
        )

    @staticmethod
    def from_json(text: str) -> WorldSpec:
        return WorldSpec.from_dict(json.loads(text))

    def save(self, path: str | Path) -> Path:
        """Write the world as JSON; the same world always gives the same bytes."""
        path = Path(path)
        atomic.write_bytes(path, self.to_json().encode("utf-8"))
        return path

    @staticmethod
    def load(path: str | Path) -> WorldSpec:
        return WorldSpec.from_json(Path(path).read_text(encoding="utf-8"))
