"""Hand-made maps for behaviour tests: the part of an OccupancyGrid and of Perception that a
behaviour and its NavDriver read, over a tri-state grid the test draws."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

U, F, X = -1, 0, 1
RES = 0.1
ORIGIN = (-5.0, -5.0)


@dataclass
class HandMadeGrid:
    """What the behaviour and NavDriver read of an OccupancyGrid."""

    grid: np.ndarray
    origin: tuple[float, float] = ORIGIN
    resolution: float = RES
    log_odds: np.ndarray = field(default_factory=lambda: np.zeros((100, 100)))

    def state(self) -> np.ndarray:
        return self.grid

    def traversability(self) -> np.ndarray:
        return np.where(self.grid == U, -1, (self.grid == F).astype(np.int8)).astype(np.int8)

    def traversable(self) -> np.ndarray:
        return self.traversability() == 1


@dataclass
class HandMadePerception:
    """A perception whose map and pose the test sets."""

    grid: HandMadeGrid
    pose: np.ndarray
    map_version: int = 1
    mount: np.ndarray = field(default_factory=lambda: np.eye(4))
