"""The run's victim metrics: who found which victim when, and how well it was placed.

Pure bookkeeping over the agents' ``known_victims`` lists and the thermal rig's ground truth
(no Zenoh). A true victim counts as *known* to a robot from the first list of that robot with
a victim (its reports deduplicated, ``robot_agent.victims.dedupe``) within ``match_radius_m``
of it; *found* is known to any robot and seen by some camera (ground truth). Matching is one
to one, nearest pairs first, so one estimate never finds two victims. At the end the reports
of all robots together are matched once more: the distance of each found victim's team
estimate is its localization error, and the team's victims that match no true one are its
false detections.
"""

from __future__ import annotations

import math
from collections.abc import Container, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from usar_swarm.base.victims import KnownVictim, Report, dedupe

MATCH_RADIUS_M = 2.0  # an estimate this close to a victim's centre is that victim (1.7 m long)


def match(
    truth: Mapping[str, tuple[float, float]],
    estimates: Sequence[tuple[float, float]],
    *,
    radius_m: float,
) -> dict[str, int]:
    """True victim id -> index of its estimate: nearest pairs first, one to one, within the
    radius."""
    pairs = sorted(
        (math.hypot(ex - tx, ey - ty), vid, k)
        for vid, (tx, ty) in truth.items()
        for k, (ex, ey) in enumerate(estimates)
    )
    out: dict[str, int] = {}
    used: set[int] = set()
    for d, vid, k in pairs:
        if d > radius_m:
            break
        if vid not in out and k not in used:
            out[vid] = k
            used.add(k)
    return out


@dataclass
class VictimScore:
    """Per victim and robot, when the robot first knew of it; the newest reports of each."""

    truth: dict[str, tuple[float, float]]
    robots: list[str]
    merge_radius_m: float = 1.5
    match_radius_m: float = MATCH_RADIUS_M
    known_at: dict[str, dict[str, float]] = field(default_factory=dict)  # victim -> robot -> t
    reports: dict[str, list[Report]] = field(default_factory=dict)  # robot -> newest list

    def observe(self, robot: str, stamp: float, reports: Iterable[Report]) -> None:
        """A robot's list of known victims at sim time ``stamp``."""
        reps = list(reports)
        self.reports[robot] = reps
        victims = dedupe(reps, radius_m=self.merge_radius_m)
        for vid in match(self.truth, [(v.x, v.y) for v in victims], radius_m=self.match_radius_m):
            self.known_at.setdefault(vid, {}).setdefault(robot, stamp)

    def found(self, detected: Container[str]) -> int:
        """Victims some robot knows that a camera did see (an estimate near a victim no
        camera ever saw is a false detection that happens to lie close)."""
        return sum(v in detected for v in self.known_at)

    def team_victims(self) -> list[KnownVictim]:
        """Every robot's reports together, deduplicated: what the whole team knows."""
        union: dict[str, Report] = {}
        for reps in self.reports.values():
            for r in reps:
                if r.id not in union or r.version > union[r.id].version:
                    union[r.id] = r
        return dedupe(union.values(), radius_m=self.merge_radius_m)

    def summary(
        self,
        *,
        first_detected: Mapping[str, tuple[float, str]],
        sensor_false_positives: int,
        sensor_error_m: Mapping[str, float] | None = None,
    ) -> dict[str, Any]:
        """``summary.json``'s ``victims`` (see ``usar_swarm.base.run_files.VictimsSummary``)."""
        team = self.team_victims()
        seen_truth = {k: xy for k, xy in self.truth.items() if k in first_detected}
        matched = match(seen_truth, [(v.x, v.y) for v in team], radius_m=self.match_radius_m)
        per_victim: dict[str, dict[str, Any]] = {}
        errors: list[float] = []
        for vid, (tx, ty) in sorted(self.truth.items()):
            known = self.known_at.get(vid, {}) if vid in first_detected else {}
            k = matched.get(vid)
            err = None
            if k is not None:
                err = round(math.hypot(team[k].x - tx, team[k].y - ty), 4)
                errors.append(err)
            seen = first_detected.get(vid)
            per_victim[vid] = {
                "x": round(tx, 4),
                "y": round(ty, 4),
                "first_detected_s": None if seen is None else round(seen[0], 4),
                "first_detected_by": None if seen is None else seen[1],
                "first_known_s": round(min(known.values()), 4) if known else None,
                "known_by": {r: round(t, 4) for r, t in sorted(known.items())},
                "estimate": None if k is None else [round(team[k].x, 4), round(team[k].y, 4)],
                "error_m": err,
                "sensor_error_m": None
                if sensor_error_m is None or vid not in sensor_error_m
                else round(sensor_error_m[vid], 4),
            }
        firsts = [v["first_known_s"] for v in per_victim.values() if v["first_known_s"] is not None]
        everyone = [
            max(v["known_by"].values())
            for v in per_victim.values()
            if set(v["known_by"]) >= set(self.robots)
        ]
        n = len(self.truth)
        return {
            "count": n,
            "found": len(firsts),
            "time_to_find_all_s": max(firsts) if n and len(firsts) == n else None,
            "time_all_known_to_all_s": max(everyone) if n and len(everyone) == n else None,
            "localization_error_mean_m": round(sum(errors) / len(errors), 4) if errors else None,
            "localization_error_max_m": max(errors) if errors else None,
            "false_detections": len(team) - len(matched),
            "sensor_false_positives": int(sensor_false_positives),
            "per_victim": per_victim,
            "false_estimates": [
                [round(v.x, 4), round(v.y, 4)]
                for k, v in enumerate(team)
                if k not in set(matched.values())
            ],
        }
