"""ROS map conventions, as plain data: ``nav_msgs/OccupancyGrid`` values and map_server trinary.

``nav_msgs/OccupancyGrid.data`` is row-major from the origin cell (cell (0, 0) at the map's
origin, row = y), -1 for unknown and 0..100 for the occupancy probability in percent; that is
exactly our ``grid[row, col]`` layout flattened. map_server reads an image pixel ``v`` as
``p = (255 - v) / 255`` (negate 0) and, in trinary mode, calls a cell occupied when
``p > occupied_thresh``, free when ``p < free_thresh`` and unknown otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNKNOWN_VALUE = -1
OCCUPIED_THRESH = 0.65  # map_server's defaults
FREE_THRESH = 0.196


@dataclass(frozen=True)
class RosOccupancyGrid:
    """The fields of a ``nav_msgs/OccupancyGrid`` that matter here (no header, yaw kept)."""

    data: np.ndarray  # (height * width,) int8, row-major from the origin cell
    width: int  # cells along x (columns)
    height: int  # cells along y (rows)
    resolution: float
    origin: tuple[float, float, float]  # x, y, yaw of cell (0, 0)'s outer corner

    def __post_init__(self) -> None:
        if self.data.shape != (self.width * self.height,):
            raise ValueError(
                f"data has shape {self.data.shape}, expected ({self.width * self.height},)"
            )

    def as_2d(self) -> np.ndarray:
        """(height, width) view, row = y index."""
        return self.data.reshape(self.height, self.width)

    def state(
        self, *, occupied_thresh: float = OCCUPIED_THRESH, free_thresh: float = FREE_THRESH
    ) -> np.ndarray:
        """(height, width) int8 tri-state -1 unknown / 0 free / 1 occupied, map_server's way."""
        v = self.as_2d().astype(np.int16)
        p = v / 100.0
        out = np.full(v.shape, -1, dtype=np.int8)
        out[(v >= 0) & (p < free_thresh)] = 0
        out[(v >= 0) & (p > occupied_thresh)] = 1
        return out


def occupancy_values(probability: np.ndarray, state: np.ndarray) -> np.ndarray:
    """(rows, cols) probabilities and tri-state -> int8 values, -1 where the state is unknown."""
    values = np.clip(np.rint(probability * 100.0), 0, 100).astype(np.int8)
    values[state < 0] = UNKNOWN_VALUE
    return values
