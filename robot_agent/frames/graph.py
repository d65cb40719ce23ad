"""A pose graph of robot frames: accepted transforms, refined, disputed and chained.

Nodes are robot frames, edges accepted ``T_a_b`` with a confidence in (0, 1]. The transform
between two frames is the chain along the path of highest confidence (the product of its edges'
confidences), so A–B and B–C give A–C. A new estimate is first compared with what the graph
already implies between its two frames:

- nothing yet: it becomes an edge (``"new"``);
- consistent (within ``consistent_m`` / ``consistent_deg``): a direct edge is refined by the
  confidence-weighted mean, confidences combining as independent evidence ``1 − (1−c)(1−c')``;
  with only a chain so far it becomes a direct edge (``"refined"`` / ``"new"``);
- inconsistent: refused (``"rejected"``), unless the graph's view rests on one direct edge that
  is less confident than the estimate, which then replaces it (``"replaced"``).

:meth:`FrameGraph.put` holds a teammate's *reported* estimate as it is (replacing the one it
reported before rather than adding the same evidence up again), unless the rest of the graph
contradicts it.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from usar_swarm.base import se2


@dataclass
class Edge:
    transform: np.ndarray  # T_a_b
    confidence: float
    stamp: float  # when last updated
    first_stamp: float  # when first accepted
    estimates: int = 1


class FrameGraph:
    def __init__(self, *, consistent_m: float = 0.3, consistent_deg: float = 3.0) -> None:
        self.consistent_m = consistent_m
        self.consistent_rad = math.radians(consistent_deg)
        self._edges: dict[tuple[str, str], Edge] = {}  # stored once, as (min, max) name order
        self.outcomes: Counter[str] = Counter()

    # ------------------------------------------------------------------ updates

    def add(self, a: str, b: str, t_a_b: np.ndarray, *, confidence: float, stamp: float) -> str:
        """Fold in one estimate of ``T_a_b``; returns what became of it (see module doc)."""
        if a == b:
            raise ValueError(f"an edge needs two frames, got {a!r} twice")
        if not 0.0 < confidence <= 1.0:
            raise ValueError(f"confidence must be in (0, 1], got {confidence}")
        outcome = self._add(a, b, np.asarray(t_a_b, dtype=float), confidence, stamp)
        self.outcomes[outcome] += 1
        return outcome

    def _add(self, a: str, b: str, t: np.ndarray, confidence: float, stamp: float) -> str:
        held = self.transform(a, b)
        direct = self._edge(a, b)
        # Nothing known between the two frames yet
        if held is None:
            self._put(a, b, Edge(t, confidence, stamp, stamp))
            return "new"
        # Consistent: refine the direct edge, or add one beside the chain
        dt, dr = se2.difference(held, t)
        if dt <= self.consistent_m and dr <= self.consistent_rad:
            if direct is None:
                self._put(a, b, Edge(t, confidence, stamp, stamp))
                return "new"
            mean = _weighted_mean(direct.transform, direct.confidence, t, confidence)
            joint = 1.0 - (1.0 - direct.confidence) * (1.0 - confidence)
            self._put(a, b, Edge(mean, joint, stamp, direct.first_stamp, direct.estimates + 1))
            return "refined"
        # Inconsistent: a weaker lone direct edge gives way, anything else stands
        path = self.path(a, b)
        if direct is not None and path == [a, b] and direct.confidence < confidence:
            self._put(a, b, Edge(t, confidence, stamp, stamp))
            return "replaced"
        return "rejected"

    def put(self, a: str, b: str, t_a_b: np.ndarray, *, confidence: float, stamp: float) -> str:
        """Hold ``T_a_b`` as the direct edge as it is, replacing one held (a teammate's
        current estimate, not new evidence to combine), unless it contradicts the chain the
        graph holds without that edge."""
        if a == b or not 0.0 < confidence <= 1.0:
            raise ValueError(f"bad edge {a!r} -> {b!r} (confidence {confidence})")
        key = (min(a, b), max(a, b))
        held = self._edges.pop(key, None)
        chain = self.transform(a, b)
        t = np.asarray(t_a_b, dtype=float)
        if chain is not None:
            dt, dr = se2.difference(chain, t)
            if dt > self.consistent_m or dr > self.consistent_rad:
                if held is not None:
                    self._edges[key] = held
                self.outcomes["rejected"] += 1
                return "rejected"
        first = stamp if held is None else held.first_stamp
        self._put(a, b, Edge(t, confidence, stamp, first))
        outcome = "new" if held is None else "replaced"
        self.outcomes[outcome] += 1
        return outcome

    def _put(self, a: str, b: str, edge: Edge) -> None:
        if a > b:
            a, b = b, a
            edge.transform = se2.inverse(edge.transform)
        self._edges[(a, b)] = edge

    def _edge(self, a: str, b: str) -> Edge | None:
        """The direct edge as ``T_a_b`` (a copy, oriented a → b)."""
        if a < b:
            e = self._edges.get((a, b))
            return (
                None
                if e is None
                else Edge(e.transform, e.confidence, e.stamp, e.first_stamp, e.estimates)
            )
        e = self._edges.get((b, a))
        if e is None:
            return None
        return Edge(se2.inverse(e.transform), e.confidence, e.stamp, e.first_stamp, e.estimates)

    # ------------------------------------------------------------------ queries

    @property
    def frames(self) -> set[str]:
        return {n for pair in self._edges for n in pair}

    def edges(self) -> list[tuple[str, str, Edge]]:
        return [(a, b, e) for (a, b), e in sorted(self._edges.items())]

    def path(self, a: str, b: str) -> list[str] | None:
        """The most confident chain of frames from ``a`` to ``b`` (Dijkstra on −log c)."""
        if a == b:
            return [a]
        neighbours: dict[str, list[tuple[str, float]]] = {}
        for (u, v), e in self._edges.items():
            cost = -math.log(e.confidence)
            neighbours.setdefault(u, []).append((v, cost))
            neighbours.setdefault(v, []).append((u, cost))
        best = {a: 0.0}
        prev: dict[str, str] = {}
        queue = [(0.0, a)]
        while queue:
            d, u = heapq.heappop(queue)
            if u == b:
                break
            if d > best.get(u, math.inf):
                continue
            for v, cost in neighbours.get(u, []):
                if d + cost < best.get(v, math.inf):
                    best[v] = d + cost
                    prev[v] = u
                    heapq.heappush(queue, (d + cost, v))
        if b not in best:
            return None
        out = [b]
        while out[-1] != a:
            out.append(prev[out[-1]])
        return out[::-1]

    def transform(self, a: str, b: str) -> np.ndarray | None:
        """``T_a_b`` along the most confident chain, or None if the frames are not linked."""
        path = self.path(a, b)
        if path is None:
            return None
        t = np.eye(3)
        for u, v in zip(path, path[1:], strict=False):
            edge = self._edge(u, v)
            assert edge is not None
            t = t @ edge.transform
        return t

    def confidence(self, a: str, b: str) -> float:
        """Product of the confidences along the chain (1 for a frame with itself, 0 unlinked)."""
        path = self.path(a, b)
        if path is None:
            return 0.0
        c = 1.0
        for u, v in zip(path, path[1:], strict=False):
            edge = self._edge(u, v)
            assert edge is not None
            c *= edge.confidence
        return c

    def aligned(self, root: str) -> set[str]:
        """The frames linked to ``root`` (``root`` excluded)."""
        return {f for f in self.frames if f != root and self.path(root, f) is not None}


def _weighted_mean(t1: np.ndarray, w1: float, t2: np.ndarray, w2: float) -> np.ndarray:
    x1, y1, r1 = se2.xyyaw(t1)
    x2, y2, r2 = se2.xyyaw(t2)
    s = w1 + w2
    yaw = math.atan2(w1 * math.sin(r1) + w2 * math.sin(r2), w1 * math.cos(r1) + w2 * math.cos(r2))
    return se2.se2((w1 * x1 + w2 * x2) / s, (w1 * y1 + w2 * y2) / s, yaw)
