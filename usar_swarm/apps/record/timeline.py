"""One monotonic time line over a recording: sim time restarts at 0 after a reset, the
replay's and the export's time go on from where the last episode ended."""

from __future__ import annotations


class MonotonicSim:
    """``at(sim_s)`` -> seconds on a time line that never goes back across resets."""

    def __init__(self) -> None:
        self._base = 0.0
        self._last = 0.0

    def at(self, sim_s: float) -> float:
        if sim_s < self._last:  # a reset: this episode starts where the last one ended
            self._base += self._last
        self._last = sim_s
        return self._base + sim_s
