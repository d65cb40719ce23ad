"""Forward a user's velocity commands (``robot/<name>/teleop``), like teleop_twist."""

from __future__ import annotations

from robot_agent.behaviours.base import Observation


class Teleop:
    def __init__(self, *, timeout_s: float = 0.5, **_: object) -> None:
        self.timeout_s = timeout_s
        self.received_at: float | None = None
        self.last_seq = None

    def step(self, obs: Observation) -> tuple[float, float]:
        cmd = obs.teleop
        if cmd is None:
            return 0.0, 0.0
        if cmd is not self.last_seq:
            self.last_seq, self.received_at = cmd, obs.now
        if self.received_at is None or obs.now - self.received_at > self.timeout_s:
            return 0.0, 0.0
        return float(cmd.v), float(cmd.w)
