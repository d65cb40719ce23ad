"""Placement of a 2-D grid in the map frame, and how a growing grid grows.

Convention shared by every grid of the project:
``grid[row, col]`` with row = y index and col = x index; ``origin`` is the (x, y) of the outer
corner of cell (0, 0), so the centre of cell (r, c) is ``origin + ((c + 0.5), (r + 0.5)) * res``.
This is also ``nav_msgs/OccupancyGrid``'s layout (row-major from the origin cell, row = y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

UNKNOWN = -1
FREE = 0
OCCUPIED = 1


def world_to_cell(
    xy: np.ndarray | tuple[float, float], *, origin: tuple[float, float], resolution: float
) -> np.ndarray:
    """(..., 2) world points -> (..., 2) integer (row, col); may fall outside the grid."""
    p = np.asarray(xy, dtype=np.float64)
    col = np.floor((p[..., 0] - origin[0]) / resolution)
    row = np.floor((p[..., 1] - origin[1]) / resolution)
    return np.stack([row, col], axis=-1).astype(np.int64)


def cell_to_world(
    rc: np.ndarray | tuple[int, int], *, origin: tuple[float, float], resolution: float
) -> np.ndarray:
    """(..., 2) (row, col) -> (..., 2) world (x, y) of the cell centres."""
    c = np.asarray(rc, dtype=np.float64)
    x = origin[0] + (c[..., 1] + 0.5) * resolution
    y = origin[1] + (c[..., 0] + 0.5) * resolution
    return np.stack([x, y], axis=-1)


def in_bounds(rc: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Which of the (..., 2) cells lie inside a grid of ``shape``."""
    rc = np.asarray(rc)
    return (rc[..., 0] >= 0) & (rc[..., 0] < shape[0]) & (rc[..., 1] >= 0) & (rc[..., 1] < shape[1])


@dataclass(frozen=True)
class GridGeometry:
    """Origin (outer corner of cell (0, 0)), resolution and shape (rows, cols)."""

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    @classmethod
    def from_bounds(
        cls, bounds: tuple[float, float, float, float], resolution: float
    ) -> GridGeometry:
        """The smallest grid from (x_min, y_min) that covers the bounds."""
        x0, y0, x1, y1 = bounds
        cols = int(math.ceil((x1 - x0) / resolution - 1e-9))
        rows = int(math.ceil((y1 - y0) / resolution - 1e-9))
        return cls(origin=(float(x0), float(y0)), resolution=float(resolution), shape=(rows, cols))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the covered rectangle."""
        x0, y0 = self.origin
        rows, cols = self.shape
        return (x0, y0, x0 + cols * self.resolution, y0 + rows * self.resolution)

    def world_to_cell(self, xy: np.ndarray | tuple[float, float]) -> np.ndarray:
        """(..., 2) map-frame (x, y) -> (..., 2) int64 (row, col); may fall outside the grid."""
        p = np.asarray(xy, dtype=np.float64)
        col = np.floor((p[..., 0] - self.origin[0]) / self.resolution)
        row = np.floor((p[..., 1] - self.origin[1]) / self.resolution)
        return np.stack([row, col], axis=-1).astype(np.int64)

    def cell_to_world(self, rc: np.ndarray | tuple[int, int]) -> np.ndarray:
        """(..., 2) (row, col) -> (..., 2) map-frame (x, y) of the cell centres."""
        c = np.asarray(rc, dtype=np.float64)
        x = self.origin[0] + (c[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (c[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def contains_cell(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        rows, cols = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < rows) & (rc[..., 1] >= 0) & (rc[..., 1] < cols)

    def offset_of(self, other: GridGeometry) -> tuple[int, int]:
        """(row, col) of ``other``'s cell (0, 0) in this grid; both must share the lattice."""
        if not math.isclose(other.resolution, self.resolution, rel_tol=1e-9):
            raise ValueError(
                f"resolution {other.resolution} differs from the grid's {self.resolution}"
            )
        fc = (other.origin[0] - self.origin[0]) / self.resolution
        fr = (other.origin[1] - self.origin[1]) / self.resolution
        c, r = round(fc), round(fr)
        if abs(fc - c) > 1e-6 or abs(fr - r) > 1e-6:
            raise ValueError("origins are not a whole number of cells apart")
        return int(r), int(c)

    def grown_to_cover(
        self, x_min: float, y_min: float, x_max: float, y_max: float, *, chunk_cells: int
    ) -> tuple[GridGeometry, tuple[int, int]]:
        """A grid that also covers the rectangle, grown by whole chunks on the needed sides.

        Returns the new geometry and the (row, col) where the old cell (0, 0) lands. Growing by
        whole cells keeps every cell's world position, so old data is copied, never resampled.
        """
        res = self.resolution
        gx0, gy0, gx1, gy1 = self.bounds

        def chunks(excess: float) -> int:
            return int(math.ceil(excess / (chunk_cells * res))) if excess > 0 else 0

        left, bottom = chunks(gx0 - x_min), chunks(gy0 - y_min)
        right, top = chunks(x_max - gx1 + 1e-9), chunks(y_max - gy1 + 1e-9)
        if not (left or bottom or right or top):
            return self, (0, 0)
        dc, dr = left * chunk_cells, bottom * chunk_cells
        rows = self.shape[0] + (bottom + top) * chunk_cells
        cols = self.shape[1] + (left + right) * chunk_cells
        origin = (self.origin[0] - dc * res, self.origin[1] - dr * res)
        return GridGeometry(origin=origin, resolution=res, shape=(rows, cols)), (dr, dc)
