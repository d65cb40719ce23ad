"""Where a process's main thread spends its CPU: milliseconds per sim second by stage.

The loop calls ``lap(stage)`` after each piece of work; the CPU time of the main thread since
the previous lap goes to that stage. Thread time, not wall time: on a machine shared with
other processes, being preempted does not count against the stage it was in, and neither does
blocking on a queue (a lockstep wait). The world server and every robot agent keep one.
"""

from __future__ import annotations

import time
from collections import defaultdict


class StageClock:
    """CPU seconds of the calling thread, by stage, between ``lap`` calls."""

    def __init__(self) -> None:
        self.cpu_s: dict[str, float] = defaultdict(float)
        self._last = time.thread_time()

    def restart(self) -> None:
        """Forget what happened since the last lap (waits that are not the world's work)."""
        self._last = time.thread_time()

    def lap(self, stage: str) -> None:
        now = time.thread_time()
        self.cpu_s[stage] += now - self._last
        self._last = now

    def per_sim_s(self, sim_s: float) -> dict[str, float]:
        """CPU milliseconds per sim second of each stage, largest first, and their total."""
        if sim_s <= 0:
            return {}
        ms = {k: v * 1e3 / sim_s for k, v in sorted(self.cpu_s.items(), key=lambda kv: -kv[1])}
        return {**{k: round(v, 2) for k, v in ms.items()}, "total": round(sum(ms.values()), 2)}
