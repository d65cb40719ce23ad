"""What a behaviour sees at a control tick: only the robot's own sensors."""

from __future__ import annotations

from dataclasses import dataclass

from usar_swarm.messages import CmdVel, Odom, Scan


@dataclass
class Observation:
    now: float
    scan: Scan | None
    odom: Odom | None
    teleop: CmdVel | None = None
