"""Ground-truth grid of a world: which cells are occupied and which a robot can drive on.

Only the world server and the metrics read this; agents never do. Cell (row, col) covers
``[x0 + col*res, x0 + (col+1)*res) x [y0 + row*res, y0 + (row+1)*res)`` with ``(x0, y0) =
(-W/2, -H/2)``: rows run along y, columns along x (the ROS OccupancyGrid order). A cell is
occupied when its centre lies inside a wall or obstacle footprint (boxes and cylinders are
tested exactly), or outside the world when the resolution does not divide the size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from usar_swarm.base.config.models import RobotModelConfig
from world_server.world.footprint import (
    all_footprints,
    obstacle_footprints,
    rasterize,
    wall_footprints,
)
from world_server.world.spec import WorldSpec
from world_server.world.terrain import CLIMBABLE_SLOPE_DEG, slope_deg_at


@dataclass(frozen=True)
class TruthGrid:
    occupied: np.ndarray  # bool [rows, cols]
    traversable: np.ndarray  # bool [rows, cols]: free and no steeper than the robot can climb
    slope_deg: np.ndarray  # float32 [rows, cols] at cell centres
    origin: tuple[float, float]
    resolution: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # type: ignore[return-value]

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x of each column [cols] and y of each row [rows]."""
        rows, cols = self.shape
        xs = self.origin[0] + (np.arange(cols) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(rows) + 0.5) * self.resolution
        return xs, ys

    def cell_of(
        self, x: np.ndarray | float, y: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of the cells holding world points (not clipped to the grid)."""
        col = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(int)
        row = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(int)
        return row, col


def truth_grid(
    spec: WorldSpec, *, resolution: float, robot: RobotModelConfig | None = None
) -> TruthGrid:
    """Rasterise ``spec`` at ``resolution`` metres; slope limit from ``robot`` (default 20 deg)."""
    if resolution <= 0:
        raise ValueError(f"resolution must be positive, got {resolution}")
    w, h = spec.size
    cols = int(math.ceil(w / resolution - 1e-9))
    rows = int(math.ceil(h / resolution - 1e-9))
    origin = (-w / 2, -h / 2)

    # Walls and obstacles, exactly at cell centres
    occupied = rasterize(
        all_footprints(spec), shape=(rows, cols), origin=origin, resolution=resolution
    )
    xs = origin[0] + (np.arange(cols) + 0.5) * resolution
    ys = origin[1] + (np.arange(rows) + 0.5) * resolution
    occupied[:, xs > w / 2] = True
    occupied[ys > h / 2, :] = True

    # Terrain too steep to climb
    max_slope = CLIMBABLE_SLOPE_DEG if robot is None else robot.max_slope_deg
    slope = slope_deg_at(spec, xs[None, :], ys[:, None]).astype(np.float32)
    traversable = ~occupied & (slope <= max_slope)
    return TruthGrid(occupied, traversable, slope, origin, float(resolution))


DEBRIS_KINDS = frozenset({"rubble", "slab", "beam", "block"})


def feature_masks(
    spec: WorldSpec, *, shape: tuple[int, int], origin: tuple[float, float], resolution: float
) -> dict[str, np.ndarray]:
    """Cells of a grid under each kind of body, for pictures: ``wall`` (boundary and
    interior), ``door`` (closed doors), ``debris`` (rubble, slabs, beams, blocks), ``victim``
    and ``furniture`` (everything else)."""

    def raster(fps) -> np.ndarray:
        return rasterize(fps, shape=(shape[0], shape[1]), origin=origin, resolution=resolution)

    groups: dict[str, list] = {
        "wall": wall_footprints(spec),
        "door": [],
        "debris": [],
        "furniture": [],
        "victim": [],
    }
    for o in spec.obstacles:
        group = "door" if o.kind == "door" else "debris" if o.kind in DEBRIS_KINDS else "furniture"
        group = "victim" if o.kind == "victim" else group
        groups[group].extend(obstacle_footprints(o))
    return {name: raster(fps) for name, fps in groups.items()}
