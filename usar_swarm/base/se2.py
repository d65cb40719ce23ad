"""Planar rigid transforms as 3x3 homogeneous matrices (robot frames, map registration).

``T_a_b`` maps a point given in frame ``b`` into frame ``a``: ``p_a = T_a_b @ p_b``; so
``T_a_c = T_a_b @ T_b_c`` and ``inv(T_a_b) = T_b_a``.
"""

from __future__ import annotations

import math

import numpy as np

from usar_swarm.base.geometry import wrap_angle


def se2(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def xyyaw(t: np.ndarray) -> tuple[float, float, float]:
    return float(t[0, 2]), float(t[1, 2]), float(math.atan2(t[1, 0], t[0, 0]))


def inverse(t: np.ndarray) -> np.ndarray:
    r = t[:2, :2]
    out = np.eye(3)
    out[:2, :2] = r.T
    out[:2, 2] = -r.T @ t[:2, 2]
    return out


def apply(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, 2) points through ``t``."""
    return np.asarray(xy, dtype=float) @ t[:2, :2].T + t[:2, 2]


def wrap(angle: float) -> float:
    return float(wrap_angle(angle))


def difference(t1: np.ndarray, t2: np.ndarray) -> tuple[float, float]:
    """(translation m, |rotation| rad) of ``inv(t1) @ t2``: how far apart two transforms are."""
    x, y, yaw = xyyaw(inverse(t1) @ t2)
    return math.hypot(x, y), abs(wrap(yaw))
