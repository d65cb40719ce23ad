"""What a behaviour knows of its teammates: their last beacons and the team map.

Teammate information reaches a behaviour by pull, not by a hook: the radio side (the agent's
``CommNode``) keeps the latest beacon of each peer and the merged team map, and a behaviour that
needs them declares a ``team`` dependency (:class:`TeamView`) and reads it when it plans. The
radio runs on its own exchange period, a behaviour plans on its own period; neither has to
follow the other's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from robot_agent.frames.aligner import point_in, pose_in

if TYPE_CHECKING:
    from robot_agent.comm_node import CommNode

XY = tuple[float, float]


@dataclass(frozen=True)
class Teammate:
    """What the last beacon of a teammate said, in this robot's frame (the world's when the
    team shares one; else through the accepted transform)."""

    stamp: float
    pose: tuple[float, float, float]
    goal: XY | None
    prev_goal: XY | None


@dataclass(frozen=True)
class TeamSnapshot:
    """The team map as the radio side holds it: tri-state on a world-aligned lattice."""

    state: np.ndarray  # int8: -1 unknown, 0 free, 1 occupied
    origin: XY
    resolution: float


class Teammates(Protocol):
    """The teammates' last beacons, by name: what the local planner needs of the team."""

    def teammates(self) -> Mapping[str, Teammate]: ...


class TeamView(Teammates, Protocol):
    """What exploration reads from the radio side: beacons, the team map, aligned frames."""

    def team_map(self) -> TeamSnapshot | None: ...

    def aligned(self, name: str) -> bool:
        """Whether teammate ``name``'s frame is known in this robot's: always with a shared
        frame; else once a transform to it was accepted (heard from lately or not)."""
        ...


class CommTeamView:
    """A :class:`TeamView` over the agent's ``CommNode`` (its exchange's team map and beacons)."""

    def __init__(self, comm: CommNode) -> None:
        self.exchange = comm.exchange

    def team_map(self) -> TeamSnapshot | None:
        spec = self.exchange.grid
        origin = (spec.origin_xy[0], spec.origin_xy[1])
        return TeamSnapshot(self.exchange.team_map(), origin, spec.resolution_m)

    def teammates(self) -> Mapping[str, Teammate]:
        """Every teammate heard, with a shared frame; else only those whose frame is aligned
        (the others count as out of contact), re-expressed in this robot's frame."""
        peers = self.exchange.exchange.peers
        aligner = self.exchange.aligner
        if aligner is None:
            return {n: Teammate(i.stamp, i.pose, i.goal, i.prev_goal) for n, i in peers.items()}
        out = {}
        for name, info in peers.items():
            t = aligner.transform(name)
            if t is not None:
                out[name] = Teammate(
                    info.stamp,
                    pose_in(t, info.pose),
                    point_in(t, info.goal),
                    point_in(t, info.prev_goal),
                )
        return out

    def aligned(self, name: str) -> bool:
        aligner = self.exchange.aligner
        return aligner is None or aligner.transform(name) is not None


def teammate_claims(mates: Sequence[Teammate]) -> list[tuple[float, float, float]]:
    """(x, y, distance from the teammate) of each teammate's goal (its last one if it has none
    now), for the explorer's rule that the nearer robot keeps a contested frontier."""
    claims = []
    for m in mates:
        g = m.goal if m.goal is not None else m.prev_goal
        if g is not None:
            claims.append((g[0], g[1], math.hypot(g[0] - m.pose[0], g[1] - m.pose[1])))
    return claims
