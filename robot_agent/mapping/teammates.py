"""Teammates' bodies kept out of the map.

A robot's sensors see its teammates like any other body. Mapped, a teammate that drove past a
doorway leaves an obstacle there that stays until the robot sees the doorway again, and with a
camera that maps only 5 m ahead that may take long: the planner finds no way out, while the
team map says there is one. The seed names this as its own future work ("the ability to clear
moving obstacles").

The radio says where the teammates are: each beacon's position, with a disc around it that
grows with the beacon's age at the team's top speed (it may have moved that far since). Points
inside a disc are a teammate's, not the site's. Without the radio there are no beacons, and
teammates are mapped as any obstacle is.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["TeammateDiscs"]


@dataclass(frozen=True)
class TeammateDiscs:
    """Where teammates may be at one instant: (K, 2) centres and (K,) radii, map frame."""

    xy: np.ndarray
    radius: np.ndarray

    @classmethod
    def from_beacons(
        cls,
        beacons: Iterable[tuple[float, float, float]],
        now: float,
        *,
        radius_m: float,
        speed_mps: float,
        max_age_s: float,
    ) -> TeammateDiscs:
        """Discs from ``(stamp, x, y)`` beacons: those at most ``max_age_s`` old at ``now``,
        each ``radius_m`` plus ``speed_mps`` times its age (a stamp after ``now`` is age 0)."""
        xy, radius = [], []
        for stamp, x, y in beacons:
            age = max(0.0, now - stamp)
            if age > max_age_s or not (np.isfinite(x) and np.isfinite(y)):
                continue
            xy.append((x, y))
            radius.append(radius_m + speed_mps * age)
        return cls(np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(radius))

    def __len__(self) -> int:
        return len(self.radius)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the (N, >=2) points whose x, y lie inside some disc."""
        pts = np.asarray(points, dtype=np.float64)
        inside = np.zeros(pts.shape[0], dtype=bool)
        for (cx, cy), r in zip(self.xy, self.radius, strict=True):
            inside |= (pts[:, 0] - cx) ** 2 + (pts[:, 1] - cy) ** 2 <= r * r
        return inside
