"""What an external policy observes at a decision point, as pure numpy over the robot's maps.

MADE-Net (Tan, Pizarro Bejarano, Nejat, RA-L 2022) observes a 4-channel map: explored cells,
obstacles, observed robot positions and the goal candidates, on a coarse lattice (1 m in its
3D study). Here the lattice covers the whole world (``world.size_m``), so its shape is fixed
for a run and a policy's input layer never changes size, whatever the robot has mapped.

Three pieces, all independent of Zenoh and of the behaviour that uses them:

- :class:`Lattice` and :func:`observation_channels`: the four channels, uint8 (0..255 for a
  share 0..1), from the robot's merged tri-state map at its own resolution;
- :func:`rank_candidates`: the K best frontier clusters as the (x, y, gain, cost) rows a
  policy picks from;
- :class:`MacroProgress`: the reward ingredients accumulated over one macro action
  (newly explored and re-observed area, teammate proximity), so that clients compute
  MADE-Net's reward with their own weights.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robot_agent.mapping.grid import OCCUPIED, UNKNOWN

CHANNELS = ("explored", "obstacles", "robots", "candidates")
VICTIMS_CHANNEL = "victims"  # the optional fifth (agent.policy.victims_channel)
CANDIDATE_FIELDS = ("x", "y", "gain_m2", "cost_m")


@dataclass(frozen=True)
class Lattice:
    """The observation lattice: ``shape`` (rows, cols) cells of ``cell_m`` from ``origin``."""

    origin: tuple[float, float]
    cell_m: float
    shape: tuple[int, int]

    @classmethod
    def for_world(cls, size_m: tuple[float, float], cell_m: float) -> Lattice:
        """The world's W x H rectangle, centred on the origin, in cells of ``cell_m``."""
        w, h = float(size_m[0]), float(size_m[1])
        shape = (max(1, math.ceil(h / cell_m - 1e-9)), max(1, math.ceil(w / cell_m - 1e-9)))
        return cls((-w / 2, -h / 2), float(cell_m), shape)

    def cells_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(flat cell index, inside mask) of world points (N, 2)."""
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        col = np.floor((pts[:, 0] - self.origin[0]) / self.cell_m).astype(np.int64)
        row = np.floor((pts[:, 1] - self.origin[1]) / self.cell_m).astype(np.int64)
        inside = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        return np.where(inside, row * self.shape[1] + col, -1), inside


def coarse_index(
    lattice: Lattice,
    *,
    src_shape: tuple[int, int],
    src_origin: tuple[float, float],
    src_resolution: float,
) -> np.ndarray:
    """Flat lattice index of every source cell's centre (int64 [rows, cols]; -1 outside).

    It depends only on the two geometries, so callers cache it while the map keeps its shape.
    """
    rows, cols = src_shape
    xs = src_origin[0] + (np.arange(cols) + 0.5) * src_resolution
    ys = src_origin[1] + (np.arange(rows) + 0.5) * src_resolution
    c = np.floor((xs - lattice.origin[0]) / lattice.cell_m).astype(np.int64)
    r = np.floor((ys - lattice.origin[1]) / lattice.cell_m).astype(np.int64)
    ok_c = (c >= 0) & (c < lattice.shape[1])
    ok_r = (r >= 0) & (r < lattice.shape[0])
    index = r[:, None] * lattice.shape[1] + c[None, :]
    return np.where(ok_r[:, None] & ok_c[None, :], index, -1)


def observation_channels(
    state: np.ndarray,
    *,
    lattice: Lattice,
    index: np.ndarray,
    robots_xy: np.ndarray | Sequence = (),
    candidates_xy: np.ndarray | Sequence = (),
    victims_xy: np.ndarray | Sequence | None = None,
) -> np.ndarray:
    """MADE-Net's four channels on ``lattice``, uint8 [4, rows, cols] (255 = 1); with
    ``victims_xy`` (not None) a fifth marks the cells of the victims the robot's team knows.

    ``state`` is the tri-state map (-1 unknown, 0 free, 1 occupied) whose cells map to the
    lattice through ``index`` (:func:`coarse_index`). Explored is the share of a lattice
    cell's map cells that are known; obstacles is 1 where any of them is occupied (MADE-Net's
    binary obstacle map); robots and candidates mark the cells holding those points.
    """
    n = lattice.shape[0] * lattice.shape[1]
    flat = index.reshape(-1)
    inside = flat >= 0
    cells = flat[inside]
    values = state.reshape(-1)[inside]
    # Per lattice cell: map cells, known ones, occupied ones
    total = np.bincount(cells, minlength=n)
    known = np.bincount(cells, weights=values != UNKNOWN, minlength=n)
    occupied = np.bincount(cells, weights=values == OCCUPIED, minlength=n)
    extra = victims_xy is not None
    out = np.zeros((len(CHANNELS) + extra, n), dtype=np.uint8)
    share = np.divide(known, total, out=np.zeros(n), where=total > 0)
    out[0] = np.round(share * 255).astype(np.uint8)
    out[1] = np.where(occupied > 0, 255, 0)
    # Points: robots (self and the teammates it knows of), goal candidates
    points = [(2, robots_xy), (3, candidates_xy)]
    if victims_xy is not None:
        points.append((4, victims_xy))
    for ch, pts in points:
        arr = np.asarray(pts, dtype=np.float64).reshape(-1, 2) if len(pts) else np.zeros((0, 2))
        if arr.size:
            idx, ok = lattice.cells_of(arr[:, :2])
            out[ch, idx[ok]] = 255
    return out.reshape(len(out), *lattice.shape)


def rank_candidates(
    goal_xy: np.ndarray,
    gain_m2: np.ndarray,
    cost_m: np.ndarray,
    utility: np.ndarray,
    eligible: np.ndarray,
    k: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` eligible clusters of highest utility, best first.

    Returns (rows float32 [k, 4] of (x, y, gain_m2, cost_m), zero-padded; the cluster index of
    each valid row). A fixed K keeps the policy's action space ``Discrete(K)``; rows past the
    valid ones are padding, masked out by the client.
    """
    order = np.flatnonzero(eligible)
    order = order[np.argsort(-np.asarray(utility)[order], kind="stable")][:k]
    rows = np.zeros((k, len(CANDIDATE_FIELDS)), dtype=np.float32)
    if len(order):
        rows[: len(order), 0:2] = goal_xy[order]
        rows[: len(order), 2] = gain_m2[order]
        rows[: len(order), 3] = cost_m[order]
    return rows, order


