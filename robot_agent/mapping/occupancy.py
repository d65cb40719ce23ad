"""The robot's occupancy grid: log-odds evidence, ground elevation and traversability.

``integrate`` takes one scan already in the map frame (SLAM gives the sensor pose, so the
mapper never sees sensor-frame points) and its sensor origin: one origin for the whole scan, or
one per point for a deskewed sweep. Per scan it

1. classifies points against the local ground (``ground.classify_points``),
2. grows the grid if it is not fixed and the beams leave it,
3. traces every beam's free part in 2-D and marks obstacle hits, each cell at most once per scan
   for a miss and once for a hit, the hit winning (``raytrace.trace_free``),
4. adds the log-odds and clamps them,
5. fuses the ground points into the elevation and edge layers (``elevation.update_elevation``).

Slope, step and traversability are derived lazily from these layers when asked for
(``traversability``).

Evidence from other robots: ``log_odds`` is the live float32 array (row = y, col = x, origin =
outer corner of cell (0, 0)); ``add_log_odds`` adds another grid's evidence on the same lattice
and clamps, and ``ensure_covers`` grows a growing grid first. Sums of log-odds are the Bayesian
fusion of independent observers; keeping the merge idempotent is the exchange's job
(``robot_agent.exchange``), which holds each source's contribution separately.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from robot_agent.mapping.config import MappingConfig
from robot_agent.mapping.elevation import update_elevation
from robot_agent.mapping.grid import GridGeometry
from robot_agent.mapping.ground import PointClass, classify_points
from robot_agent.mapping.raytrace import trace_free
from robot_agent.mapping.ros import RosOccupancyGrid, occupancy_values
from robot_agent.mapping.traversability import (
    centre_heights,
    edge_gradient,
    edge_mask,
    slope_deg,
    step_onto,
    traversability,
)

UNKNOWN = -1
FREE = 0
OCCUPIED = 1

_OBSTACLE = np.uint8(PointClass.OBSTACLE)


@njit(cache=True)
def _mark_hits(
    pts: np.ndarray,
    cls: np.ndarray,
    origin_x: float,
    origin_y: float,
    inv_res: float,
    rows: int,
    cols: int,
    stamp: np.ndarray,
    scan_id: int,
    out: np.ndarray,
) -> int:
    """Record the cells of obstacle points, once per scan; returns how many."""
    n_out = 0
    for i in range(pts.shape[0]):
        if cls[i] != _OBSTACLE:
            continue
        ix = int(np.floor((pts[i, 0] - origin_x) * inv_res))
        iy = int(np.floor((pts[i, 1] - origin_y) * inv_res))
        if 0 <= ix < cols and 0 <= iy < rows:
            c = iy * cols + ix
            if stamp[c] != scan_id:
                stamp[c] = scan_id
                out[n_out] = c
                n_out += 1
    return n_out


@njit(cache=True)
def _apply_log_odds(
    log_odds: np.ndarray,
    free_cells: np.ndarray,
    n_free: int,
    hit_cells: np.ndarray,
    n_hit: int,
    hit_stamp: np.ndarray,
    scan_id: int,
    l_hit: float,
    l_miss: float,
    l_min: float,
    l_max: float,
) -> int:
    """One hit per hit cell, one miss per free cell not hit in this scan; returns misses."""
    for k in range(n_hit):
        c = hit_cells[k]
        log_odds[c] = min(max(log_odds[c] + l_hit, l_min), l_max)
    n_miss = 0
    for k in range(n_free):
        c = free_cells[k]
        if hit_stamp[c] == scan_id:
            continue
        log_odds[c] = min(max(log_odds[c] + l_miss, l_min), l_max)
        n_miss += 1
    return n_miss


@dataclass(frozen=True)
class ScanStats:
    """What one ``integrate`` call did: points per class and cells updated."""

    classes: dict[str, int]
    hit_cells: int
    miss_cells: int
    elevation_cells: int
    grew: bool


class OccupancyGrid:
    """Log-odds occupancy grid with a ground-elevation layer; fixed or growing (see config)."""

    def __init__(self, config: MappingConfig | None = None) -> None:
        self.config = config if config is not None else MappingConfig()
        cfg = self.config
        self.fixed = cfg.bounds is not None
        if cfg.bounds is not None:
            geometry = GridGeometry.from_bounds(cfg.bounds, cfg.resolution_m)
        else:
            # Snap to the lattice of whole cells from the map origin, so grids of different
            # robots (and the same robot after growing) share cells
            res, half = cfg.resolution_m, cfg.initial_size_m / 2
            cx, cy = cfg.initial_center
            x0 = math.floor((cx - half) / res) * res
            y0 = math.floor((cy - half) / res) * res
            geometry = GridGeometry.from_bounds((x0, y0, cx + half, cy + half), res)
        self._chunk_cells = max(1, int(round(cfg.chunk_m / cfg.resolution_m)))
        self._scan_id = 0
        self.last_classes: np.ndarray | None = None
        """(N,) uint8 ``PointClass`` of the last integrated scan, in its point order: the local
        planner reads the obstacles of that scan here instead of classifying it a second time."""
        self._allocate(geometry)

    # ----------------------------------------------------------------------- storage

    def _allocate(self, geometry: GridGeometry) -> None:
        rows, cols = geometry.shape
        n = rows * cols
        self.geometry = geometry
        self._log_odds = np.zeros((rows, cols), dtype=np.float32)
        self._elevation = np.full((rows, cols), np.nan, dtype=np.float32)
        self._offset_x = np.zeros((rows, cols), dtype=np.float32)
        self._offset_y = np.zeros((rows, cols), dtype=np.float32)
        self._elevation_count = np.zeros((rows, cols), dtype=np.uint16)
        self._cand_elevation = np.zeros((rows, cols), dtype=np.float32)
        self._cand_count = np.zeros((rows, cols), dtype=np.uint16)
        # Edges to the +x / +y neighbour: scans, mean height difference, mean centroid offset
        self._edge_n = np.zeros((2, rows, cols), dtype=np.uint16)
        self._edge_dz = np.zeros((2, rows, cols), dtype=np.float32)
        self._edge_sx = np.zeros((2, rows, cols), dtype=np.float32)
        self._edge_sy = np.zeros((2, rows, cols), dtype=np.float32)
        # Long edges to the cell slope_k away at +x / +y, the same fields
        self._long_n = np.zeros((2, rows, cols), dtype=np.uint16)
        self._long_dz = np.zeros((2, rows, cols), dtype=np.float32)
        self._long_sx = np.zeros((2, rows, cols), dtype=np.float32)
        self._long_sy = np.zeros((2, rows, cols), dtype=np.float32)
        # Per-scan bookkeeping (flat): stamps dedupe cells, buffers list them
        self._miss_stamp = np.full(n, -1, dtype=np.int32)
        self._hit_stamp = np.full(n, -1, dtype=np.int32)
        self._elev_stamp = np.full(n, -1, dtype=np.int32)
        self._free_buf = np.empty(n, dtype=np.int32)
        self._hit_buf = np.empty(n, dtype=np.int32)
        self._elev_buf = np.empty(n, dtype=np.int32)
        self._scratch_sum = np.zeros((n, 3), dtype=np.float64)
        self._scratch_n = np.zeros(n, dtype=np.int32)
        self._derived: dict[str, np.ndarray] = {}

    def _grow(self, x_min: float, y_min: float, x_max: float, y_max: float) -> bool:
        geometry, (dr, dc) = self.geometry.grown_to_cover(
            x_min, y_min, x_max, y_max, chunk_cells=self._chunk_cells
        )
        if geometry is self.geometry:
            return False
        old_rows, old_cols = self.geometry.shape
        layers = (
            "_log_odds", "_elevation", "_offset_x", "_offset_y", "_elevation_count",
            "_cand_elevation", "_cand_count", "_edge_n", "_edge_dz", "_edge_sx", "_edge_sy",
            "_long_n", "_long_dz", "_long_sx", "_long_sy",
        )  # fmt: skip
        old = [getattr(self, name) for name in layers]
        self._allocate(geometry)
        for name, values in zip(layers, old, strict=True):
            getattr(self, name)[..., dr : dr + old_rows, dc : dc + old_cols] = values
        return True

    def ensure_covers(self, bounds: tuple[float, float, float, float]) -> bool:
        """Grow (a growing grid) to cover (x_min, y_min, x_max, y_max); True if it grew."""
        if self.fixed:
            return False
        return self._grow(*bounds)

    # ----------------------------------------------------------------------- updates

    def integrate(
        self,
        points_map: np.ndarray,
        origin_map: np.ndarray,
        *,
        no_return: np.ndarray | None = None,
    ) -> ScanStats:
        """Add one scan: (N, 3) map-frame points, sensor origin (3,) or per point (N, 3).

        ``no_return`` (N,) bool marks virtual points along beams that returned nothing (any
        distance along the beam, e.g. the sensor's max range); they clear a limited stretch of
        the band when the beam points level or up.
        """
        cfg = self.config
        pts = np.ascontiguousarray(points_map, dtype=np.float64).reshape(-1, 3)
        origins = np.ascontiguousarray(origin_map, dtype=np.float64).reshape(-1, 3)
        n = pts.shape[0]
        if origins.shape[0] not in (1, n):
            raise ValueError(f"origin_map must be (3,) or ({n}, 3), got {np.shape(origin_map)}")
        if no_return is None:
            nr = np.zeros(n, dtype=np.bool_)
        else:
            nr = np.ascontiguousarray(no_return, dtype=np.bool_).reshape(-1)
            if nr.shape[0] != n:
                raise ValueError(f"no_return must have {n} entries, got {nr.shape[0]}")

        # Classify points against the local ground
        cls, t_free = self._classify(pts, origins, nr)

        # Grow a growing grid to cover the origins and the traced part of every beam
        grew = False
        if not self.fixed and n:
            used = t_free > 0
            o = origins if origins.shape[0] == 1 else origins[used]
            ends = o[:, :2] + t_free[used, None] * (pts[used, :2] - o[:, :2])
            lo = np.minimum(ends.min(axis=0, initial=np.inf), origins[:, :2].min(axis=0))
            hi = np.maximum(ends.max(axis=0, initial=-np.inf), origins[:, :2].max(axis=0))
            grew = self._grow(lo[0], lo[1], hi[0], hi[1])

        # Trace free space and mark hits, each cell once per scan
        self._scan_id += 1
        sid = self._scan_id
        g = self.geometry
        rows, cols = g.shape
        ox, oy = g.origin
        inv_res = 1.0 / g.resolution
        n_free = trace_free(
            pts, origins, cls, t_free, ox, oy, inv_res, rows, cols,
            self._miss_stamp, sid, self._free_buf,
        )  # fmt: skip
        n_hit = _mark_hits(
            pts, cls, ox, oy, inv_res, rows, cols, self._hit_stamp, sid, self._hit_buf
        )

        # Add the log-odds
        n_miss = _apply_log_odds(
            self._log_odds.reshape(-1), self._free_buf, n_free, self._hit_buf, n_hit,
            self._hit_stamp, sid, cfg.l_hit, cfg.l_miss, cfg.l_min, cfg.l_max,
        )  # fmt: skip

        # Fuse the ground heights into the elevation and edge layers
        n_elev = update_elevation(
            pts, origins, cls, cfg.elevation_max_range_m, ox, oy, inv_res, rows, cols,
            self._elev_stamp, sid, self._scratch_sum, self._scratch_n, self._elev_buf,
            self._elevation.reshape(-1), self._offset_x.reshape(-1), self._offset_y.reshape(-1),
            self._elevation_count.reshape(-1),
            self._cand_elevation.reshape(-1), self._cand_count.reshape(-1),
            self._edge_n.reshape(2, -1), self._edge_dz.reshape(2, -1),
            self._edge_sx.reshape(2, -1), self._edge_sy.reshape(2, -1),
            self._long_n.reshape(2, -1), self._long_dz.reshape(2, -1),
            self._long_sx.reshape(2, -1), self._long_sy.reshape(2, -1), cfg.slope_k,
            cfg.elevation_max_count, cfg.max_step_m, cfg.elevation_switch_votes,
        )  # fmt: skip
        self._derived.clear()
        self.last_classes = cls

        counts = np.bincount(cls, minlength=len(PointClass))
        return ScanStats(
            classes={c.name.lower(): int(counts[c]) for c in PointClass},
            hit_cells=int(n_hit),
            miss_cells=int(n_miss),
            elevation_cells=int(n_elev),
            grew=grew,
        )

    def _classify(
        self, pts: np.ndarray, origins: np.ndarray, no_return: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        n = pts.shape[0]
        cls = np.empty(n, dtype=np.uint8)
        t_free = np.empty(n, dtype=np.float64)
        classify_points(
            pts,
            origins,
            no_return,
            cfg.sensor_height_m,
            math.tan(math.radians(cfg.ground_max_slope_deg)),
            cfg.ground_tolerance_m,
            cfg.ground_stack_tolerance_m,
            cfg.ground_window_m,
            cfg.max_step_m,
            cfg.band_top_m,
            cfg.min_range_m,
            cfg.max_range_m,
            cfg.no_return_range_m,
            cfg.sectors,
            cls,
            t_free,
        )
        return cls, t_free

    def classify(self, points_map: np.ndarray, origin_map: np.ndarray) -> np.ndarray:
        """(N,) uint8 ``PointClass`` of a map-frame scan, as ``integrate`` would classify it
        (without changing the map): lets the local planner see the same obstacles as the map,
        judged against the local ground rather than a fixed height band of the robot's frame."""
        pts = np.ascontiguousarray(points_map, dtype=np.float64).reshape(-1, 3)
        origins = np.ascontiguousarray(origin_map, dtype=np.float64).reshape(-1, 3)
        if origins.shape[0] not in (1, pts.shape[0]):
            raise ValueError(f"origin_map must be (3,) or ({pts.shape[0]}, 3)")
        return self._classify(pts, origins, np.zeros(pts.shape[0], dtype=np.bool_))[0]

    def add_log_odds(self, delta: np.ndarray, geometry: GridGeometry) -> None:
        """Add evidence ``delta`` laid out on ``geometry`` (same lattice), then clamp.

        A growing grid first grows to cover it; a fixed grid takes the overlap only.
        """
        delta = np.asarray(delta, dtype=np.float32)
        if delta.shape != geometry.shape:
            raise ValueError(f"delta has shape {delta.shape}, geometry says {geometry.shape}")
        self.ensure_covers(geometry.bounds)
        r0, c0 = self.geometry.offset_of(geometry)
        rows, cols = self.geometry.shape
        # Overlap of the two grids, in this grid's cells
        a0, b0 = max(r0, 0), max(c0, 0)
        a1, b1 = min(r0 + delta.shape[0], rows), min(c0 + delta.shape[1], cols)
        if a1 <= a0 or b1 <= b0:
            return
        region = self._log_odds[a0:a1, b0:b1]
        region += delta[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0]
        np.clip(region, self.config.l_min, self.config.l_max, out=region)
        self._derived.clear()

    # ----------------------------------------------------------------------- geometry

    @property
    def origin(self) -> tuple[float, float]:
        """(x, y) of the outer corner of cell (0, 0)."""
        return self.geometry.origin

    @property
    def resolution(self) -> float:
        return self.geometry.resolution

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (cells along y, cells along x)."""
        return self.geometry.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.geometry.bounds

    def world_to_cell(self, xy: np.ndarray | tuple[float, float]) -> np.ndarray:
        """(..., 2) (x, y) -> (..., 2) (row, col); may fall outside the grid."""
        return self.geometry.world_to_cell(xy)

    def cell_to_world(self, rc: np.ndarray | tuple[int, int]) -> np.ndarray:
        """(..., 2) (row, col) -> (..., 2) (x, y) of the cell centres."""
        return self.geometry.cell_to_world(rc)

    # ----------------------------------------------------------------------- layers

    @property
    def log_odds(self) -> np.ndarray:
        """The live (rows, cols) float32 log-odds; 0 = never observed. Writes go into the map."""
        return self._log_odds

    @property
    def elevation(self) -> np.ndarray:
        """(rows, cols) float32 fused mean ground height, NaN where no ground was seen.

        Measured at the centroid ``cell centre + (elevation_offset_x, _y)``, not the centre;
        ``ground_height()`` gives it at the centre.
        """
        return self._elevation

    @property
    def elevation_offset_x(self) -> np.ndarray:
        return self._offset_x

    @property
    def elevation_offset_y(self) -> np.ndarray:
        return self._offset_y

    @property
    def elevation_count(self) -> np.ndarray:
        """(rows, cols) scans fused into each elevation cell (capped)."""
        return self._elevation_count

    def probability(self) -> np.ndarray:
        """(rows, cols) float32 occupancy probability (0.5 where never observed)."""
        return (1.0 / (1.0 + np.exp(-self._log_odds))).astype(np.float32)

    def state(self) -> np.ndarray:
        """(rows, cols) int8 tri-state: -1 unknown, 0 free, 1 occupied."""
        out = np.full(self.shape, UNKNOWN, dtype=np.int8)
        out[self._log_odds < self.config.free_log_odds] = FREE
        out[self._log_odds > self.config.occupied_log_odds] = OCCUPIED
        return out

    def known_mask(self) -> np.ndarray:
        """(rows, cols) bool: free or occupied."""
        return self.state() != UNKNOWN

    def _cached(self, key: str) -> np.ndarray:
        """Derived layers, computed on demand and dropped by every update."""
        if key in self._derived:
            return self._derived[key]
        cfg = self.config
        if key == "ground":
            # Obstacle cells hold obstacle bottoms taken for ground: leave them out
            occupied = self._log_odds > cfg.occupied_log_odds
            self._derived[key] = np.where(occupied, np.float32(np.nan), self._elevation)
        elif key == "edges":
            # Edges the step test may use: not touching an occupied cell
            occupied = self._log_odds > cfg.occupied_log_odds
            self._derived[key] = edge_mask(self._edge_n, occupied, min_votes=1)
        elif key == "raw_step":
            # Rise onto each cell before the slope correction (at most 0.04 m on 20 degrees)
            use = self._cached("edges") & (self._edge_n >= cfg.step_min_votes)
            flat = np.zeros(self.shape, dtype=np.float32)
            self._derived[key] = step_onto(
                use, self._edge_dz, self._edge_sx, self._edge_sy, flat, flat,
                resolution=cfg.resolution_m,
            )  # fmt: skip
        elif key in ("gx", "gy"):
            # Leave out of the fits: edges ending at or right beside an obstacle (face bottoms
            # and noise-displaced face points taken for ground gather there; the robot's centre
            # cannot get this close anyway), at a cell a step above its neighbours (an obstacle
            # top or face taken for ground), and edges steeper than any ground
            near = self._log_odds > cfg.occupied_log_odds
            margin = int(round(cfg.slope_obstacle_margin_m / cfg.resolution_m))
            if margin > 0 and near.any():
                near = cv2.dilate(near.view(np.uint8), np.ones((2 * margin + 1,) * 2, np.uint8))
                near = near.view(bool)
            near = near | (self._cached("raw_step") > cfg.max_step_m)
            k = cfg.slope_k
            use = edge_mask(self._long_n, near, min_votes=1, k=k)
            tan_ground = math.tan(math.radians(cfg.ground_max_slope_deg))
            use &= np.abs(self._long_dz) <= tan_ground * k * cfg.resolution_m
            half = max(1, int(round(cfg.slope_window_m / cfg.resolution_m)))
            self._derived["gx"], self._derived["gy"] = edge_gradient(
                use,
                self._long_dz,
                self._long_sx,
                self._long_sy,
                resolution=cfg.resolution_m,
                half_window=half,
                min_edges=cfg.slope_min_edges,
                min_spread=cfg.slope_min_spread_cells,
            )
        elif key == "slope":
            self._derived[key] = slope_deg(self._cached("gx"), self._cached("gy"))
        elif key == "height":
            self._derived[key] = centre_heights(
                self._cached("ground"),
                self._offset_x,
                self._offset_y,
                self._cached("gx"),
                self._cached("gy"),
            )
        elif key == "step":
            use = self._cached("edges") & (self._edge_n >= cfg.step_min_votes)
            self._derived[key] = step_onto(
                use,
                self._edge_dz,
                self._edge_sx,
                self._edge_sy,
                self._cached("gx"),
                self._cached("gy"),
                resolution=cfg.resolution_m,
            )
        elif key == "traversability":
            self._derived[key] = traversability(
                self.state(),
                self._cached("slope"),
                self._cached("step"),
                max_slope_deg=cfg.max_slope_deg,
                max_step_m=cfg.max_step_m,
            )
        return self._derived[key]

    def ground_height(self) -> np.ndarray:
        """(rows, cols) float32 ground height at the cell centres; NaN unknown or occupied."""
        return self._cached("height")

    def slope_deg(self) -> np.ndarray:
        """(rows, cols) float32 terrain slope from a local gradient fit; NaN where unknown."""
        return self._cached("slope")

    def step_m(self) -> np.ndarray:
        """(rows, cols) float32 largest rise onto the cell from a 4-neighbour, over edges seen
        in ``step_min_votes`` scans; NaN where there is no such edge."""
        return self._cached("step")

    def traversability(self) -> np.ndarray:
        """(rows, cols) int8: -1 unknown, 0 not traversable, 1 traversable.

        Not traversable: occupied, or slope > max_slope_deg, or step > max_step_m. Traversable:
        free and not flagged. Unknown: the rest (see ``traversability.traversability``).
        """
        return self._cached("traversability")

    def traversable(self) -> np.ndarray:
        """(rows, cols) bool: traversability() == 1 (unknown counts as not traversable)."""
        return self.traversability() == 1

    # ----------------------------------------------------------------------- export

    def to_occupancy_values(self) -> RosOccupancyGrid:
        """``nav_msgs/OccupancyGrid``-style values: -1 unknown, else round(100 p); yaw 0."""
        values = occupancy_values(self.probability(), self.state())
        rows, cols = self.shape
        return RosOccupancyGrid(
            data=values.reshape(-1),
            width=cols,
            height=rows,
            resolution=self.resolution,
            origin=(self.origin[0], self.origin[1], 0.0),
        )
