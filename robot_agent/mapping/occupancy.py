"""The robot's occupancy grid: log-odds evidence, ground elevation and traversability.

``integrate`` takes one scan already in the map frame (SLAM gives the sensor pose, so the
mapper never sees sensor-frame points) and its sensor origin: one origin for the whole scan, or
one per point for a deskewed sweep. Per scan it

1. classifies points against the local ground (``ground.classify_points``),
2. grows the grid if it is not fixed and the beams leave it,
3. traces every beam's free part in 2-D and marks obstacle hits, each cell at most once per scan
   for a miss and once for a hit, the hit winning (``raytrace.trace_free``); with
   ``gap_fill_deg``, virtual beams also clear the gaps between a coarse sweep's columns
   (``gapfill``),
4. adds the log-odds and clamps them,
5. fuses the ground points into the elevation and edge layers (``elevation.update_elevation``).

Slope, step and traversability are derived lazily from these layers when asked for
(``traversability``), and only where a write changed their inputs (see "derived layers").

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

from robot_agent.mapping.elevation import update_elevation
from robot_agent.mapping.gapfill import gap_beams
from robot_agent.mapping.grid import FREE, OCCUPIED, UNKNOWN, GridGeometry
from robot_agent.mapping.ground import PointClass, classify_points
from robot_agent.mapping.raytrace import trace_free, trace_from
from robot_agent.mapping.ros import RosOccupancyGrid, occupancy_values
from robot_agent.mapping.traversability import (
    WIDEN,
    centre_heights,
    edge_gradient,
    edge_mask,
    slope_deg,
    step_onto,
    traversability,
)
from usar_swarm.base.config.mapping import MappingConfig

_OBSTACLE = np.uint8(PointClass.OBSTACLE)

# Side in cells of the tiles the derived layers are recomputed by (at least the influence
# diameter, so a changed cell dirties at most 2 x 2 tiles)
DERIVED_TILE_CELLS = 96


def _slope_half_window(cfg: MappingConfig) -> int:
    return max(1, int(round(cfg.slope_window_m / cfg.resolution_m)))


def influence_radius(cfg: MappingConfig) -> int:
    """Cells: how far a change of a raw layer (tri-state, elevation, edge statistics) can move
    a derived layer. The chain: obstacle-margin dilation (or the raw step, one neighbour), the
    long edge (``slope_k``), the widest slope-fit window (``edge_gradient`` widens the narrow
    one by ``WIDEN``), the step's neighbour, plus one cell to spare."""
    margin = int(round(cfg.slope_obstacle_margin_m / cfg.resolution_m))
    half = _slope_half_window(cfg)
    widest = max([half] + [int(round(half * f)) for f in WIDEN])
    return max(margin, 1) + cfg.slope_k + widest + 1 + 1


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
class SourceLimits:
    """What differs between the sensors a grid takes points from: the range of hits and
    ground (free space beyond it up to it only), how far a beam without a return clears, and
    the sensor's height above the ground at rest (the ground chain starts there)."""

    min_range_m: float
    max_range_m: float
    no_return_range_m: float
    sensor_height_m: float

    @classmethod
    def of(cls, cfg: MappingConfig) -> SourceLimits:
        """The config's own limits: the lidar's."""
        return cls(
            min_range_m=cfg.min_range_m,
            max_range_m=cfg.max_range_m,
            no_return_range_m=cfg.no_return_range_m,
            sensor_height_m=cfg.sensor_height_m,
        )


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

    _state: np.ndarray | None  # tri-state, rebuilt from the log-odds when dropped
    _edge_cells: np.ndarray | None  # cells that may index edge statistics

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
        self._radius = influence_radius(cfg)
        self._tile = max(DERIVED_TILE_CELLS, 2 * self._radius + 1)
        self.layer_updates = 0
        """How many times the derived layers were brought up to date."""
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
        self._reset_derived()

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
        source: SourceLimits | None = None,
    ) -> ScanStats:
        """Add one scan: (N, 3) map-frame points, sensor origin (3,) or per point (N, 3).

        ``no_return`` (N,) bool marks virtual points along beams that returned nothing (any
        distance along the beam, e.g. the sensor's max range); they clear a limited stretch of
        the band when the beam points level or up. ``source`` gives another sensor's range
        limits and height (default: the config's, the lidar's).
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
        cls, t_free = self._classify(pts, origins, nr, source)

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
        if cfg.gap_fill_deg > 0.0 and origins.shape[0] == 1 and source is None:
            # Virtual beams in the gaps between a coarse sweep's columns
            ends = gap_beams(
                pts, origins[0], cls, t_free, math.radians(cfg.gap_fill_deg),
                math.radians(cfg.gap_fill_max_deg), 0.5 * g.resolution,
            )  # fmt: skip
            n_free = trace_from(
                origins[0, 0], origins[0, 1], ends, ox, oy, inv_res, rows, cols,
                self._miss_stamp, sid, self._free_buf, n_free,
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
        # Derived layers: tri-state of the cells traced, tiles around those that changed
        self._log_odds_changed(np.concatenate((self._free_buf[:n_free], self._hit_buf[:n_hit])))
        self._ground_changed(self._elev_buf[:n_elev])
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
        self,
        pts: np.ndarray,
        origins: np.ndarray,
        no_return: np.ndarray,
        source: SourceLimits | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        limits = source or SourceLimits.of(cfg)
        n = pts.shape[0]
        cls = np.empty(n, dtype=np.uint8)
        t_free = np.empty(n, dtype=np.float64)
        classify_points(
            pts,
            origins,
            no_return,
            limits.sensor_height_m,
            math.tan(math.radians(cfg.ground_max_slope_deg)),
            cfg.ground_tolerance_m,
            cfg.ground_stack_tolerance_m,
            cfg.ground_window_m,
            cfg.max_step_m,
            cfg.band_top_m,
            limits.min_range_m,
            limits.max_range_m,
            limits.no_return_range_m,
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
        rr, cc = np.mgrid[a0:a1, b0:b1]
        self._log_odds_changed((rr * cols + cc).reshape(-1))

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
        """The live (rows, cols) float32 log-odds; 0 = never observed. Writes go into the map;
        call ``invalidate`` after writing here directly."""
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
        """(rows, cols) int8 tri-state: -1 unknown, 0 free, 1 occupied (a copy: the grid keeps
        its own, updated cell by cell as scans change it)."""
        return self._tri_state().copy()

    def known_mask(self) -> np.ndarray:
        """(rows, cols) bool: free or occupied."""
        return self._tri_state() != UNKNOWN

    # ----------------------------------------------------------------------- derived layers
    #
    # Slope, step, ground height and traversability come from the raw layers (log-odds through
    # the tri-state, elevation, edges) by a chain of local operations that reaches
    # ``influence_radius`` cells. They are kept per tile: a write marks the tiles within that
    # radius of the cells whose inputs it changed, and a request recomputes only those, each on
    # its tile grown by the radius. A scan changes cells within the lidar's range, so on a big
    # map a request costs a few tiles instead of the whole grid. A tile is always computed on
    # the same window whether one tile or all of them are recomputed, which keeps incremental
    # results bit-identical to a full recompute: the slope fit's window sums (running sums)
    # round differently with the origin of their window, so a window around the dirty cells
    # would not.

    def _tri_state(self) -> np.ndarray:
        """The grid's own tri-state (not a copy); rebuilt from the log-odds when dropped."""
        if self._state is None:
            cfg = self.config
            state = np.full(self.shape, UNKNOWN, dtype=np.int8)
            state[self._log_odds < cfg.free_log_odds] = FREE
            state[self._log_odds > cfg.occupied_log_odds] = OCCUPIED
            self._state = state
        return self._state

    def _reset_derived(self) -> None:
        """Drop every derived layer and the tri-state: the next request recomputes all tiles."""
        s = self._tile
        rows, cols = self.geometry.shape
        self._dirty = np.ones((-(-rows // s), -(-cols // s)), dtype=bool)
        self._derived: dict[str, np.ndarray] = {}
        self._handed_out: set[str] = set()
        self._state = None
        self._pending: list[np.ndarray] = []  # cells whose own layers change, nothing else
        self._edge_cells = None

    def invalidate(self) -> None:
        """Recompute every derived layer on the next request: for writes into ``log_odds`` (or
        another raw layer) that bypass ``integrate`` and ``add_log_odds``."""
        self._reset_derived()

    def _reach_tiles(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, m) tile rows and cols within ``influence_radius`` of each flat cell (a reach
        spans at most 2 tiles per axis when the tile is wider than its diameter; repeats pad)."""
        s, reach = self._tile, self._radius
        n_r, n_c = self._dirty.shape
        rr, cc = np.divmod(cells.astype(np.int64), self.geometry.shape[1])
        span = np.arange(-(-(2 * reach + 1) // s) + 1)
        r_lo, r_hi = np.maximum((rr - reach) // s, 0), np.minimum((rr + reach) // s, n_r - 1)
        c_lo, c_hi = np.maximum((cc - reach) // s, 0), np.minimum((cc + reach) // s, n_c - 1)
        tr = np.minimum(r_lo[:, None] + span, r_hi[:, None])
        tc = np.minimum(c_lo[:, None] + span, c_hi[:, None])
        return np.repeat(tr, len(span), axis=1), np.tile(tc, (1, len(span)))

    def _edge_cell_mask(self) -> np.ndarray:
        """(rows, cols) bool, a superset of the cells indexing edge statistics: every cell ground
        was fused into (rebuilt from the edges after a reset)."""
        if self._edge_cells is None:
            self._edge_cells = np.asarray(self._edge_n.any(axis=0) | self._long_n.any(axis=0))
        return self._edge_cells

    def _ground_changed(self, cells: np.ndarray) -> None:
        """Elevation and edges of the flat ``cells`` changed: their reach is dirty."""
        if cells.size == 0:
            return
        self._edge_cell_mask().reshape(-1)[cells] = True
        tr, tc = self._reach_tiles(cells)
        self._dirty[tr, tc] = True

    def _log_odds_changed(self, cells: np.ndarray) -> None:
        """The log-odds of flat ``cells`` changed: update their tri-state; where it changed,
        the cell's own ground, height and traversability are redone. The derived chain reads
        the log-odds only through the occupied mask, and only next to edges (the margin around
        obstacles, edges touching them): a change to or from occupied with edges that close
        dirties its reach; free <-> unknown, or away from all ground, is local."""
        if self._state is None or cells.size == 0:
            return  # everything is recomputed anyway
        cfg = self.config
        lo = self._log_odds.reshape(-1)[cells]
        new = np.full(lo.shape, UNKNOWN, dtype=np.int8)
        new[lo < cfg.free_log_odds] = FREE
        new[lo > cfg.occupied_log_odds] = OCCUPIED
        flat = self._state.reshape(-1)
        old = flat[cells]
        changed = new != old
        cells, old, new = cells[changed], old[changed], new[changed]
        flat[cells] = new
        if self._derived:
            self._pending.append(cells)
        chain = cells[(old == OCCUPIED) | (new == OCCUPIED)]
        if chain.size:
            # Edges within reach of the occupied mask: the margin (or a raw step's neighbour)
            # plus the long edge, one cell to spare; counted in an integral image
            reach = max(int(round(cfg.slope_obstacle_margin_m / cfg.resolution_m)), 1)
            reach += cfg.slope_k + 1
            rows, cols = self.geometry.shape
            sat = cv2.integral(self._edge_cell_mask().view(np.uint8))
            rr, cc = np.divmod(chain.astype(np.int64), cols)
            r0, r1 = np.maximum(rr - reach, 0), np.minimum(rr + reach + 1, rows)
            c0, c1 = np.maximum(cc - reach, 0), np.minimum(cc + reach + 1, cols)
            edges = sat[r1, c1] - sat[r0, c1] - sat[r1, c0] + sat[r0, c0]
            near = chain[edges > 0]
            if near.size:
                tr, tc = self._reach_tiles(near)
                self._dirty[tr, tc] = True

    def _layer(self, key: str, *, current: bool = True) -> np.ndarray:
        """A derived layer, brought up to date first (``current``) or as the last update left
        it (made now if there was none since the last reset). The array is the grid's own, so
        it is copied before the next update writes into it (callers may hold it)."""
        if (current or key not in self._derived) and (self._pending or self._dirty.any()):
            self._refresh()
        self._handed_out.add(key)
        return self._derived[key]

    def _refresh(self) -> None:
        """Redo the cell-local layers of the pending cells, then recompute the dirty tiles of
        every derived layer, each on its tile grown by the influence radius."""
        cfg = self.config
        s, reach = self._tile, self._radius
        rows, cols = self.geometry.shape
        state = self._tri_state()
        d = self._derived
        self.layer_updates += 1
        # Own the arrays about to be written: copy those handed out since the last update
        for key in self._handed_out & d.keys():
            d[key] = d[key].copy()
        self._handed_out.clear()

        # Cells whose state changed where nothing else depends on it: the layers that are
        # functions of the cell alone (slope and step there are unchanged)
        if self._pending and d:
            cells = np.concatenate(self._pending)
            occupied = self._log_odds.reshape(-1)[cells] > cfg.occupied_log_odds
            ground = np.where(occupied, np.float32(np.nan), self._elevation.reshape(-1)[cells])
            d["ground"].reshape(-1)[cells] = ground
            d["height"].reshape(-1)[cells] = centre_heights(
                ground,
                self._offset_x.reshape(-1)[cells],
                self._offset_y.reshape(-1)[cells],
                d["gx"].reshape(-1)[cells],
                d["gy"].reshape(-1)[cells],
            )
            d["traversability"].reshape(-1)[cells] = traversability(
                state.reshape(-1)[cells],
                d["slope"].reshape(-1)[cells],
                d["step"].reshape(-1)[cells],
                max_slope_deg=cfg.max_slope_deg,
                max_step_m=cfg.max_step_m,
            )
        self._pending = []

        # Dirty tiles: the whole chain on the tile grown by the reach
        for ti, tj in np.argwhere(self._dirty):
            r0, r1 = ti * s, min(ti * s + s, rows)
            c0, c1 = tj * s, min(tj * s + s, cols)
            w0, w1 = max(r0 - reach, 0), min(r1 + reach, rows)
            v0, v1 = max(c0 - reach, 0), min(c1 + reach, cols)
            layers = self._derive((w0, w1, v0, v1), (r0, r1, c0, c1), state)
            for key, values in layers.items():
                if key not in d:
                    d[key] = np.empty(values.shape[:-2] + (rows, cols), dtype=values.dtype)
                d[key][..., r0:r1, c0:c1] = values
        self._dirty[:] = False

    def _derive(
        self, window: tuple[int, int, int, int], inner: tuple[int, int, int, int], state: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Every derived layer on the cells ``inner`` (rows r0:r1, cols c0:c1), computed on
        ``window`` (the same, grown by ``influence_radius`` where the grid has cells): the
        chain up to the slope fits runs on the whole window, what is local to a cell (and to
        its neighbours, the steps) on the inner cells only."""
        cfg = self.config
        r0, r1, c0, c1 = window
        win = (slice(r0, r1), slice(c0, c1))
        e_win = (slice(None), slice(r0, r1), slice(c0, c1))
        edge_n, edge_dz = self._edge_n[e_win], self._edge_dz[e_win]
        edge_sx, edge_sy = self._edge_sx[e_win], self._edge_sy[e_win]
        long_n, long_dz = self._long_n[e_win], self._long_dz[e_win]
        occupied = self._log_odds[win] > cfg.occupied_log_odds
        # The inner cells in the window, and those grown by one (the steps' neighbours)
        i0, i1, j0, j1 = inner[0] - r0, inner[1] - r0, inner[2] - c0, inner[3] - c0
        cells = (slice(i0, i1), slice(j0, j1))
        e_cells = (slice(None), *cells)
        g0, g1 = max(i0 - 1, 0), min(i1 + 1, r1 - r0)
        h0, h1 = max(j0 - 1, 0), min(j1 + 1, c1 - c0)
        grown = (slice(g0, g1), slice(h0, h1))
        e_grown = (slice(None), *grown)
        in_grown = (slice(i0 - g0, i1 - g0), slice(j0 - h0, j1 - h0))
        g_win = (slice(inner[0], inner[1]), slice(inner[2], inner[3]))
        out: dict[str, np.ndarray] = {}

        # Ground: obstacle cells hold obstacle bottoms taken for ground, leave them out
        ground = np.where(occupied[cells], np.float32(np.nan), self._elevation[g_win])
        out["ground"] = ground
        # Edges the step test may use: not touching an occupied cell
        edges = edge_mask(edge_n, occupied, min_votes=1)
        out["edges"] = edges[e_cells]
        step_edges = edges & (edge_n >= cfg.step_min_votes)
        # Rise onto each cell before the slope correction (at most 0.04 m on 20 degrees)
        flat = np.zeros(occupied.shape, dtype=np.float32)
        raw_step = step_onto(
            step_edges, edge_dz, edge_sx, edge_sy, flat, flat, resolution=cfg.resolution_m
        )
        out["raw_step"] = raw_step[cells]
        # Leave out of the slope fits: edges ending at or right beside an obstacle (face
        # bottoms and noise-displaced face points taken for ground gather there; the robot's
        # centre cannot get this close anyway), at a cell a step above its neighbours (an
        # obstacle top or face taken for ground), and edges steeper than any ground
        near = occupied
        margin = int(round(cfg.slope_obstacle_margin_m / cfg.resolution_m))
        if margin > 0 and near.any():
            kernel = np.ones((2 * margin + 1,) * 2, np.uint8)
            near = cv2.dilate(near.view(np.uint8), kernel).view(bool)
        near = near | (raw_step > cfg.max_step_m)
        k = cfg.slope_k
        use = edge_mask(long_n, near, min_votes=1, k=k)
        tan_ground = math.tan(math.radians(cfg.ground_max_slope_deg))
        use &= np.abs(long_dz) <= tan_ground * k * cfg.resolution_m
        gx, gy = edge_gradient(
            use,
            long_dz,
            self._long_sx[e_win],
            self._long_sy[e_win],
            resolution=cfg.resolution_m,
            half_window=_slope_half_window(cfg),
            min_edges=cfg.slope_min_edges,
            min_spread=cfg.slope_min_spread_cells,
            cells=(g0, g1, h0, h1),
        )
        out["gx"], out["gy"] = gx[cells], gy[cells]
        # Slope, heights at the cell centres, and steps corrected by the local gradient
        out["slope"] = slope_deg(out["gx"], out["gy"])
        out["height"] = centre_heights(
            ground, self._offset_x[g_win], self._offset_y[g_win], out["gx"], out["gy"]
        )
        out["step"] = step_onto(
            step_edges[e_grown], edge_dz[e_grown], edge_sx[e_grown], edge_sy[e_grown],
            gx[grown], gy[grown], resolution=cfg.resolution_m,
        )[in_grown]  # fmt: skip
        out["traversability"] = traversability(
            state[g_win],
            out["slope"],
            out["step"],
            max_slope_deg=cfg.max_slope_deg,
            max_step_m=cfg.max_step_m,
        )
        return out

    def ground_height(self) -> np.ndarray:
        """(rows, cols) float32 ground height at the cell centres; NaN unknown or occupied."""
        return self._layer("height")

    def slope_deg(self) -> np.ndarray:
        """(rows, cols) float32 terrain slope from a local gradient fit; NaN where unknown."""
        return self._layer("slope")

    def step_m(self) -> np.ndarray:
        """(rows, cols) float32 largest rise onto the cell from a 4-neighbour, over edges seen
        in ``step_min_votes`` scans; NaN where there is no such edge."""
        return self._layer("step")

    def traversability(self, *, current: bool = True) -> np.ndarray:
        """(rows, cols) int8: -1 unknown, 0 not traversable, 1 traversable.

        Not traversable: occupied, or slope > max_slope_deg, or step > max_step_m. Traversable:
        free and not flagged. Unknown: the rest (see ``traversability.traversability``).
        ``current`` False: as the last update of the layers left it, without one now (the
        values an update gives do not depend on when it is made).
        """
        return self._layer("traversability", current=current)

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
