"""Exchange payloads: map deltas and the beacon (pose, goals, what-I-hold summary).

MADE-Net's β (what robots share) is the local map, the position and the current and previous
goal: the map travels as :class:`MapDelta`, the rest as :class:`PeerBeacon`. Both are wire
messages of the shared codec, in column form (arrays and lists, no nested objects) so that
they encode to flat msgpack.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from robot_agent.exchange.team_map import TileUpdate
from usar_swarm.base import schema as sc
from usar_swarm.base.codec import message

MAX_TILE_BYTES = 2**20  # one compressed tile
_ENTRY_OVERHEAD = 16  # bytes per tile entry besides its data: index, version, source


@message("map_delta")
class MapDelta:
    """Tiles from ``sender``; entry k is tile ``tiles[k]`` of ``sources[source_index[k]]``.

    A relaying sender carries other sources' tiles under their own source and version.
    """

    sender: str
    stamp: float
    grid_id: str
    sources: list
    source_index: np.ndarray
    tiles: np.ndarray
    versions: np.ndarray
    data: list

    def validate(self) -> None:
        """The columns line up, sources are names, versions are positive; the receiver checks
        the tile indices against its grid and the versions against its clock."""
        sc.text("sender", self.sender)
        sc.stamp("stamp", self.stamp)
        sc.text("grid_id", self.grid_id, max_len=256)
        sources = sc.names("sources", self.sources)
        if not isinstance(self.data, list):
            raise sc.fail("value", "data: not a list")
        k = len(self.data)
        if k and not sources:
            raise sc.fail("shape", "tiles without sources")
        hi = max(len(sources) - 1, 0)
        sc.array("source_index", self.source_index, kind="iu", shape=(k,), lo=0, hi=hi)
        sc.array("tiles", self.tiles, kind="iu", shape=(k,), lo=0, hi=2**31 - 1)
        sc.array("versions", self.versions, kind="iu", shape=(k,), lo=1, hi=sc.MAX_SEQ)
        for d in self.data:
            sc.blob("data[]", d, max_bytes=MAX_TILE_BYTES)

    @classmethod
    def from_updates(
        cls, *, sender: str, stamp: float, grid_id: str, updates: Sequence[TileUpdate]
    ) -> MapDelta:
        sources = sorted({u.source for u in updates})
        index = {s: k for k, s in enumerate(sources)}
        return cls(
            sender=sender,
            stamp=stamp,
            grid_id=grid_id,
            sources=sources,
            source_index=np.array([index[u.source] for u in updates], dtype=np.uint16),
            tiles=np.array([u.tile for u in updates], dtype=np.int32),
            versions=np.array([u.version for u in updates], dtype=np.int64),
            data=[u.data for u in updates],
        )

    def updates(self) -> list[TileUpdate]:
        """The tile updates; raises ValueError when the columns do not line up."""
        k = len(self.data)
        if not (len(self.source_index) == len(self.tiles) == len(self.versions) == k):
            raise ValueError("map delta columns differ in length")
        if k and int(np.max(self.source_index)) >= len(self.sources):
            raise ValueError("map delta source index out of range")
        return [
            TileUpdate(str(self.sources[int(s)]), int(t), int(v), bytes(d))
            for s, t, v, d in zip(
                self.source_index, self.tiles, self.versions, self.data, strict=True
            )
        ]

    @property
    def payload_bytes(self) -> int:
        """Approximate size on the wire (the codec adds a few dozen bytes of framing)."""
        return sum(len(d) + _ENTRY_OVERHEAD for d in self.data) + 64


def entry_bytes(update: TileUpdate) -> int:
    """What one tile adds to a delta, for budgeting."""
    return len(update.data) + _ENTRY_OVERHEAD


@message("peer_beacon")
class PeerBeacon:
    """Pose (x, y, yaw, world frame), current and previous goal (x, y) and held versions.

    ``have`` is the zlib-compressed int64 array (len(have_sources), n_tiles) of the latest
    version held per source and tile; peers use it to send only what is missing.
    """

    robot: str
    stamp: float
    pose: list
    goal: list | None
    prev_goal: list | None
    grid_id: str
    have_sources: list
    have: bytes

    def validate(self) -> None:
        sc.text("robot", self.robot)
        sc.stamp("stamp", self.stamp)
        sc.numbers("pose", self.pose, length=3)
        if self.goal is not None:
            sc.numbers("goal", self.goal, length=2)
        if self.prev_goal is not None:
            sc.numbers("prev_goal", self.prev_goal, length=2)
        sc.text("grid_id", self.grid_id, max_len=256)
        sc.names("have_sources", self.have_sources)
        sc.blob("have", self.have)


def pack_versions(versions: dict[str, np.ndarray]) -> tuple[list[str], bytes]:
    sources = sorted(versions)
    if not sources:
        return [], zlib.compress(b"")
    table = np.stack([np.asarray(versions[s], dtype=np.int64) for s in sources])
    return sources, zlib.compress(table.tobytes(), 6)


def unpack_versions(sources: Sequence[str], blob: bytes, *, n_tiles: int) -> dict[str, np.ndarray]:
    """Inverse of :func:`pack_versions`; raises ValueError on a bad blob."""
    try:
        raw = zlib.decompress(blob)
    except zlib.error as exc:
        raise ValueError(f"version summary is not zlib: {exc}") from exc
    if len(raw) != 8 * n_tiles * len(sources):
        raise ValueError("version summary has the wrong size")
    table = np.frombuffer(raw, dtype=np.int64).reshape(len(sources), n_tiles)
    return {str(s): table[k].copy() for k, s in enumerate(sources)}
