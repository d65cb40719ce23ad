"""The team map: a merge of per-source, versioned tiles that never double-counts evidence.

Each robot publishes its own evidence (its "source") as tiles with versions that only it
increases. The team map keeps, for every (source, tile), the latest version it has seen —
received tiles *replace* older ones of the same source, they are never added to them. So the
team map is a function of the set of (source, tile, latest version) alone: applying an update
twice, in any order or grouping, gives the same map (idempotent, commutative, associative), a
state-based CRDT. Should two updates ever carry the same (source, tile, version) but different
data, the one with the larger bytes wins, so even that case stays order-independent.

Fusion across sources works on the int8-quantized tiles, so it is exact integer arithmetic:

- ``sum`` (default): each source's log-odds counted once and added, clipped to ±127 steps.
  Robots observe independently, so adding their log-odds is the Bayesian combination; a robot
  that re-sends its map only replaces its own term.
- ``max_confidence``: per cell the source value of largest magnitude (ties → the occupied
  side). Safer when sources may share evidence (e.g. a robot seeded with a merged map).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from robot_agent.exchange.tiles import Q_MAX, GridSpec, decode_tile

FusionRule = Callable[[np.ndarray], np.ndarray]
FUSION_RULES: dict[str, FusionRule] = {}


def register_fusion(name: str) -> Callable[[FusionRule], FusionRule]:
    def wrap(fn: FusionRule) -> FusionRule:
        if name in FUSION_RULES:
            raise ValueError(f"fusion rule {name!r} registered twice")
        FUSION_RULES[name] = fn
        return fn

    return wrap


@register_fusion("sum")
def fuse_sum(stack: np.ndarray) -> np.ndarray:
    """(S, t, t) int8 → (t, t) int32: clipped sum over sources."""
    return np.minimum(np.maximum(stack.sum(axis=0, dtype=np.int32), -Q_MAX), Q_MAX)


@register_fusion("max_confidence")
def fuse_max_confidence(stack: np.ndarray) -> np.ndarray:
    """(S, t, t) int8 → (t, t) int32: the most confident source per cell."""
    values = stack.astype(np.int32)
    rank = 2 * np.abs(values) + (values > 0)
    pick = np.argmax(rank, axis=0)
    return np.take_along_axis(values, pick[None], axis=0)[0]


@dataclass(frozen=True)
class TileUpdate:
    """One source's tile at one version; ``data`` is the zlib int8 tile."""

    source: str
    tile: int
    version: int
    data: bytes

    @property
    def key(self) -> tuple[str, int]:
        return (self.source, self.tile)


