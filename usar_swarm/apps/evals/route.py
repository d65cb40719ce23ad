"""Experimenter-side route design: waypoint loops through a world's free space.

The experimenter may look at the ground truth to lay out a route (as one walks a robot through
a building); the robot never sees it, and drives the route on its own map and SLAM pose.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage


def ring_route(
    occupied: np.ndarray,
    *,
    origin: tuple[float, float],
    resolution: float,
    size_m: tuple[float, float],
    insets_m: list[float],
    spacing_m: float = 2.5,
    clearance_m: float = 0.9,
    start_xy: tuple[float, float] | None = None,
) -> list[tuple[float, float]]:
    """Waypoints along rectangles inset from the walls, each snapped to a cell with clearance.

    Rings are visited in order, each starting at its corner nearest ``start_xy`` (or the
    previous ring's end), counter-clockwise.
    """
    free_dist = ndimage.distance_transform_edt(~occupied) * resolution
    ok = free_dist >= clearance_m
    rows, cols = np.nonzero(ok)
    if rows.size == 0:
        raise ValueError("no cell has the clearance asked for")
    centres = np.column_stack(
        [origin[0] + (cols + 0.5) * resolution, origin[1] + (rows + 0.5) * resolution]
    )
    route: list[tuple[float, float]] = []
    here = np.asarray(start_xy if start_xy is not None else (-size_m[0] / 2, -size_m[1] / 2))
    for inset in insets_m:
        hx, hy = size_m[0] / 2 - inset, size_m[1] / 2 - inset
        corners = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)])
        first = int(np.argmin(np.hypot(*(corners - here).T)))
        corners = np.roll(corners, -first, axis=0)
        loop = np.vstack([corners, corners[:1]])
        for a, b in zip(loop[:-1], loop[1:], strict=True):
            n = max(1, math.ceil(np.hypot(*(b - a)) / spacing_m))
            for k in range(n):
                target = a + (b - a) * (k / n)
                i = int(np.argmin(np.hypot(*(centres - target).T)))
                point = (round(float(centres[i, 0]), 2), round(float(centres[i, 1]), 2))
                if not route or route[-1] != point:
                    route.append(point)
        here = loop[-1]
    return route


def route_length(points: list[tuple[float, float]], start_xy: tuple[float, float]) -> float:
    pts = np.vstack([start_xy, np.asarray(points)])
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())
