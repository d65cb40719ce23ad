"""One robot's side of the map exchange: publish own tiles, send peers what they miss.

The robot's own evidence becomes source ``robot``: :meth:`MapExchange.publish_local`
quantizes its local log-odds grid, and every tile that changed gets the next version of the
robot's version counter. The team map fuses the *published* tiles of every source, the
robot's own included, so two robots holding the same tiles have bit-identical team maps.

What a peer holds is tracked per (peer, source, tile) as a version: raised when the peer's
delta shows it holds a tile, when our delta to it was delivered (:meth:`mark_sent`), and set
from its beacon's summary (authoritative, so a lost delta is sent again). A delta carries the
tiles whose held version is newer than the peer's, own tiles first; with ``relay`` it also
carries other sources' tiles, under their own source and version, which keeps the merge
idempotent over any number of hops.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from robot_agent.exchange.payloads import (
    MapDelta,
    PeerBeacon,
    entry_bytes,
    pack_versions,
    unpack_versions,
)
from robot_agent.exchange.team_map import TeamMap, TileUpdate
from robot_agent.exchange.tiles import GridSpec, encode_tile


@dataclass
class PeerInfo:
    """The latest beacon of a peer: where it is and where it is going."""

    stamp: float
    pose: tuple[float, float, float]
    goal: tuple[float, float] | None
    prev_goal: tuple[float, float] | None


class MapExchange:
    """Own tiles, the team map and the per-peer sync state of one robot."""

    def __init__(
        self,
        *,
        robot: str,
        grid: GridSpec,
        relay: bool = False,
        fusion: str = "sum",
    ) -> None:
        self.robot = robot
        self.grid = grid
        self.relay = relay
        self.team = TeamMap(grid, fusion=fusion)
        self.peers: dict[str, PeerInfo] = {}
        self.rejected: Counter[str] = Counter()
        self._clock = 0
        self._own_q = np.zeros(grid.padded_shape, dtype=np.int8)
        self._peer_has: dict[str, dict[str, np.ndarray]] = {}

    # ----------------------------------------------------------------------- own evidence

    def publish_local(self, logodds: np.ndarray) -> list[int]:
        """Version the tiles of the local map that changed; returns their indices."""
        # Quantize and find tiles whose quantized values changed
        q = self.grid.quantize(logodds)
        new_tiles = self.grid.as_tiles(q)
        old_tiles = self.grid.as_tiles(self._own_q)
        changed = np.flatnonzero(np.any(new_tiles != old_tiles, axis=(1, 2)))
        if not len(changed):
            return []
        # One new version for all of them, applied through the same path as peers' tiles
        self._clock += 1
        level = self.grid.zlib_level
        updates = [
            TileUpdate(self.robot, int(t), self._clock, encode_tile(new_tiles[t], level=level))
            for t in changed
        ]
        self.team.apply(updates)
        self._own_q = q
        return [int(t) for t in changed]

    @property
    def own_version(self) -> int:
        """The robot's own version counter: it moves whenever its own tiles change."""
        return self._clock

    # ----------------------------------------------------------------------- sending

    def _has(self, peer: str, source: str) -> np.ndarray:
        per_peer = self._peer_has.setdefault(peer, {})
        if source not in per_peer:
            per_peer[source] = np.zeros(self.grid.n_tiles, dtype=np.int64)
        return per_peer[source]

    def pending(self, peer: str) -> list[TileUpdate]:
        """Tiles the peer is not known to hold, own source first, then relayed ones."""
        sources = [self.robot] if self.robot in self.team.sources else []
        if self.relay:
            sources += [s for s in self.team.sources if s not in (self.robot, peer)]
        out: list[TileUpdate] = []
        for source in sources:
            newer = np.flatnonzero(self.team.versions(source) > self._has(peer, source))
            for tile in newer:
                update = self.team.update(source, int(tile))
                assert update is not None
                out.append(update)
        return out

    def make_delta(
        self, peer: str, *, stamp: float, max_bytes: int | None = None
    ) -> MapDelta | None:
        """The next delta for ``peer`` (at most ``max_bytes``), or None when it has it all.

        Nothing is marked as sent: call :meth:`mark_sent` once the radio delivered it.
        """
        chosen: list[TileUpdate] = []
        size = 64
        for update in self.pending(peer):
            if max_bytes is not None and size + entry_bytes(update) > max_bytes:
                break
            chosen.append(update)
            size += entry_bytes(update)
        if not chosen:
            return None
        return MapDelta.from_updates(
            sender=self.robot, stamp=stamp, grid_id=self.grid.grid_id, updates=chosen
        )

    def mark_sent(self, peer: str, delta: MapDelta) -> None:
        """The radio delivered ``delta`` to ``peer``: it now holds those tiles."""
        self._note_held(peer, delta.updates())

    def _note_held(self, peer: str, updates: list[TileUpdate]) -> None:
        for u in updates:
            has = self._has(peer, u.source)
            has[u.tile] = max(has[u.tile], u.version)

    # ----------------------------------------------------------------------- receiving

    def receive_delta(self, delta: MapDelta, *, max_version: int | None = None) -> int:
        """Merge a peer's delta; returns the tiles that replaced held ones. A delta with a tile
        outside the grid, or (given ``max_version``) a version beyond what any source can
        have reached yet, is rejected whole (``range``): a version from the future would never
        be replaced."""
        if delta.grid_id != self.grid.grid_id:
            self.rejected["grid"] += 1
            return 0
        tiles, versions = np.asarray(delta.tiles), np.asarray(delta.versions)
        if (tiles.size and (tiles.min() < 0 or tiles.max() >= self.grid.n_tiles)) or (
            max_version is not None and versions.size and versions.max() > max_version
        ):
            self.rejected["range"] += 1
            return 0
        try:
            updates = delta.updates()
        except ValueError:
            self.rejected["malformed"] += 1
            return 0
        # Own tiles come back only through relays; ours are always at least as new
        updates = [u for u in updates if u.source != self.robot]
        self._note_held(delta.sender, updates)
        return self.team.apply(updates)

    def beacon(
        self,
        *,
        stamp: float,
        pose: tuple[float, float, float],
        goal: tuple[float, float] | None = None,
        prev_goal: tuple[float, float] | None = None,
    ) -> PeerBeacon:
        """Pose, goals and the summary of held tiles, for the peers."""
        sources, blob = pack_versions({s: self.team.versions(s) for s in self.team.sources})
        return PeerBeacon(
            robot=self.robot,
            stamp=stamp,
            pose=[float(v) for v in pose],
            goal=None if goal is None else [float(v) for v in goal],
            prev_goal=None if prev_goal is None else [float(v) for v in prev_goal],
            grid_id=self.grid.grid_id,
            have_sources=sources,
            have=blob,
        )

    def receive_beacon(self, beacon: PeerBeacon) -> PeerInfo | None:
        """Store a peer's pose and goals; take its summary as what it holds."""
        if beacon.robot == self.robot:
            return None
        try:
            if beacon.grid_id != self.grid.grid_id:
                raise ValueError("grid")
            held = unpack_versions(beacon.have_sources, beacon.have, n_tiles=self.grid.n_tiles)
            info = PeerInfo(
                stamp=float(beacon.stamp),
                pose=_floats(beacon.pose, 3),
                goal=None if beacon.goal is None else _floats(beacon.goal, 2),
                prev_goal=None if beacon.prev_goal is None else _floats(beacon.prev_goal, 2),
            )
        except (ValueError, TypeError) as exc:
            self.rejected["grid" if str(exc) == "grid" else "malformed"] += 1
            return None
        # The summary replaces what we assumed: tiles it lacks are sent again
        self._peer_has[beacon.robot] = held
        self.peers[beacon.robot] = info
        return info


def _floats(values: list, n: int) -> tuple:
    if len(values) != n:
        raise ValueError(f"expected {n} numbers, got {len(values)}")
    return tuple(float(v) for v in values)
