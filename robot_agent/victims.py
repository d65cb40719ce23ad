"""The victims a robot knows: its own thermal detections and its teammates' reports.

Pure code over plain numbers (no Zenoh, no radio):

- :meth:`VictimBook.add_detection` takes one detection in the map frame with the std of its
  position (the camera's error at its range). A detection joins the candidate it lies within
  the gate of (``gate_sigmas`` standard deviations of the two positions' difference, plus
  ``gate_slack_m``), else starts one. A candidate becomes a *report* ``<robot>#<n>`` of this
  robot once ``confirm_hits`` detections from as many camera frames agree, and is dropped
  when ``confirm_window_s`` passes without one: a victim in view is seen frame after frame,
  while spurious detections come alone, at random places, and may not gather over minutes
  into a victim. A report's position is the inverse-variance weighted mean of the detections
  it took (near ones count more), its version raised at each.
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
MIN_STD_M = 0.01  # no detection weighs more than one this precise


@dataclass
class _Estimate:
    """Inverse-variance weighted mean of detections: sums of w * x, w * y and w = 1 / std**2."""

    wx: float = 0.0
    wy: float = 0.0
    w: float = 0.0
    hits: int = 0

    def add(self, x: float, y: float, std_m: float) -> None:
        w = 1.0 / max(std_m, MIN_STD_M) ** 2
        self.wx += w * x
        self.wy += w * y
        self.w += w
        self.hits += 1

    @classmethod
    def of(cls, report: Report) -> _Estimate:
        """A report's position as an estimate, each of its hits weighed as a 1 m std."""
        n = float(report.hits)
        return cls(report.x * n, report.y * n, n, report.hits)

    @property
    def x(self) -> float:
        return self.wx / self.w

    @property
    def y(self) -> float:
        return self.wy / self.w

    @property
    def std_m(self) -> float:
        return float(self.w**-0.5)


@dataclass
class _Candidate:
    est: _Estimate
    last_t: float  # the frame of its newest detection (one detection per frame counts)

    @property
    def x(self) -> float:
        return self.est.x

    @property
    def y(self) -> float:
        return self.est.y


@dataclass
class VictimBook:
    """One robot's victims: own candidates and reports, and the reports it received."""

    robot: str
    merge_radius_m: float = 1.5
    confirm_hits: int = 3
    confirm_window_s: float = 2.0
    gate_sigmas: float = 3.0
    gate_slack_m: float = 0.5
    reports: dict[str, Report] = field(default_factory=dict)
    candidates: list[_Candidate] = field(default_factory=list)
    revision: int = 0  # raised whenever ``reports`` changes
    detections: int = 0
    rejected: int = 0  # received reports that could not be taken
    _own: dict[str, _Estimate] = field(default_factory=dict)  # own report id -> its estimate

    # ------------------------------------------------------------------ own detections

    def add_detection(self, x: float, y: float, now: float, *, std_m: float = 0.1) -> None:
        """One detection at (x, y) in the map frame at sim time ``now`` (its camera frame's
        stamp), whose position error has the std ``std_m``."""
        self.detections += 1
        own = self._nearest([r for r in self.reports.values() if self._mine(r.id)], x, y)
        if own is not None:  # refines one of this robot's reports
            est = self._own.setdefault(own.id, _Estimate.of(own))
            est.add(x, y, std_m)
            self._store(Report(own.id, est.x, est.y, own.first_seen, own.version + 1, est.hits))
            return
        if self._nearest(list(self.reports.values()), x, y) is not None:
            return  # a teammate's victim, already known
        # Candidates not seen again in time are gone; the detection joins one in its gate
        self.candidates = [c for c in self.candidates if now - c.last_t <= self.confirm_window_s]
        cand = self._gated(x, y, std_m)
        if cand is None:
            cand = _Candidate(_Estimate(), now)
            self.candidates.append(cand)
            del self.candidates[:-MAX_CANDIDATES]
        elif now <= cand.last_t:
            return  # a second detection in one frame confirms nothing
        cand.est.add(x, y, std_m)
        cand.last_t = now
        if cand.est.hits >= self.confirm_hits:
            self.candidates.remove(cand)
            n_own = sum(self._mine(i) for i in self.reports)
            rid = f"{self.robot}#{n_own + 1}"
            self._own[rid] = cand.est
            self._store(Report(rid, cand.x, cand.y, now, 1, cand.est.hits))

    def _gated(self, x: float, y: float, std_m: float) -> _Candidate | None:
        """The candidate nearest (x, y) among those whose gate it lies in, or None."""
        best, best_d = None, math.inf
        for c in self.candidates:
            d = math.hypot(c.x - x, c.y - y)
            gate = self.gate_sigmas * math.hypot(std_m, c.est.std_m) + self.gate_slack_m
            if d <= min(gate, self.merge_radius_m) and d < best_d:
                best, best_d = c, d
        return best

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
