"""A rate on the sim clock, shared by the world server and the agents."""

from __future__ import annotations


class SimRate:
    """Fires every ``period`` of sim time from ``start``, without drift."""

    def __init__(self, hz: float, *, start: float = 0.0) -> None:
        self.period = 1.0 / hz
        self.next = start

    def due(self, t: float) -> bool:
        if t + 1e-9 < self.next:
            return False
        self.next += self.period
        if self.next <= t:  # fell behind (period shorter than the step)
            self.next = t + self.period
        return True
