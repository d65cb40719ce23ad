"""Synthetic scenes for the frame-registration tests: a truth raster in the world and the
tri-state maps robots in other frames would hold of windows of it."""

from __future__ import annotations

import math

import cv2
import numpy as np

from robot_agent.frames.registration import Submap
from usar_swarm.base import se2

TRUTH_RES = 0.05


class Scene:
    """Occupied truth on a fine world raster, drawn from wall segments and boxes (metres)."""

    def __init__(self, size: tuple[float, float], origin: tuple[float, float]) -> None:
        self.origin = origin
        self.occ = np.zeros(
            (round(size[1] / TRUTH_RES), round(size[0] / TRUTH_RES)), dtype=np.uint8
        )

    def _px(self, x: float, y: float) -> tuple[int, int]:
        return (round((x - self.origin[0]) / TRUTH_RES), round((y - self.origin[1]) / TRUTH_RES))

    def wall(self, x0: float, y0: float, x1: float, y1: float, thick: float = 0.2) -> Scene:
        t = max(1, round(thick / TRUTH_RES))
        cv2.line(self.occ, self._px(x0, y0), self._px(x1, y1), 1, thickness=t)
        return self

    def box(self, x: float, y: float, w: float, h: float, yaw: float = 0.0) -> Scene:
        c = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        pts = se2.apply(se2.se2(x, y, yaw), c)
        poly = np.array([self._px(px, py) for px, py in pts], dtype=np.int32)
        cv2.fillPoly(self.occ, [poly], 1)
        return self

    def occupied_at(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        col = np.floor((xy[:, 0] - self.origin[0]) / TRUTH_RES).astype(int)
        row = np.floor((xy[:, 1] - self.origin[1]) / TRUTH_RES).astype(int)
        inside = (row >= 0) & (row < self.occ.shape[0]) & (col >= 0) & (col < self.occ.shape[1])
        out = np.zeros(len(xy), dtype=bool)
        out[inside] = self.occ[row[inside], col[inside]] > 0
        return out, inside

    def observe(
        self,
        t_world_frame: np.ndarray,
        window: tuple[float, float, float, float],
        *,
        res: float = 0.1,
        size_m: float = 40.0,
    ) -> Submap:
        """The map a robot in frame ``t_world_frame`` holds after seeing the world box
        ``window`` = (x0, y0, x1, y1): occupied on walls, free elsewhere inside, unknown out."""
        n = round(size_m / res)
        origin = (-size_m / 2, -size_m / 2)
        cols, rows = np.meshgrid(np.arange(n), np.arange(n))
        xy_f = np.column_stack(
            [origin[0] + (cols.ravel() + 0.5) * res, origin[1] + (rows.ravel() + 0.5) * res]
        )
        xy_w = se2.apply(t_world_frame, xy_f)
        occ, inside = self.occupied_at(xy_w)
        x0, y0, x1, y1 = window
        seen = inside & (xy_w[:, 0] >= x0) & (xy_w[:, 0] <= x1)
        seen &= (xy_w[:, 1] >= y0) & (xy_w[:, 1] <= y1)
        state = np.full(n * n, -1, dtype=np.int8)
        state[seen] = 0
        state[seen & occ] = 1
        return Submap(state.reshape(n, n), origin, res)


def building(seed: int = 0) -> Scene:
    """A 24 x 16 m floor: outer walls, rooms with doorways, boxes of clutter."""
    s = Scene((26.0, 18.0), (-13.0, -9.0))
    s.wall(-12, -8, 12, -8).wall(12, -8, 12, 8).wall(12, 8, -12, 8).wall(-12, 8, -12, -8)
    s.wall(-4, -8, -4, -1).wall(-4, 1, -4, 8)  # a wall with a doorway
    s.wall(4, -8, 4, 2).wall(4, 4, 4, 8)
    s.wall(-12, 2, -7, 2).wall(-5.5, 2, -4, 2)
    s.wall(4, -2, 9, -2).wall(10.5, -2, 12, -2)
    s.wall(-1, 5, 2, 5)
    rng = np.random.default_rng(seed)
    for _ in range(25):
        x, y = rng.uniform(-11.5, 11.5), rng.uniform(-7.5, 7.5)
        w, h = rng.uniform(0.3, 1.2, size=2)
        s.box(float(x), float(y), float(w), float(h), float(rng.uniform(0, math.pi)))
    return s


def corridor() -> Scene:
    """A 34 m straight corridor, 2 m wide, with nothing in it: the same everywhere."""
    s = Scene((36.0, 6.0), (-18.0, -3.0))
    return s.wall(-17, -1, 17, -1).wall(-17, 1, 17, 1)


def symmetric_room() -> Scene:
    """A 10 x 6 m room with two pillars placed point-symmetrically: it looks the same after a
    half turn."""
    s = Scene((12.0, 8.0), (-6.0, -4.0))
    s.wall(-5, -3, 5, -3).wall(5, -3, 5, 3).wall(5, 3, -5, 3).wall(-5, 3, -5, -3)
    return s.box(-2.5, 1.0, 0.6, 0.6).box(2.5, -1.0, 0.6, 0.6)


def long_wall(seed: int = 0) -> Scene:
    """A 24 m straight wall with boxes of clutter on one side: seen from that side only, its
    far side is unknown, so the wall alone also lies on itself after a half turn about it."""
    s = Scene((26.0, 8.0), (-13.0, -6.0))
    s.wall(-12, 0, 12, 0)
    rng = np.random.default_rng(seed)
    for x in np.linspace(-10.5, 10.5, 8):
        w, h = rng.uniform(0.3, 0.6, size=2)
        y = rng.uniform(-3.5, -1.5)
        s.box(
            float(x + rng.uniform(-0.8, 0.8)),
            float(y),
            float(w),
            float(h),
            float(rng.uniform(0, 3)),
        )
    return s
