"""The agents' processes as the world sees them: joins and leaves (liveliness), and the deaths
and restarts the launcher reports on ``usar/<w>/ctl/process``.

Pure bookkeeping over its own dict; the event log gets one record per death and restart.
"""

from __future__ import annotations

import math
from typing import Any

from usar_swarm.base.eventlog import EventLog

PROCESS_EVENTS = ("died", "restarted", "given_up")
EVENT_NAMES = {"died": "agent_died", "restarted": "agent_restarted", "given_up": "agent_given_up"}
MAX_CODE = 2**31


class ProcessLog:
    """Per robot: times joined and left, each death (sim time, exit code, signal), restarts."""

    def __init__(self, robots: list[str], *, events: EventLog | None = None) -> None:
        self.events = events
        self.robots: dict[str, dict[str, Any]] = {
            name: {"joins": 0, "leaves": 0, "deaths": [], "restarts": 0, "given_up": False}
            for name in robots
        }

    def joined(self, robot: str) -> None:
        self.robots[robot]["joins"] += 1

    def left(self, robot: str) -> None:
        self.robots[robot]["leaves"] += 1

    def report(self, sim_t: float, args: dict[str, Any]) -> str | None:
        """Take one launcher report (``robot``, ``event``, ``code``, ``signal``); the reason
        it is refused, or None."""
        robot, event = args.get("robot"), args.get("event")
        if robot not in self.robots:
            return f"unknown robot {robot!r}"
        if event not in PROCESS_EVENTS:
            return f"unknown process event {event!r}"
        code, sig = args.get("code"), args.get("signal")
        if code is not None and (
            isinstance(code, bool) or not isinstance(code, int) or abs(code) > MAX_CODE
        ):
            return f"code {code!r} is not an exit code"
        if sig is not None and (not isinstance(sig, str) or len(sig) > 16):
            return f"signal {sig!r} is not a signal name"
        entry = self.robots[robot]
        t = round(sim_t, 4) if math.isfinite(sim_t) else None
        if event == "died":
            entry["deaths"].append({"t": t, "code": code, "signal": sig})
        elif event == "restarted":
            entry["restarts"] += 1
        else:
            entry["given_up"] = True
        if self.events is not None:
            self.events.add(sim_t, EVENT_NAMES[event], robot=robot, code=code, signal=sig)
        return None

    def summary(self) -> dict[str, dict[str, Any]]:
        """``summary.json``'s ``processes``."""
        return {
            name: {**entry, "deaths": [dict(d) for d in entry["deaths"]]}
            for name, entry in self.robots.items()
        }