class TeamMap:
    """Latest tile per (source, tile) and their fusion, kept up to date tile by tile."""

    def __init__(
        self,
        grid: GridSpec,
        *,
        fusion: str = "sum",
        occupied_logodds: float = 0.62,
        free_logodds: float = -0.62,
    ) -> None:
        if fusion not in FUSION_RULES:
            known = ", ".join(sorted(FUSION_RULES))
            raise ValueError(f"unknown fusion rule {fusion!r} (known: {known})")
        self.grid = grid
        self.fusion = fusion
        self._fuse = FUSION_RULES[fusion]
        # Tri-state thresholds in quantized steps (p = 0.65 / 0.35 by default)
        self._occ_q = occupied_logodds / grid.quant_step
        self._free_q = free_logodds / grid.quant_step
        self._versions: dict[str, np.ndarray] = {}
        self._data: dict[tuple[str, int], bytes] = {}
        self._tiles: dict[str, np.ndarray] = {}
        t = grid.tile_cells
        self._fused = np.zeros((grid.n_tiles, t, t), dtype=np.int32)
        self.rejected: Counter[str] = Counter()
        # The fused map's tri-state and digest, kept until a tile is fused again
        self._tristate: np.ndarray | None = None
        self._digest: str | None = None

    # ----------------------------------------------------------------------- merging

    def apply(self, updates: Iterable[TileUpdate]) -> int:
        """Merge updates; returns how many replaced what was held. Bad tiles are counted."""
        accepted = 0
        touched: set[int] = set()
        for update in updates:
            if self._apply_one(update):
                accepted += 1
                touched.add(update.tile)
        # Fuse each touched tile once
        for tile in touched:
            self._refuse(tile)
        if touched:
            self._tristate = self._digest = None
        return accepted

    def _apply_one(self, update: TileUpdate) -> bool:
        if not (0 <= update.tile < self.grid.n_tiles) or update.version < 1:
            self.rejected["malformed"] += 1
            return False
        held = self.version(update.source, update.tile)
        if update.version < held:
            return False
        if update.version == held and update.data <= self._data[update.key]:
            return False
        try:
            tile = decode_tile(update.data, tile_cells=self.grid.tile_cells)
        except ValueError:
            self.rejected["malformed"] += 1
            return False
        # Replace this source's tile, never add to it
        if update.source not in self._versions:
            t = self.grid.tile_cells
            self._versions[update.source] = np.zeros(self.grid.n_tiles, dtype=np.int64)
            self._tiles[update.source] = np.zeros((self.grid.n_tiles, t, t), dtype=np.int8)
        self._versions[update.source][update.tile] = update.version
        self._tiles[update.source][update.tile] = tile
        self._data[update.key] = update.data
        return True

    def merge(self, other: TeamMap) -> int:
        """Merge another team map's state (what a full exchange does)."""
        return self.apply(other.updates())

    def _refuse(self, tile: int) -> None:
        stack = np.stack([self._tiles[s][tile] for s in sorted(self._tiles)])
        self._fused[tile] = self._fuse(stack)

    # ----------------------------------------------------------------------- state

    @property
    def sources(self) -> list[str]:
        return sorted(self._versions)

    def version(self, source: str, tile: int) -> int:
        versions = self._versions.get(source)
        return 0 if versions is None else int(versions[tile])

    def versions(self, source: str) -> np.ndarray:
        """(n_tiles,) latest version held per tile of ``source`` (0: none)."""
        held = self._versions.get(source)
        return np.zeros(self.grid.n_tiles, dtype=np.int64) if held is None else held.copy()

    def source_tile(self, source: str, tile: int) -> np.ndarray | None:
        tiles = self._tiles.get(source)
        return None if tiles is None or self.version(source, tile) == 0 else tiles[tile]

    def update(self, source: str, tile: int) -> TileUpdate | None:
        """The held update for (source, tile), to relay or resend."""
        data = self._data.get((source, tile))
        if data is None:
            return None
        return TileUpdate(source, tile, self.version(source, tile), data)

    def updates(self) -> Iterator[TileUpdate]:
        for source, tile in sorted(self._data):
            update = self.update(source, tile)
            assert update is not None
            yield update

    def entries(self) -> frozenset[tuple[str, int, int]]:
        """The set of (source, tile, version) the map is a function of."""
        return frozenset((s, t, self.version(s, t)) for s, t in self._data)

    # ----------------------------------------------------------------------- views

    def fused_q(self) -> np.ndarray:
        """(rows, cols) int32 fused log-odds in quantization steps."""
        return self.grid.from_tiles(self._fused)

    def logodds(self) -> np.ndarray:
        """(rows, cols) float32 fused log-odds."""
        return (self.fused_q() * self.grid.quant_step).astype(np.float32)

    def source_q(self, source: str) -> np.ndarray:
        """(rows, cols) int8 log-odds steps of one source alone (zeros where it sent none)."""
        tiles = self._tiles.get(source)
        if tiles is None:
            return np.zeros(self.grid.shape, dtype=np.int8)
        return self.grid.from_tiles(tiles)

    def tristate(self, q: np.ndarray | None = None) -> np.ndarray:
        """(rows, cols) int8: −1 unknown, 0 free, 1 occupied (of the fused map, or of ``q``).

        The fused map's is computed once per change of the map; each call gets its own copy.
        """
        if q is None:
            if self._tristate is None:
                self._tristate = self._threshold(self.fused_q())
            return self._tristate.copy()
        return self._threshold(q)

    def _threshold(self, q: np.ndarray) -> np.ndarray:
        out = np.full(q.shape, -1, dtype=np.int8)
        out[q < self._free_q] = 0
        out[q > self._occ_q] = 1
        return out

    def ros_occupancy(self) -> np.ndarray:
        """(rows, cols) int8 ``nav_msgs/OccupancyGrid`` values: −1 unknown, else 0..100."""
        q = self.fused_q()
        p = 1.0 / (1.0 + np.exp(-q * self.grid.quant_step))
        out = np.rint(100.0 * p).astype(np.int8)
        out[q == 0] = -1
        return out

    def digest(self) -> str:
        """sha256 of the tri-state map: equal on robots that hold the same evidence."""
        if self._digest is None:
            h = hashlib.sha256(np.asarray(self.grid.shape, dtype=np.int64).tobytes())
            h.update(self.tristate().tobytes())
            self._digest = h.hexdigest()
        return self._digest

    def exact_digest(self) -> str:
        """sha256 of the fused values themselves (finer than :meth:`digest`)."""
        h = hashlib.sha256(np.asarray(self.grid.shape, dtype=np.int64).tobytes())
        h.update(self.fused_q().astype(np.int32).tobytes())
        return h.hexdigest()
