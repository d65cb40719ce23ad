"""The part of a map the frontier search looks at: the known cells' bounding box and a margin.

An own-frame map is a square twice the world's diagonal, mostly unknown for most of a run, and
every step of the search (clearance, cost-to-go, frontier cells, clusters, approach, gain) is a
pass over the grid or a search from known cells. Outside the known cells' bounding box nothing
is free, occupied or a frontier, so the search runs on that box grown by a margin that covers
the widest look any step takes beyond a known cell (the gain square's half-side). A window
keeps the grid's row-major order, so every tie (the Dijkstra's pop order, the nearest cell of a
snap, the first of equal scores) is broken as on the whole grid and the results are the same to
the bit; only the indices shift, and they are shifted back before they leave the search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_agent.mapping.grid import UNKNOWN


@dataclass(frozen=True)
class Window:
    """Rows ``r0:r1`` and columns ``c0:c1`` of a grid of ``shape`` (rows, cols)."""

    r0: int
    r1: int
    c0: int
    c1: int
    shape: tuple[int, int]

    @classmethod
    def whole(cls, shape: tuple[int, ...]) -> Window:
        return cls(0, int(shape[0]), 0, int(shape[1]), (int(shape[0]), int(shape[1])))

    @classmethod
    def around_known(cls, team_map: np.ndarray, margin: int) -> Window:
        """The bounding box of the known cells grown by ``margin`` cells, within the grid;
        empty (0 x 0) when nothing is known."""
        h, w = team_map.shape
        known = team_map != UNKNOWN
        rows = np.flatnonzero(known.any(axis=1))
        if len(rows) == 0:
            return cls(0, 0, 0, 0, (h, w))
        cols = np.flatnonzero(known.any(axis=0))
        return cls(
            max(int(rows[0]) - margin, 0),
            min(int(rows[-1]) + margin + 1, h),
            max(int(cols[0]) - margin, 0),
            min(int(cols[-1]) + margin + 1, w),
            (h, w),
        )

    @property
    def is_whole(self) -> bool:
        return (self.r0, self.c0, self.r1, self.c1) == (0, 0, *self.shape)

    @property
    def offset(self) -> np.ndarray:
        """(row, col) of the window's first cell in the grid."""
        return np.array([self.r0, self.c0], dtype=np.int64)

    def crop(self, a: np.ndarray) -> np.ndarray:
        """The window's cells of a grid-shaped array (a view)."""
        return a[self.r0 : self.r1, self.c0 : self.c1]

    def paste(self, a: np.ndarray, fill: float | int = 0) -> np.ndarray:
        """A grid-shaped array holding ``a`` (window-shaped) in the window, ``fill`` outside."""
        if self.is_whole:
            return a
        out = np.full(self.shape, fill, dtype=a.dtype)
        out[self.r0 : self.r1, self.c0 : self.c1] = a
        return out
