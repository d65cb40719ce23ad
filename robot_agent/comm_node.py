"""MADE-Net's exchange (its β: local map, position, current and previous goal) over the radio.

At ``comm.exchange_rate_hz`` of sim time a robot versions the tiles of its local map that
changed (:class:`~robot_agent.exchange.MapExchange`), sends its beacon (pose, goals and what
it holds) to every teammate — the radio drops, and counts by cause, what cannot get through —
and sends each peer the link table holds up a map delta of the tiles it is not known to hold,
sized to what the link can carry in one exchange period. Whatever arrives is merged into the
team map, which is idempotent and order-independent, so two robots that stay connected
converge to the same team map (:meth:`ExchangeNode.team_hash`).

:class:`CommNode` is what the agent builds: radio, exchange and the ``comm_stats`` message.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zenoh

from robot_agent.exchange import GridSpec, MapDelta, MapExchange, PeerBeacon
from robot_agent.frames.aligner import FrameAligner, fuse_aligned
from robot_agent.frames.registration import Submap
from robot_agent.radio_node import HEADER_BYTES, RadioNode, radio_log_path
from robot_agent.victims import VictimBook, reports_of
from usar_swarm.base import keys, se2
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.config import Config
from usar_swarm.base.config.mapping import map_extent_m
from usar_swarm.base.messages import CommStats, FrameReport, KnownVictims
from usar_swarm.base.rates import SimRate
from usar_swarm.base.transport import reliable

Goal = tuple[float, float] | None
BEACON_RESERVE_BYTES = 4096  # left in each period's budget for the beacons
BUDGET_SHARE = 0.9  # of what a link carries per exchange period, for map deltas


class LatticeGrid(Protocol):
    """What the exchange needs of a local occupancy grid (``OccupancyGrid`` has it)."""

    @property
    def log_odds(self) -> np.ndarray: ...

    @property
    def origin(self) -> tuple[float, float]: ...

    @property
    def resolution(self) -> float: ...


def grid_on_lattice(spec: GridSpec, grid: LatticeGrid | np.ndarray | None) -> np.ndarray | None:
    """The local log-odds placed on the team's shared lattice (``spec``).

    A grid that already is the shared lattice passes as is; any other grid on the same lattice
    (a growing grid, say) is cut or padded into place by its origin.
    """
    if grid is None:
        return None
    if isinstance(grid, np.ndarray):
        return grid
    values = grid.log_odds
    if abs(grid.resolution - spec.resolution_m) > 1e-9:
        raise ValueError(
            f"local grid resolution {grid.resolution} differs from the team "
            f"grid's {spec.resolution_m}"
        )
    dc = round((grid.origin[0] - spec.origin_xy[0]) / spec.resolution_m)
    dr = round((grid.origin[1] - spec.origin_xy[1]) / spec.resolution_m)
    if (dr, dc) == (0, 0) and values.shape == spec.shape:
        return values
    out = np.zeros(spec.shape, dtype=np.float32)
    rows, cols = values.shape
    r0, c0 = max(dr, 0), max(dc, 0)
    r1, c1 = min(dr + rows, spec.shape[0]), min(dc + cols, spec.shape[1])
    if r1 > r0 and c1 > c0:
        out[r0:r1, c0:c1] = values[r0 - dr : r1 - dr, c0 - dc : c1 - dc]
    return out


class ExchangeNode:
    """One robot's β exchange: beacons and map deltas out, merged team map in."""

    def __init__(
        self,
        *,
        radio: RadioNode,
        robot: str,
        team: Sequence[str],
        grid: GridSpec,
        local_map: Callable[[], np.ndarray | None],
        pose: Callable[[], tuple[float, float, float]],
        goals: Callable[[], tuple[Goal, Goal]] | None = None,
        rate_hz: float = 1.0,
        relay: bool = False,
        capacity_bytes_per_s: float = 125_000.0,
        fusion: str = "sum",
        victims: VictimBook | None = None,
        episode: int = 0,
        aligner: FrameAligner | None = None,
    ) -> None:
        self.radio = radio
        self.victims = victims  # known victims go to every peer in reach, each period
        self.episode = episode
        self.aligner = aligner  # None: the team shares one frame
        self._aligned_view: tuple[tuple[int, ...], np.ndarray] | None = None
        self.robot = robot
        self.team = [n for n in team if n != robot]
        self.grid = grid
        self.local_map = local_map
        self.pose = pose
        self.goals = goals
        self.exchange = MapExchange(robot=robot, grid=grid, relay=relay, fusion=fusion)
        self.rate = SimRate(rate_hz)
        per_period = min(capacity_bytes_per_s / rate_hz, capacity_bytes_per_s)
        self.delta_budget = max(
            1024, int(BUDGET_SHARE * per_period) - BEACON_RESERVE_BYTES - HEADER_BYTES
        )
        self.drops = DropCounter(label=f"{robot} exchange")
        self.rate_hz = rate_hz
        self.counts: Counter[str] = Counter()
        self.last_delta_bytes = 0
        self.max_delta_bytes = 0
        self._full_delta: tuple[int, int] | None = None  # (own version, its size)

    # ------------------------------------------------------------------ per tick

    def step(self, now: float) -> None:
        """Merge what the radio delivered; at the exchange rate, send beacon and deltas."""
        self.merge_arrivals(now)
        # Nothing goes out before the first link table, nor between exchange periods
        if self.radio.table is None or not self.rate.due(now):
            return
        # Version own tiles that changed
        local = self.local_map()
        if local is not None:
            self.counts["tiles_published"] += len(self.exchange.publish_local(local))
        # Beacon to every teammate: the radio drops (and counts) what cannot get through
        goal, prev_goal = self.goals() if self.goals is not None else (None, None)
        beacon = encode(
            self.exchange.beacon(stamp=now, pose=self.pose(), goal=goal, prev_goal=prev_goal)
        )
        for peer in self.team:
            self.counts["beacons_sent"] += self.radio.send(peer, "beacon", beacon, now=now)
        # Without a shared frame: register against a teammate's map, tell neighbours the result
        if self.aligner is not None:
            self.align(now)
        # Map deltas to the peers the link table holds up
        for peer in self.radio.neighbours():
            delta = self.exchange.make_delta(peer, stamp=now, max_bytes=self.delta_budget)
            if delta is None:
                continue
            body = encode(delta)
            self.last_delta_bytes = len(body)
            self.max_delta_bytes = max(self.max_delta_bytes, len(body))
            if self.radio.send(peer, "map", body, now=now):
                self.exchange.mark_sent(peer, delta)
                self.counts["deltas_sent"] += 1
                self.counts["tiles_sent"] += len(delta.data)
        self._send_victims(now)

    def _send_victims(self, now: float) -> None:
        """The victim reports to the peers in reach: this robot's own, or with ``relay`` all
        it holds. Merging is idempotent, so they go every period (a lost packet heals)."""
        book = self.victims
        if book is None or not book.reports:
            return
        msg = book.message(stamp=now, episode=self.episode, own_only=not self.exchange.relay)
        if not msg.ids:
            return
        body = encode(msg)
        for peer in self.radio.neighbours():
            self.counts["victims_sent"] += self.radio.send(peer, "victims", body, now=now)

    def merge_arrivals(self, now: float) -> None:
        """Merge the beacons and deltas the radio delivered by ``now``."""
        for rx in self.radio.poll(now):
            try:
                self._receive(rx.src, rx.kind, rx.body, now=now)
            except Exception as exc:  # a bug or a bad payload the checks let through
                self.drops.add_error(rx.kind, exc)

    def max_version(self, now: float) -> int:
        """The highest tile version any robot can have given by ``now``: a source versions
        its tiles at most once per exchange period, from the period at sim time 0."""
        return int(math.floor(now * self.rate_hz + 1e-6)) + 2

    def _receive(self, src: str, kind: str, body: bytes, *, now: float) -> None:
        key = f"{src}/{kind}"  # the packet's sender and kind (the radio checked its key)
        if kind == "beacon":
            beacon = decode(body, PeerBeacon, self.drops, key=key)
            if beacon is not None and beacon.robot == src:
                self.counts["beacons_received"] += self.exchange.receive_beacon(beacon) is not None
        elif kind == "map":
            delta = decode(body, MapDelta, self.drops, key=key)
            if delta is not None and delta.sender == src:
                self.counts["deltas_received"] += 1
                self.counts["tiles_merged"] += self.exchange.receive_delta(
                    delta, max_version=self.max_version(now)
                )
        elif kind == "victims" and self.victims is not None:
            known = decode(body, KnownVictims, self.drops, key=key)
            if known is not None and known.robot == src:
                self.counts["victims_received"] += 1
                self.counts["victim_reports_merged"] += self.victims.merge(reports_of(known))
        elif kind == "frames" and self.aligner is not None:
            report = decode(body, FrameReport, self.drops, key=key)
            if report is not None and report.robot == src:
                self.counts["frame_reports_received"] += 1
                self.aligner.take_reported(src, report_edges(report), now)
        else:
            self.drops.add("unknown_kind", key=key)

    # ------------------------------------------------------------------ frames

    def align(self, now: float) -> None:
        """One registration against the teammate most due, then the accepted transforms to
        the neighbours (they chain them)."""
        assert self.aligner is not None
        team, res = self.exchange.team, self.grid.resolution_m
        own = self._submap(team.tristate(team.source_q(self.robot)))
        own_cells = int(np.count_nonzero(own.state >= 0))
        for peer in team.sources:
            if peer == self.robot:
                continue
            theirs = self._submap(team.tristate(team.source_q(peer)))
            cells = int(np.count_nonzero(theirs.state >= 0))
            if self.aligner.due(now, peer, cells, res, own_cells):
                self.aligner.try_align(now, own, peer, theirs)
                break  # one registration per exchange period
        report = self.frame_report(now)
        if report.a:
            body = encode(report)
            for peer in self.radio.neighbours():
                self.counts["frame_reports_sent"] += self.radio.send(peer, "frames", body, now=now)

    def _submap(self, state: np.ndarray) -> Submap:
        return Submap(state, self.grid.origin_xy, self.grid.resolution_m)

    def frame_report(self, now: float) -> FrameReport:
        edges = self.aligner.own_edges() if self.aligner is not None else []
        return FrameReport(
            robot=self.robot,
            stamp=now,
            a=[e[0] for e in edges],
            b=[e[1] for e in edges],
            xyyaw=np.array([se2.xyyaw(e[2]) for e in edges], dtype=np.float64).reshape(-1, 3),
            confidence=np.array([e[3] for e in edges], dtype=np.float64),
            accepted_at=np.array([e[4] for e in edges], dtype=np.float64),
        )

    # ------------------------------------------------------------------ views

    def team_map(self) -> np.ndarray:
        """(rows, cols) int8 tri-state team map: −1 unknown, 0 free, 1 occupied. Without a
        shared frame: own map and the aligned teammates' maps, in this robot's frame."""
        if self.aligner is None:
            return self.exchange.team.tristate()
        key = (self.aligner.revision, self.counts["tiles_merged"], self.counts["tiles_published"])
        if self._aligned_view is None or self._aligned_view[0] != key:
            team = self.exchange.team
            others = [
                (team.source_q(s), t)
                for s in team.sources
                if s != self.robot and (t := self.aligner.transform(s)) is not None
            ]
            q = fuse_aligned(
                team.source_q(self.robot),
                others,
                origin=self.grid.origin_xy,
                resolution=self.grid.resolution_m,
            )
            self._aligned_view = (key, team.tristate(q))
        return self._aligned_view[1]

    def team_hash(self) -> str:
        """sha256 of the tri-state team map: equal on robots holding the same evidence."""
        return self.exchange.team.digest()

    def full_delta_bytes(self) -> int:
        """Encoded size of a delta of all own tiles: what a peer meeting us first must get
        (encoded once per version of the own tiles)."""
        version = self.exchange.own_version
        if self._full_delta is None or self._full_delta[0] != version:
            self._full_delta = (version, self._encoded_full_delta())
        return self._full_delta[1]

    def _encoded_full_delta(self) -> int:
        team = self.exchange.team
        tiles = np.flatnonzero(team.versions(self.robot))
        updates = [u for t in tiles if (u := team.update(self.robot, int(t))) is not None]
        if not updates:
            return 0
        delta = MapDelta.from_updates(
            sender=self.robot, stamp=0.0, grid_id=self.grid.grid_id, updates=updates
        )
        return len(encode(delta)) + HEADER_BYTES

    def stats(self) -> dict[str, Any]:
        team = self.exchange.team
        tri = team.tristate()
        return {
            "team_hash": team.digest(),
            "sources": team.sources,
            "versions": {s: int(team.versions(s).sum()) for s in team.sources},
            "known_cells": int(np.count_nonzero(tri >= 0)),
            "peers": {
                n: [round(v, 3) for v in info.pose]
                for n, info in sorted(self.exchange.peers.items())
            },
            "full_delta_bytes": self.full_delta_bytes(),
            "last_delta_bytes": self.last_delta_bytes,
            "max_delta_bytes": self.max_delta_bytes,
            "delta_budget_bytes": self.delta_budget,
            "counts": dict(self.counts),
            "rejected": dict(self.exchange.rejected + team.rejected),
            "dropped_messages": self.drops.as_dict(),
            **({} if self.aligner is None else {"frames": self.frame_stats()}),
        }

    def frame_stats(self) -> dict[str, Any]:
        assert self.aligner is not None
        return {
            "aligned": sorted(self.aligner.aligned()),
            "counts": dict(self.aligner.counts),
            "registration_cpu_s": round(self.aligner.cpu_s, 3),
        }


