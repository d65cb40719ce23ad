"""One robot's alignment of its teammates' frames: when to register, what it accepted, and the
team map, poses and goals re-expressed in its own frame.

A robot that shares no frame with its team holds each teammate's map in the teammate's frame
(the exchange's per-source tiles, all on the same lattice). :class:`FrameAligner` registers its
own map against a teammate's when the teammate's map has grown enough since the last try (or,
once aligned, now and then to refine), folds accepted transforms into its
:class:`~robot_agent.frames.graph.FrameGraph`, and takes in the transforms its teammates
accepted between *other* frames, so that A–B and B–C give A–C. Until a path to a teammate's
frame exists, nothing of that teammate is merged. Pure code: maps in, transforms out.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field

import cv2
import numpy as np

from robot_agent.exchange.tiles import Q_MAX
from robot_agent.frames.graph import FrameGraph
from robot_agent.frames.registration import Match, RegistrationConfig, Submap, register
from usar_swarm.base import se2


@dataclass(frozen=True)
class AlignConfig:
    every_s: float = 4.0  # least sim time between two tries against one teammate
    refine_every_s: float = 20.0  # once aligned
    min_known_m2: float = 20.0  # both maps know at least this much
    growth: float = 1.25  # a teammate's map must have grown by this factor for a retry
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)


@dataclass(frozen=True)
class Attempt:
    stamp: float
    peer: str
    match: Match
    outcome: str  # the graph's verdict ("new", "refined", ...) or "refused"


class FrameAligner:
    def __init__(self, robot: str, config: AlignConfig | None = None) -> None:
        self.robot = robot
        self.cfg = config or AlignConfig()
        self.graph = FrameGraph()
        self.counts: Counter[str] = Counter()
        self.attempts: list[Attempt] = []
        self._tried: dict[str, tuple[float, int, int]] = {}  # peer → (stamp, its, own known)
        self.revision = 0  # grows whenever a transform this robot uses changes
        self.cpu_s = 0.0  # spent registering
        self._own_pairs: set[frozenset[str]] = set()  # edges this robot estimated itself

    # ------------------------------------------------------------------ registration

    def due(
        self, now: float, peer: str, known_cells: int, resolution: float, own_cells: int = 0
    ) -> bool:
        """Whether to register against ``peer``'s map (``known_cells`` known) now: the first
        time both know enough, again once either map has grown, now and then once aligned."""
        if min(known_cells, own_cells or known_cells) * resolution**2 < self.cfg.min_known_m2:
            return False
        last = self._tried.get(peer)
        if last is None:
            return True
        stamp, cells, own0 = last
        if self.transform(peer) is not None:
            return now - stamp >= self.cfg.refine_every_s
        grown = known_cells >= self.cfg.growth * cells or own_cells >= self.cfg.growth * own0
        return now - stamp >= self.cfg.every_s and grown

    def try_align(self, now: float, own: Submap, peer: str, theirs: Submap) -> Attempt:
        """Register ``theirs`` (in ``peer``'s frame) against ``own``; accepted → the graph."""
        known = (int(np.count_nonzero(theirs.state >= 0)), int(np.count_nonzero(own.state >= 0)))
        self._tried[peer] = (now, *known)
        cpu0 = time.process_time()
        match = register(own, theirs, self.cfg.registration)
        self.cpu_s += time.process_time() - cpu0
        self.counts["attempts"] += 1
        if match.accepted:
            outcome = self.add(self.robot, peer, match.transform, match.confidence, now)
        else:
            outcome = "refused"
            self.counts[f"refused_{match.reason.replace(' ', '_')}"] += 1
        attempt = Attempt(now, peer, match, outcome)
        self.attempts.append(attempt)
        return attempt

    def add(self, a: str, b: str, t_a_b: np.ndarray, confidence: float, now: float) -> str:
        """This robot's own estimate: combined with what it estimated before."""
        self._own_pairs.add(frozenset((a, b)))
        before = {p: self.transform(p) for p in self.graph.frames if p != self.robot}
        outcome = self.graph.add(a, b, t_a_b, confidence=confidence, stamp=now)
        self.counts[outcome] += 1
        self._note_change(before)
        return outcome

    def _note_change(self, before: dict[str, np.ndarray | None]) -> None:
        after = {p: self.transform(p) for p in self.graph.frames if p != self.robot}
        if any(
            p not in before or before[p] is None or not np.allclose(before[p], t)  # type: ignore[arg-type]
            for p, t in after.items()
        ):
            self.revision += 1

    def take_reported(
        self, reporter: str, edges: list[tuple[str, str, np.ndarray, float]], now: float
    ) -> None:
        """A teammate's accepted transforms, held as it reports them (its current estimates,
        not evidence to add up): between other frames they chain, and the teammate's estimate
        of this robot's own frame makes a rendezvous symmetric. An edge this robot estimated
        itself is never overwritten by hearsay."""
        for a, b, t, confidence in edges:
            if a == b or not 0.0 < confidence <= 1.0:
                continue
            if frozenset((a, b)) in self._own_pairs:
                continue
            before = {p: self.transform(p) for p in self.graph.frames if p != self.robot}
            outcome = self.graph.put(a, b, t, confidence=confidence, stamp=now)
            self.counts[f"reported_{outcome}"] += 1
            self._note_change(before)

    # ------------------------------------------------------------------ views

    def transform(self, peer: str) -> np.ndarray | None:
        """``T_own_peer``, or None while the peer's frame is not linked to this robot's."""
        return self.graph.transform(self.robot, peer)

    def aligned(self) -> set[str]:
        return self.graph.aligned(self.robot)

    def own_edges(self) -> list[tuple[str, str, np.ndarray, float, float]]:
        """(a, b, T_a_b, confidence, first accepted) of every edge in the graph."""
        return [(a, b, e.transform, e.confidence, e.first_stamp) for a, b, e in self.graph.edges()]


def pose_in(t_own_peer: np.ndarray, pose: tuple[float, float, float]) -> tuple[float, float, float]:
    """A teammate's (x, y, yaw) in this robot's frame."""
    x, y = se2.apply(t_own_peer, np.array([pose[:2]]))[0]
    return float(x), float(y), se2.wrap(pose[2] + math.atan2(t_own_peer[1, 0], t_own_peer[0, 0]))


def point_in(t_own_peer: np.ndarray, xy: tuple[float, float] | None) -> tuple[float, float] | None:
    if xy is None:
        return None
    x, y = se2.apply(t_own_peer, np.array([xy]))[0]
    return float(x), float(y)


def fuse_aligned(
    own_q: np.ndarray,
    others: list[tuple[np.ndarray, np.ndarray]],
    *,
    origin: tuple[float, float],
    resolution: float,
) -> np.ndarray:
    """Sum of log-odds steps on the own lattice: own map plus each teammate's ``(q, T_own_peer)``
    resampled (nearest cell) through its transform; all maps share one lattice geometry."""
    total = own_q.astype(np.int32)
    m = Submap(np.zeros((1, 1), np.int8), origin, resolution).pixel_to_metric()
    rows, cols = own_q.shape
    for q, t in others:
        warp = np.linalg.inv(m) @ se2.inverse(t) @ m  # own pixel → peer pixel
        moved = cv2.warpAffine(
            q.astype(np.int16),
            warp[:2],
            (cols, rows),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        total = total + np.asarray(moved, dtype=np.int32)
    return np.clip(total, -Q_MAX, Q_MAX)
