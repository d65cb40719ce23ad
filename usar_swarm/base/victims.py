"""Victim reports and their deduplication, shared by the agents and the world's metrics.

:func:`dedupe` turns a set of reports into victims: reports closer than the merge radius are
one victim, whoever made them. It is a function of the set alone (sorted first), so two robots
holding the same reports see the same victims.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from usar_swarm.base.messages import KnownVictims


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


def reports_of(msg: KnownVictims) -> list[Report]:
    """The reports a (validated) message carries."""
    return [
        Report(str(i), float(xy[0]), float(xy[1]), float(t), int(v), int(h))
        for i, xy, t, v, h in zip(
            msg.ids, msg.xy, msg.first_seen, msg.versions, msg.hits, strict=True
        )
    ]
