"""Forward a user's velocity commands (``robot/<name>/teleop``), like teleop_twist."""

from __future__ import annotations

from robot_agent.behaviours.base import Behaviour, BehaviourContext, Observation
from usar_swarm.base.messages import CmdVel


class Teleop(Behaviour):
    """The latest command while it is fresh; stop when none came within ``timeout_s``."""

    def __init__(self, *, timeout_s: float = 0.5) -> None:
        self.timeout_s = timeout_s
        self.received_at: float | None = None
        self.last_cmd: CmdVel | None = None  # the command last seen, to stamp its arrival

    @classmethod
    def from_context(cls, ctx: BehaviourContext) -> Teleop:
        return cls()

    def step(self, obs: Observation) -> tuple[float, float]:
        cmd = obs.teleop
        if cmd is None:
            return 0.0, 0.0
        if cmd is not self.last_cmd:
            self.last_cmd, self.received_at = cmd, obs.now
        if self.received_at is None or obs.now - self.received_at > self.timeout_s:
            return 0.0, 0.0
        return float(cmd.v), float(cmd.w)
