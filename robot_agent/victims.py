"""The victims a robot knows: its own thermal detections and its teammates' reports.

Pure code over plain numbers (no Zenoh, no radio):

- :meth:`VictimBook.add_detection` takes one detection in the map frame. Detections near one
  another are one candidate until ``confirm_hits`` of them agree (a spurious detection rarely
  comes twice at one spot); then the candidate is a *report* ``<robot>#<n>`` of this robot,
  whose position is the mean of the detections it took, its version raised at each.
- :meth:`VictimBook.merge` takes reports from teammates. Reports are kept by id with the
  highest version, so merging is idempotent and order-independent: a report received twice,
  or relayed back, changes nothing.
- :func:`dedupe` turns a set of reports into victims: reports closer than the merge radius are
  one victim, whoever made them. It is a function of the set alone (sorted first), so two
  robots holding the same reports see the same victims.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from usar_swarm.base.messages import KnownVictims

MAX_CANDIDATES = 256  # unconfirmed spots kept; the oldest go first


@dataclass(frozen=True)
class Report:
    """One robot's report of a victim: id ``<finder>#<n>``, position (map frame), the sim time
    it was confirmed, its version and how many detections it rests on."""

    id: str
    x: float
    y: float
    first_seen: float
    version: int
    hits: int


@dataclass(frozen=True)
class KnownVictim:
    """A victim as the reports say: their hit-weighted mean position, the earliest report's
    time, and the ids of the reports that describe it."""

    x: float
    y: float
    first_seen: float
    reports: tuple[str, ...]


def dedupe(reports: Iterable[Report], *, radius_m: float) -> list[KnownVictim]:
    """Reports closer than ``radius_m`` to a victim's first report are that victim.

    Reports are taken in (first_seen, id) order; each joins the first victim whose first report
    lies within the radius, else starts a new one. The result depends on the set only."""
    groups: list[list[Report]] = []
    for r in sorted(reports, key=lambda r: (r.first_seen, r.id)):
        for g in groups:
            if math.hypot(r.x - g[0].x, r.y - g[0].y) <= radius_m:
                g.append(r)
                break
        else:
            groups.append([r])
    out = []
    for g in groups:
        w = np.array([r.hits for r in g], dtype=float)
        xy = np.array([(r.x, r.y) for r in g]) * w[:, None]
        x, y = xy.sum(axis=0) / w.sum()
        out.append(KnownVictim(float(x), float(y), g[0].first_seen, tuple(r.id for r in g)))
    return out


@dataclass
class _Candidate:
    x: float
    y: float
    hits: int


@dataclass
class VictimBook:
    """One robot's victims: own candidates and reports, and the reports it received."""

    robot: str
    merge_radius_m: float = 1.0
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


def reports_of(msg: KnownVictims) -> list[Report]:
    """The reports a (validated) message carries."""
    return [
        Report(str(i), float(xy[0]), float(xy[1]), float(t), int(v), int(h))
        for i, xy, t, v, h in zip(
            msg.ids, msg.xy, msg.first_seen, msg.versions, msg.hits, strict=True
        )
    ]
