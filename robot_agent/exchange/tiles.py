"""The shared map geometry and its tiles: how a log-odds grid is cut, quantized and packed.

All robots share one world-aligned grid (start poses are known, so every robot's map frame is
the world frame): the world rectangle centred on the origin, cell (row, col) centred at
``origin + ((col + 0.5) res, (row + 0.5) res)``, the world server's truth-grid convention.
The grid is cut into square tiles of ``tile_cells`` cells; edge tiles are padded with unknown
(0) cells that are cropped away again when a grid is assembled.

On the wire a tile is its log-odds quantized to int8 (``q = round(l / quant_step)``, clipped to
±127) and zlib-compressed. Quantizing is what makes the merge exact: fused values are integer
sums, the same in any order on every robot.
"""

from __future__ import annotations

import hashlib
import math
import zlib
from dataclasses import dataclass

import numpy as np

Q_MAX = 127


@dataclass(frozen=True)
class GridSpec:
    """Shape, placement, tiling and quantization of the team's shared grid."""

    shape: tuple[int, int]
    resolution_m: float = 0.1
    origin_xy: tuple[float, float] = (0.0, 0.0)
    tile_cells: int = 32
    quant_step: float = 0.05
    zlib_level: int = 6

    @classmethod
    def for_world(
        cls,
        size_m: tuple[float, float],
        *,
        resolution_m: float = 0.1,
        tile_cells: int = 32,
        quant_step: float = 0.05,
    ) -> GridSpec:
        """The grid of a world ``size_m = (W, H)`` centred on the origin."""
        w, h = size_m
        cols = int(math.ceil(w / resolution_m - 1e-9))
        rows = int(math.ceil(h / resolution_m - 1e-9))
        return cls(
            shape=(rows, cols),
            resolution_m=resolution_m,
            origin_xy=(-w / 2, -h / 2),
            tile_cells=tile_cells,
            quant_step=quant_step,
        )

    @property
    def tiles_shape(self) -> tuple[int, int]:
        t = self.tile_cells
        return (-(-self.shape[0] // t), -(-self.shape[1] // t))

    @property
    def n_tiles(self) -> int:
        rows, cols = self.tiles_shape
        return rows * cols

    @property
    def padded_shape(self) -> tuple[int, int]:
        rows, cols = self.tiles_shape
        return (rows * self.tile_cells, cols * self.tile_cells)

    @property
    def grid_id(self) -> str:
        """Short fingerprint: peers with different grids must not merge tiles."""
        text = f"{self.shape}|{self.resolution_m}|{self.origin_xy}|{self.tile_cells}|"
        text += f"{self.quant_step}"
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def q_limit(self) -> int:
        return Q_MAX

    def tile_slices(self, tile: int) -> tuple[slice, slice]:
        """Row and column slices of a tile in the padded grid."""
        _, cols = self.tiles_shape
        r, c = divmod(int(tile), cols)
        t = self.tile_cells
        return slice(r * t, (r + 1) * t), slice(c * t, (c + 1) * t)

    def quantize(self, logodds: np.ndarray) -> np.ndarray:
        """(rows, cols) float log-odds → padded int8 grid."""
        logodds = np.asarray(logodds)
        if logodds.shape != self.shape:
            raise ValueError(f"grid has shape {logodds.shape}, expected {self.shape}")
        q = np.zeros(self.padded_shape, dtype=np.int8)
        scaled = np.rint(np.nan_to_num(logodds, nan=0.0) / self.quant_step)
        q[: self.shape[0], : self.shape[1]] = np.clip(scaled, -Q_MAX, Q_MAX)
        return q

    def as_tiles(self, padded: np.ndarray) -> np.ndarray:
        """Padded (R·t, C·t) grid → (n_tiles, t, t) view, tile index row-major."""
        rows, cols = self.tiles_shape
        t = self.tile_cells
        return padded.reshape(rows, t, cols, t).swapaxes(1, 2).reshape(rows * cols, t, t)

    def from_tiles(self, tiles: np.ndarray) -> np.ndarray:
        """(n_tiles, t, t) → (rows, cols) grid, padding cropped."""
        rows, cols = self.tiles_shape
        t = self.tile_cells
        full = tiles.reshape(rows, cols, t, t).swapaxes(1, 2).reshape(rows * t, cols * t)
        return full[: self.shape[0], : self.shape[1]]


def encode_tile(q: np.ndarray, *, level: int = 6) -> bytes:
    """int8 (t, t) tile → zlib bytes."""
    return zlib.compress(np.ascontiguousarray(q, dtype=np.int8).tobytes(), level)


def decode_tile(data: bytes, *, tile_cells: int) -> np.ndarray:
    """zlib bytes → int8 (t, t); raises ValueError on anything else."""
    try:
        raw = zlib.decompress(data, bufsize=tile_cells * tile_cells)
    except zlib.error as exc:
        raise ValueError(f"tile data is not zlib: {exc}") from exc
    if len(raw) != tile_cells * tile_cells:
        raise ValueError(f"tile has {len(raw)} cells, expected {tile_cells * tile_cells}")
    tile = np.frombuffer(raw, dtype=np.int8).reshape(tile_cells, tile_cells)
    if int(tile.min()) < -Q_MAX:
        raise ValueError("tile holds -128, outside the quantized range")
    return tile
