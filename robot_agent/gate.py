"""Which sensor messages an agent takes: its own, in sequence, and not from the future.

The codec has checked each message against its schema; what is left is what only the
receiver knows. A ``scan``, ``odom``, ``imu`` or ``depth`` message is taken when it names this
robot, its ``seq`` is newer than the last one taken of its stream and at most ``seq_ahead`` beyond
it (one huge number cannot make every later, real message look stale), and its ``stamp`` is
after the last one taken and at most ``stamp_ahead_s`` beyond the newest clock seen (a scan
from the future would stall SLAM until sim time caught up). Anything else is counted under
``unknown_robot``, ``seq_window`` or ``stamp_window``.
"""

from __future__ import annotations

from typing import Protocol

from usar_swarm.base.codec import DropCounter
from usar_swarm.base.schema import SeqWindow

SEQ_AHEAD = 1000  # a sensor message's seq at most this far beyond the last one taken
STAMP_AHEAD_S = 2.0  # sensor stamps at most this far beyond the newest clock (fast, realtime)
STAMP_SLACK_S = 1e-3  # sim times are sums of steps
STREAMS = ("scan", "odom", "imu", "depth")


class SensorMessage(Protocol):
    robot: str
    stamp: float
    seq: int


def stamp_ahead_s(*, mode: str, control_dt_s: float) -> float:
    """In lockstep a tick's sensor data is published after the agent took the previous tick's
    clock, so it is never more than one tick ahead of it; in the other modes clocks and data
    race on their own threads, and a lagging agent sees data further ahead."""
    return control_dt_s + STAMP_SLACK_S if mode == "lockstep" else STAMP_AHEAD_S


class SensorGate:
    """The sequence and stamp windows of one robot's sensor streams (one per episode)."""

    def __init__(
        self, *, robot: str, drops: DropCounter, stamp_ahead_s: float, seq_ahead: int = SEQ_AHEAD
    ) -> None:
        self.robot = robot
        self.drops = drops
        self.stamp_ahead_s = stamp_ahead_s
        self.windows = {s: SeqWindow(ahead=seq_ahead) for s in STREAMS}
        self.last_stamp = dict.fromkeys(STREAMS, -1.0)
        self.clock_seen = 0.0  # the newest clock stamp taken

    def clock(self, stamp: float) -> None:
        self.clock_seen = max(self.clock_seen, stamp)

    def take(self, stream: str, msg: SensorMessage, *, key: str) -> bool:
        """True when ``msg`` (of ``stream``, arrived on ``key``) passes; else counted."""
        if msg.robot != self.robot:
            self.drops.add("unknown_robot", key=key)
            return False
        window = self.windows[stream]
        if not window.accepts(msg.seq):
            self.drops.add("seq_window", key=key)
            return False
        if not self.last_stamp[stream] < msg.stamp <= self.clock_seen + self.stamp_ahead_s:
            self.drops.add("stamp_window", key=key)
            return False
        window.take(msg.seq)
        self.last_stamp[stream] = msg.stamp
        return True
