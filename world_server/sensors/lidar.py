"""VLP-16-style spinning lidar: the beam pattern and the rolling-shutter sweep.

A spinning lidar does not take a snapshot: column ``c`` of a sweep fires at ``c / cols`` of the
sweep period, from wherever the sensor is at that moment. ``LidarSweep`` reproduces that at the
resolution of the physics step: each step the world asks which columns fire during it
(``due_columns``), casts them from the sensor pose of that step, and hands the distances back
(``record``); the sweep that completes comes back as an organized scan matching the ``Scan``
message (``usar_swarm.base.geometry.scan_to_points`` turns it into sensor-frame points).

Conventions: ring ``r`` points at ``elevation[r]`` (ascending, radians); column ``c`` at
``azimuth[c] = -pi + c * 2 pi / cols`` (counter-clockwise from behind, so the seam between
sweeps is behind the sensor) and fires at ``col_time[c] = c * period / cols`` after the stamp;
range 0 means no return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from usar_swarm.base.config.models import LidarConfig
from usar_swarm.base.messages import Scan
from world_server.sensors.casters.base import RayCaster

_EPS_COLS = 1e-6  # slack, in columns, for float round-off in step times


@dataclass(frozen=True)
class BeamPattern:
    """Where each beam points and when each column fires, in the sensor frame."""

    elevation: np.ndarray  # (rings,) rad, ascending
    azimuth: np.ndarray  # (cols,) rad
    col_time: np.ndarray  # (cols,) s after the sweep start
    period: float  # s per sweep
    directions: np.ndarray  # (rings, cols, 3) unit vectors, x forward, z up
    by_column: np.ndarray = field(init=False, repr=False)  # (cols, rings, 3), C order

    def __post_init__(self) -> None:
        # Columns fire together, so store them contiguous: a step's run of columns is a view
        object.__setattr__(
            self, "by_column", np.ascontiguousarray(self.directions.transpose(1, 0, 2))
        )

    @classmethod
    def from_config(cls, cfg: LidarConfig) -> BeamPattern:
        rings, cols = cfg.rings, cfg.horizontal_resolution
        lo, hi = math.radians(cfg.fov_down_deg), math.radians(cfg.fov_up_deg)
        elevation = np.linspace(lo, hi, rings) if rings > 1 else np.array([(lo + hi) / 2])
        azimuth = -math.pi + np.arange(cols) * (2 * math.pi / cols)
        period = 1.0 / cfg.rate_hz
        col_time = np.arange(cols) * (period / cols)
        ce, se = np.cos(elevation)[:, None], np.sin(elevation)[:, None]
        directions = np.stack(
            [
                ce * np.cos(azimuth)[None],
                ce * np.sin(azimuth)[None],
                np.broadcast_to(se, (rings, cols)),
            ],
            axis=-1,
        )
        return cls(elevation, azimuth, col_time, period, directions)

    @property
    def rings(self) -> int:
        return len(self.elevation)

    @property
    def cols(self) -> int:
        return len(self.azimuth)


@dataclass(frozen=True)
class SweepScan:
    """One completed sweep, organized: ranges[ring, column] in metres, 0 = no return."""

    stamp: float
    seq: int
    ranges: np.ndarray  # (rings, cols) float32
    elevation: np.ndarray  # (rings,) float32
    azimuth: np.ndarray  # (cols,) float32
    col_time: np.ndarray  # (cols,) float32
    max_range: float

    def to_message(self, *, robot: str, mount: list[float], seq: int | None = None) -> Scan:
        return Scan(
            robot=robot,
            stamp=self.stamp,
            seq=self.seq if seq is None else seq,
            ranges=self.ranges,
            elevation=self.elevation,
            azimuth=self.azimuth,
            col_time=self.col_time,
            mount=list(mount),
            max_range=self.max_range,
        )


class LidarSweep:
    """Rolling-shutter sweep of one lidar: which columns fire when, and the noisy scan.

    Column firings are counted, not recomputed from the clock, so every column of every sweep
    fires exactly once and in order whatever the physics step (one that divides the period or
    one that does not); sweeps start at ``start_time + k * period`` (``start_time`` defaults to
    the first step's start).
    """

    def __init__(
        self,
        cfg: LidarConfig,
        *,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
        start_time: float | None = None,
    ) -> None:
        self.cfg = cfg
        self.pattern = BeamPattern.from_config(cfg)
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self._tau = self.pattern.period / self.pattern.cols
        self.reset(start_time)

    def reset(self, start_time: float | None = None) -> None:
        """Forget the sweep in progress; the next sweep starts at ``start_time`` (or the next
        step's start)."""
        self._t0 = start_time
        self._next = 0  # global index (sweep * cols + column) of the next column to fire
        self._pending: tuple[int, int] | None = None
        # Column-major, as the columns arrive: a step's distances are one contiguous block
        self._buffer = np.full((self.pattern.cols, self.pattern.rings), np.inf, np.float32)
        self._filled = 0

    def due_columns(self, t_start: float, dt: float) -> np.ndarray:
        """Columns (indices, in firing order) that fire during [t_start, t_start + dt).

        Advances the sweep: call once per physics step, then ``record`` their distances. A step
        may straddle two sweeps (the columns wrap from the last to 0); a step longer than a
        sweep is an error. After a gap of more than a sweep (a pause), the unfinished sweep is
        dropped and firing resumes with the next whole sweep.
        """
        cols = self.pattern.cols
        if dt >= self.pattern.period:
            raise ValueError(
                f"physics step {dt} s is not shorter than the lidar sweep {self.pattern.period} s"
            )
        if self._t0 is None:
            self._t0 = t_start
        if (t_start - self._t0) / self._tau - self._next > cols:
            # Too far behind: drop the partial sweep, restart at the next sweep boundary
            self._next = math.ceil((t_start - self._t0) / self._tau / cols - _EPS_COLS) * cols
            self._buffer.fill(np.inf)
            self._filled = 0
        end = max(self._next, math.ceil((t_start + dt - self._t0) / self._tau - _EPS_COLS))
        self._pending = (self._next, end)
        self._next = end
        return np.arange(self._pending[0], end, dtype=np.int64) % cols

    def due_fire_times(self) -> tuple[float, float]:
        """(firing time of the first column of the last ``due_columns``, time between two
        columns): column ``j`` of that step fires at ``first + j * interval``."""
        if self._pending is None or self._t0 is None:
            raise ValueError("due_fire_times() without a due_columns() step")
        return self._t0 + self._pending[0] * self._tau, self._tau

    def directions(self, cols: np.ndarray) -> np.ndarray:
        """Unit beam directions (len(cols) * rings, 3) in the sensor frame, column by column.

        A run of consecutive columns (every step but the one that wraps a sweep) is a
        read-only view, not a copy."""
        by_column = self.pattern.by_column
        n = len(cols)
        if n and cols[n - 1] - cols[0] == n - 1:
            return by_column[cols[0] : cols[0] + n].reshape(-1, 3)
        return by_column[cols].reshape(-1, 3)

    def rays(self, cols: np.ndarray, sensor_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame (origins, directions) of these columns from a 4x4 sensor pose."""
        d = self.directions(cols) @ sensor_pose[:3, :3].T
        o = np.broadcast_to(sensor_pose[:3, 3], d.shape).copy()
        return o, d

    def record(self, cols: np.ndarray, distances: np.ndarray) -> SweepScan | None:
        """Store the distances (inf = no hit) cast for ``cols``; return the sweep they complete.

        ``cols`` must be what the last ``due_columns`` returned.
        """
        if self._pending is None:
            raise ValueError("record() without a due_columns() step to answer")
        g0, g1 = self._pending
        if len(cols) != g1 - g0 or (len(cols) and cols[0] != g0 % self.pattern.cols):
            raise ValueError("record() got columns other than the last due_columns() returned")
        self._pending = None
        rings, ncols = self.pattern.rings, self.pattern.cols
        dist = np.reshape(distances, (len(cols), rings))
        done: SweepScan | None = None
        g, i = g0, 0
        while g < g1:  # at most two pieces: the end of one sweep and the start of the next
            sweep_end = (g // ncols + 1) * ncols
            stop = min(g1, sweep_end)
            c0 = g % ncols
            self._buffer[c0 : c0 + stop - g] = dist[i : i + stop - g]
            self._filled += stop - g
            i += stop - g
            if stop == sweep_end:
                if self._filled == ncols:
                    done = self._finish(g // ncols)
                self._buffer.fill(np.inf)
                self._filled = 0
            g = stop
        return done

    def step(
        self,
        t_start: float,
        dt: float,
        sensor_pose: np.ndarray,
        caster: RayCaster,
        *,
        exclude_robot: int | None = None,
    ) -> SweepScan | None:
        """One physics step in one call: fire the due columns from ``sensor_pose`` (4x4)."""
        cols = self.due_columns(t_start, dt)
        if not cols.size:
            return None
        origins, dirs = self.rays(cols, sensor_pose)
        dist = caster.cast(origins, dirs, self.cfg.max_range_m, exclude_robot=exclude_robot)
        return self.record(cols, dist)

    def _finish(self, sweep: int) -> SweepScan:
        """Noise, dropout and the range gate on a complete sweep."""
        cfg, pat = self.cfg, self.pattern
        # float32 throughout, as the scan goes out: numpy draws float32 normals (ziggurat) at
        # about twice the float64 rate, and the noise is centimetres on metres
        raw = np.ascontiguousarray(self._buffer.T)  # (rings, cols)
        hit = np.isfinite(raw)
        noise = self.rng.standard_normal(raw.shape, dtype=np.float32)
        noisy = raw + noise * np.float32(cfg.range_noise_std_m)
        keep = hit & (noisy >= cfg.min_range_m) & (noisy <= cfg.max_range_m) & (noisy > 0)
        if cfg.dropout_prob > 0:
            keep &= self.rng.random(raw.shape, dtype=np.float32) >= cfg.dropout_prob
        ranges = np.where(keep, noisy, np.float32(0.0))
        assert self._t0 is not None
        return SweepScan(
            stamp=self._t0 + sweep * pat.period,
            seq=sweep,
            ranges=ranges,
            elevation=pat.elevation.astype(np.float32),
            azimuth=pat.azimuth.astype(np.float32),
            col_time=pat.col_time.astype(np.float32),
            max_range=cfg.max_range_m,
        )
