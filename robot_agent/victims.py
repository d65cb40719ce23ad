"""The victims a robot knows: its own thermal detections and its teammates' reports.

Pure code over plain numbers (no Zenoh, no radio):

- :meth:`VictimBook.add_detection` takes one detection in the map frame. Detections near one
  another are one candidate until ``confirm_hits`` of them agree (a spurious detection rarely
  comes twice at one spot); then the candidate is a *report* ``<robot>#<n>`` of this robot,
  whose position is the mean of the detections it took, its version raised at each.
- :meth:`VictimBook.merge` takes reports from teammates. Reports are kept by id with the
  highest version, so merging is idempotent and order-independent: a report received twice,
  or relayed back, changes nothing.
- :func:`~usar_swarm.base.victims.dedupe` turns the reports into victims (the world scores
  the agents' lists with the same function).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from usar_swarm.base.messages import KnownVictims
from usar_swarm.base.victims import KnownVictim, Report, dedupe, reports_of

__all__ = ["VictimBook", "KnownVictim", "Report", "dedupe", "reports_of"]

MAX_CANDIDATES = 256  # unconfirmed spots kept; the oldest go first


@dataclass
class _Candidate:
    x: float
    y: float
    hits: int


@dataclass
class VictimBook:
    """One robot's victims: own candidates and reports, and the reports it received."""

    robot: str
    merge_radius_m: float = 1.5
    confirm_hits: int = 2
    reports: dict[str, Report] = field(default_factory=dict)
    candidates: list[_Candidate] = field(default_factory=list)
    revision: int = 0  # raised whenever ``reports`` changes
    detections: int = 0
    rejected: int = 0  # received reports that could not be taken

    # ------------------------------------------------------------------ own detections

    def add_detection(self, x: float, y: float, now: float) -> None:
        """One detection at (x, y) in the map frame at sim time ``now``."""
        self.detections += 1
        own = self._nearest([r for r in self.reports.values() if self._mine(r.id)], x, y)
        if own is not None:  # refines one of this robot's reports
            n = own.hits
            self._store(
                Report(
                    own.id,
                    (own.x * n + x) / (n + 1),
                    (own.y * n + y) / (n + 1),
                    own.first_seen,
                    own.version + 1,
                    n + 1,
                )
            )
            return
        if self._nearest(list(self.reports.values()), x, y) is not None:
            return  # a teammate's victim, already known
        cand = self._nearest(self.candidates, x, y)
        if cand is None:
            cand = _Candidate(x, y, 0)
            self.candidates.append(cand)
            del self.candidates[:-MAX_CANDIDATES]
        n = cand.hits
        cand.x, cand.y, cand.hits = (cand.x * n + x) / (n + 1), (cand.y * n + y) / (n + 1), n + 1
        if cand.hits >= self.confirm_hits:
            self.candidates.remove(cand)
            n_own = sum(self._mine(i) for i in self.reports)
            self._store(Report(f"{self.robot}#{n_own + 1}", cand.x, cand.y, now, 1, cand.hits))

    def _mine(self, report_id: str) -> bool:
        return report_id.rsplit("#", 1)[0] == self.robot

    def _nearest(self, items: Sequence, x: float, y: float):  # type: ignore[no-untyped-def]
        best, best_d = None, self.merge_radius_m
        for it in items:
            d = math.hypot(it.x - x, it.y - y)
            if d <= best_d:
                best, best_d = it, d
        return best

    def _store(self, report: Report) -> None:
        self.reports[report.id] = report
        self.revision += 1

    # ------------------------------------------------------------------ teammates

    def merge(self, reports: Iterable[Report]) -> int:
        """Take teammates' reports (the newer version of each id wins); how many changed."""
        changed = 0
        for r in reports:
            if self._mine(r.id):
                continue  # our own, relayed back: ours is never older
            have = self.reports.get(r.id)
            if have is None or r.version > have.version:
                self._store(r)
                changed += 1
        return changed

    # ------------------------------------------------------------------ views

    def victims(self) -> list[KnownVictim]:
        return dedupe(self.reports.values(), radius_m=self.merge_radius_m)

    def message(self, *, stamp: float, episode: int, own_only: bool = False) -> KnownVictims:
        """The reports as a message (all of them, or this robot's own)."""
        reps = sorted(
            (r for r in self.reports.values() if not own_only or self._mine(r.id)),
            key=lambda r: r.id,
        )
        return KnownVictims(
            robot=self.robot,
            stamp=stamp,
            ids=[r.id for r in reps],
            xy=np.array([(r.x, r.y) for r in reps], dtype=np.float64).reshape(-1, 2),
            first_seen=np.array([r.first_seen for r in reps], dtype=np.float64),
            versions=np.array([r.version for r in reps], dtype=np.int64),
            hits=np.array([r.hits for r in reps], dtype=np.int64),
            episode=episode,
        )
