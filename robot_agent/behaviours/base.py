"""What a behaviour sees at a control tick: only the robot's own sensors and estimates."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from usar_swarm.base.messages import CmdVel, Odom, Scan

if TYPE_CHECKING:
    from robot_agent.perception import Perception


@dataclass
class Observation:
    now: float
    scan: Scan | None
    odom: Odom | None
    teleop: CmdVel | None = None
    perception: Perception | None = None