class MacroProgress:
    """Reward ingredients over one macro action (from one decision to the next).

    - ``new_m2``: area the robot's own map learned that its team map did not know at the
      decision (its own contribution);
    - ``team_new_m2``: growth of its team map (own plus what teammates sent);
    - ``reobserved_m2``: area its scans updated that was already known at the decision
      (MADE-Net's re-observation penalty); a cell counts once per macro action;
    - ``min_teammate_m`` (None: no teammate heard) and ``interaction_s``, the sim seconds a
      teammate was within the interaction radius (MADE-Net's local-interaction penalty);
    - ``elapsed_s`` and ``distance_m``.

    Re-observation is read from the log-odds: a cell whose log-odds changed was in view.
    If the map changes shape (a growing grid), tracking restarts from the new map and
    ``geometry_resets`` counts it.
    """

    def __init__(self, *, resolution: float, interaction_radius_m: float) -> None:
        self.resolution = float(resolution)
        self.interaction_radius_m = float(interaction_radius_m)
        self.geometry_resets = 0
        self._known0: np.ndarray | None = None
        self._touched: np.ndarray | None = None
        self._prev_log_odds: np.ndarray | None = None
        self._t0 = 0.0
        self._last_t: float | None = None
        self._last_xy: np.ndarray | None = None
        self._distance = 0.0
        self._min_mate = math.inf
        self._interaction_s = 0.0

    def start(self, now: float, team_known: np.ndarray, pose_xy: tuple[float, float]) -> None:
        """A new macro action starts: what the robot's team map knows now is the baseline."""
        self._known0 = team_known.astype(bool, copy=True)
        self._touched = np.zeros(team_known.shape, dtype=bool)
        self._t0 = self._last_t = now
        self._last_xy = np.asarray(pose_xy, dtype=np.float64)
        self._distance = 0.0
        self._min_mate = math.inf
        self._interaction_s = 0.0

    def update(
        self,
        now: float,
        log_odds: np.ndarray,
        pose_xy: tuple[float, float],
        teammate_dist_m: Sequence[float] | np.ndarray = (),
    ) -> None:
        """One control tick: the robot's own log-odds, its pose and fresh teammate distances."""
        # Cells in view: log-odds changed since the last tick
        if self._prev_log_odds is not None and self._prev_log_odds.shape == log_odds.shape:
            if self._touched is not None and self._touched.shape == log_odds.shape:
                self._touched |= log_odds != self._prev_log_odds
        if self._known0 is not None and self._known0.shape != log_odds.shape:
            self.geometry_resets += 1
            self._known0 = np.zeros(log_odds.shape, dtype=bool)
            self._touched = np.zeros(log_odds.shape, dtype=bool)
        self._prev_log_odds = np.array(log_odds, copy=True)
        # Path length and teammate proximity
        xy = np.asarray(pose_xy, dtype=np.float64)
        if self._last_xy is not None:
            self._distance += float(np.hypot(*(xy - self._last_xy)))
        self._last_xy = xy
        dt = 0.0 if self._last_t is None else max(0.0, now - self._last_t)
        self._last_t = now
        d = np.asarray(teammate_dist_m, dtype=np.float64)
        if d.size:
            self._min_mate = min(self._min_mate, float(d.min()))
            if (d <= self.interaction_radius_m).any():
                self._interaction_s += dt

    def take(self, now: float, own_known: np.ndarray, team_known: np.ndarray) -> dict[str, Any]:
        """The ingredients since :meth:`start` (call :meth:`start` again for the next one)."""
        cell = self.resolution**2
        if self._known0 is None or self._known0.shape != own_known.shape:
            known0: np.ndarray = np.zeros(own_known.shape, dtype=bool)
            touched: np.ndarray | None = np.zeros(own_known.shape, dtype=bool)
        else:
            known0, touched = self._known0, self._touched
        team_now = team_known if team_known.shape == known0.shape else own_known
        return {
            "new_m2": round(float((own_known & ~known0).sum()) * cell, 4),
            "team_new_m2": round(float((team_now & ~known0).sum()) * cell, 4),
            "reobserved_m2": round(float((touched & known0).sum()) * cell, 4),
            "min_teammate_m": None if math.isinf(self._min_mate) else round(self._min_mate, 3),
            "interaction_s": round(self._interaction_s, 3),
            "elapsed_s": round(now - self._t0, 3),
            "distance_m": round(self._distance, 3),
        }
