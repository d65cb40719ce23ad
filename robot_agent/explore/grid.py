"""Cell/world conversions for the agent's grids.

Convention shared by every grid of the project: ``grid[row, col]`` with row = y index and
col = x index; ``origin`` is the (x, y) of the outer corner of cell (0, 0), so the centre of
cell (r, c) is ``origin + ((c + 0.5), (r + 0.5)) * resolution``.
"""

from __future__ import annotations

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
