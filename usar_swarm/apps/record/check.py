"""Did a recording lose messages? Its streams against the senders' own counters.

Pure over decoded records. Per episode: every clock tick 1..last; each robot's ``scan``,
``odom`` and ``imu`` sequence numbers 1..N without a gap, N the count the world's last
``clock`` says it published (``scan_seq``, ``odom_seq``, ``imu_seq``); link tables 1..the
clock's ``links_seq``; each robot's maps 1..its last ``seq``; each radio's packets 1..its last
``seq`` and, per receiver, at least what its last ``cmd_vel`` says it sent (``radio_sent``).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from usar_swarm.apps.record.mcapfile import Record
from usar_swarm.base.codec import decode
from usar_swarm.base.messages import (
    Clock,
    CmdVel,
    Imu,
    LinkTableMsg,
    LocalMap,
    Odom,
    RadioPacket,
    Scan,
)

_SEQ_TYPES: dict[str, type[Any]] = {  # each has robot, seq, episode
    "scan": Scan,
    "odom": Odom,
    "imu": Imu,
    "local_map": LocalMap,
}


@dataclass
class StreamCheck:
    """One sender's stream: what it says it sent, what the recording holds."""

    stream: str  # e.g. "ep0/scan/r1"
    sent: int
    recorded: int
    missing: int

    @property
    def ok(self) -> bool:
        return self.missing == 0 and self.recorded >= self.sent


@dataclass
class RecordingCheck:
    messages: int = 0
    by_type: dict[str, int] = field(default_factory=dict)
    streams: list[StreamCheck] = field(default_factory=list)

    @property
    def sent(self) -> int:
        return sum(s.sent for s in self.streams)

    @property
    def recorded(self) -> int:
        return sum(s.recorded for s in self.streams)

    @property
    def missing(self) -> int:
        return sum(s.missing + max(0, s.sent - s.recorded) for s in self.streams)

    @property
    def ok(self) -> bool:
        return all(s.ok for s in self.streams)


def _gaps(seqs: set[int], last: int) -> int:
    return sum(1 for s in range(1, last + 1) if s not in seqs)


def check_records(records: Iterable[Record]) -> RecordingCheck:
    out = RecordingCheck()
    seqs: dict[str, set[int]] = defaultdict(set)
    ticks: dict[int, set[int]] = defaultdict(set)
    last_clock: dict[int, Clock] = {}
    links: dict[int, set[int]] = defaultdict(set)
    radio_to: dict[str, int] = defaultdict(int)  # "ep/src/dst" -> packets recorded
    radio_sent: dict[str, int] = {}  # "ep/src/dst" -> the sender's own count
    episode = 0  # of the latest clock: link tables carry none
    for rec in records:
        out.messages += 1
        out.by_type[rec.type or "unknown"] = out.by_type.get(rec.type or "unknown", 0) + 1
        seq_type = _SEQ_TYPES.get(rec.type)
        if seq_type is not None:
            msg = decode(rec.data, seq_type)
            if msg is not None:
                seqs[f"ep{msg.episode}/{rec.type}/{msg.robot}"].add(msg.seq)
        elif rec.type == "clock":
            clock = decode(rec.data, Clock)
            if clock is not None:
                episode = clock.episode
            if clock is not None and clock.tick > 0:
                ticks[clock.episode].add(clock.tick)
                if clock.running:  # the final clock (running false) counts nothing
                    last_clock[clock.episode] = clock
        elif rec.type == "link_table":
            table = decode(rec.data, LinkTableMsg)
            if table is not None:
                links[episode].add(table.seq)
        elif rec.type == "radio_packet":
            packet = decode(rec.data, RadioPacket)
            if packet is not None:
                seqs[f"ep{packet.episode}/radio/{packet.src}"].add(packet.seq)
                radio_to[f"ep{packet.episode}/radio/{packet.src}->{packet.dst}"] += 1
        elif rec.type == "cmd_vel":
            cmd = decode(rec.data, CmdVel)
            if cmd is not None and cmd.radio_sent:
                for dst, n in cmd.radio_sent.items():
                    radio_sent[f"ep{cmd.episode}/radio/{cmd.robot}->{dst}"] = int(n)
    for ep, clock in sorted(last_clock.items()):
        out.streams.append(
            StreamCheck(f"ep{ep}/clock", clock.tick, len(ticks[ep]), _gaps(ticks[ep], clock.tick))
        )
        sent = {"scan": clock.scan_seq, "odom": clock.odom_seq, "imu": clock.imu_seq or {}}
        for kind, counters in sent.items():
            for robot, n in counters.items():
                got = seqs.pop(f"ep{ep}/{kind}/{robot}", set())
                out.streams.append(
                    StreamCheck(f"ep{ep}/{kind}/{robot}", int(n), len(got), _gaps(got, int(n)))
                )
        if clock.links_seq is not None:
            got = links[ep]
            last = clock.links_seq
            out.streams.append(StreamCheck(f"ep{ep}/link_table", last, len(got), _gaps(got, last)))
    # Streams no clock counts: their own last seq, gapless (maps, radio)
    for stream, got in sorted(seqs.items()):
        if "/scan/" in stream or "/odom/" in stream or "/imu/" in stream:
            continue  # published after the last clock of their episode
        last = max(got)
        out.streams.append(StreamCheck(stream, last, len(got), _gaps(got, last)))
    for stream, n in sorted(radio_sent.items()):
        out.streams.append(StreamCheck(stream, n, radio_to.get(stream, 0), 0))
    return out