def report_edges(report: FrameReport) -> list[tuple[str, str, np.ndarray, float]]:
    """The (a, b, T_a_b, confidence) edges of a frame report."""
    return [
        (str(a), str(b), se2.se2(*(float(v) for v in xyz)), float(c))
        for a, b, xyz, c in zip(report.a, report.b, report.xyyaw, report.confidence, strict=True)
    ]


def planar(pose: np.ndarray | Sequence[float]) -> tuple[float, float, float]:
    """(x, y, yaw) from a 4x4 pose matrix or an (x, y, yaw) triple."""
    m = np.asarray(pose, dtype=float)
    if m.shape == (4, 4):
        return float(m[0, 3]), float(m[1, 3]), float(math.atan2(m[1, 0], m[0, 0]))
    return float(m[0]), float(m[1]), float(m[2])


class CommNode:
    """Everything an agent needs for peer communication: radio, exchange, stats message."""

    def __init__(
        self,
        config: Config,
        *,
        session: zenoh.Session,
        world: str,
        name: str,
        local_map: Callable[[], LatticeGrid | np.ndarray | None],
        pose: Callable[[], np.ndarray | Sequence[float]],
        goals: Callable[[], tuple[Goal, Goal]] | None = None,
        run_dir: Path | None = None,
        episode: int = 0,
        victims: VictimBook | None = None,
    ) -> None:
        comm = config.comm
        self.name = name
        self.radio = RadioNode(
            session=session,
            world=world,
            name=name,
            comm=comm,
            log_path=radio_log_path(run_dir, name),
            episode=episode,
        )
        spec = GridSpec.for_world(
            map_extent_m(config), resolution_m=config.agent.mapping.resolution_m
        )
        self.exchange = ExchangeNode(
            radio=self.radio,
            robot=name,
            team=config.robots.robot_names(),
            grid=spec,
            local_map=lambda: grid_on_lattice(spec, local_map()),
            pose=lambda: planar(pose()),
            goals=goals,
            rate_hz=comm.exchange_rate_hz,
            relay=comm.relay,
            capacity_bytes_per_s=comm.capacity_bytes_per_s,
            victims=victims,
            episode=episode,
            aligner=FrameAligner(name) if config.robots.own_frames else None,
        )
        self.pub_frames = reliable(session, keys.robot(world, name, "frames"))
        self._frames_sent = 0  # the aligner's revision last reported (0: nothing accepted)
        # Stats half an exchange period after each exchange, when the deltas have landed
        self.stats_rate = SimRate(config.agent.status_rate_hz, start=0.5 / comm.exchange_rate_hz)
        self.pub_stats = reliable(session, keys.robot(world, name, "comm_stats"))
        self.now = 0.0

    def step(self, now: float) -> None:
        self.now = now
        self.exchange.step(now)
        if self.stats_rate.due(now):
            self.publish_stats(final=False)
            self.publish_frames()

    def publish_frames(self) -> None:
        """The accepted transforms, to the world (which scores them), when they changed."""
        aligner = self.exchange.aligner
        if aligner is None or aligner.revision == self._frames_sent or not aligner.own_edges():
            return
        self._frames_sent = aligner.revision
        self.pub_frames.put(encode(self.exchange.frame_report(self.now)))

    def publish_stats(self, *, final: bool) -> None:
        self.pub_stats.put(
            encode(
                CommStats(
                    robot=self.name,
                    stamp=self.now,
                    final=final,
                    radio=self.radio.stats(),
                    exchange=self.exchange.stats(),
                )
            )
        )

    def finish(self, now: float) -> None:
        """Last deliveries in, final counters out (before the agent's 'done' status)."""
        self.now = max(self.now, now)
        self.exchange.merge_arrivals(self.now)
        self.publish_frames()
        self.publish_stats(final=True)

    def close(self) -> None:
        self.pub_stats.undeclare()
        self.pub_frames.undeclare()
        self.radio.close()
