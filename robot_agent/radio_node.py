"""The agent's radio: every packet to or from a peer goes through here, straight over Zenoh.

Packets travel directly between agents on ``usar/<w>/radio/<src>/<kind>/<dst>`` (the world
neither relays nor sees them). The node follows the world's link tables
(``usar/<w>/comm/links``) and enforces them on both ends:

- sending: :class:`~usar_swarm.base.comm.Radio` delivers only over a link the latest table holds up,
  within the link's capacity, and stamps the delivery time (latency + serialization); anything
  else is dropped and counted by the table's cause;
- receiving: the packet is held until the receiver's sim clock reaches its delivery time, then
  checked again against the receiver's own copy of the tables: the link must have been up both
  when it was sent and when it arrives. So even a faulty or stale sender cannot get a packet
  across a down link.

Every delivery and drop is counted, and written to ``<run_dir>/radio/<robot>.jsonl`` (one JSON
object per line: ``ev`` = ``send``/``deliver``/``drop``, sim times, src, dst, kind, bytes; a
drop also has its ``side``, ``cause`` and ``scenario``: whether a scenario event held the link
down).
"""

from __future__ import annotations

import bisect
import heapq
import json
import queue
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import zenoh

from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.comm import CAUSES, DROP_CAUSES, LinkTable, Packet, Radio
from usar_swarm.base.comm.radio import DeliveryCounters
from usar_swarm.base.config.models import CommConfig
from usar_swarm.base.messages import LinkTableMsg, RadioPacket
from usar_swarm.base.transport import guard, reliable

HEADER_BYTES = 64  # what a packet costs on the link beyond its body
TABLE_EPS_S = 1e-6  # sim times and table stamps are sums of steps; compare with slack
TABLE_HISTORY_S = 30.0  # tables kept for checking packets in flight
TABLE_SEQ_AHEAD = 100  # a link table's seq at most this far beyond the last one taken


@dataclass(frozen=True)
class Received:
    """A packet handed to the application."""

    src: str
    kind: str
    body: bytes
    sent: float
    delivered: float
    size: int


@dataclass
class RxCounters(DeliveryCounters):
    """Receiving side: what arrived, what was handed on, and what the checks dropped."""

    received_packets: int = 0
    received_bytes: int = 0

    def as_dict(self) -> dict[str, Any]:
        return self._with(
            {"received_packets": self.received_packets, "received_bytes": self.received_bytes}
        )


class TableHistory:
    """The link tables received so far (recent ones), looked up by the time they held."""

    def __init__(self, horizon_s: float = TABLE_HISTORY_S) -> None:
        self.horizon_s = horizon_s
        self.stamps: list[float] = []
        self.tables: list[LinkTable] = []
        self.seqs: list[int] = []

    @property
    def latest(self) -> LinkTable | None:
        return self.tables[-1] if self.tables else None

    @property
    def latest_seq(self) -> int:
        return self.seqs[-1] if self.seqs else 0

    def add(self, table: LinkTable, seq: int) -> bool:
        """Keep a table; stale or repeated ones (not newer than the latest) are refused."""
        if self.seqs and seq <= self.seqs[-1]:
            return False
        self.stamps.append(table.stamp)
        self.tables.append(table)
        self.seqs.append(seq)
        cut = bisect.bisect_left(self.stamps, table.stamp - self.horizon_s)
        if cut > 0:
            del self.stamps[:cut], self.tables[:cut], self.seqs[:cut]
        return True

    def at(self, t: float) -> LinkTable | None:
        """The table that held at sim time ``t``: the newest with ``stamp <= t``."""
        i = bisect.bisect_right(self.stamps, t + TABLE_EPS_S)
        return self.tables[i - 1] if i > 0 else None


def table_from_msg(msg: LinkTableMsg) -> LinkTable:
    """A :class:`LinkTable` from the wire; raises ValueError when it does not add up."""
    if list(msg.causes) != list(CAUSES):
        raise ValueError(f"cause names {msg.causes} differ from {list(CAUSES)}")
    table = LinkTable(
        names=tuple(str(n) for n in msg.names),
        cause=np.asarray(msg.cause),
        stamp=float(msg.stamp),
        injected=None if msg.injected is None else np.asarray(msg.injected, dtype=bool),
    )
    if not np.array_equal(np.asarray(msg.up, dtype=bool), table.up):
        raise ValueError("up matrix disagrees with the cause codes")
    return table


class RadioNode:
    """One robot's radio over Zenoh, shaped and checked by the world's link tables."""

    def __init__(
        self,
        *,
        session: zenoh.Session,
        world: str,
        name: str,
        comm: CommConfig,
        log_path: Path | None = None,
        episode: int = 0,
    ) -> None:
        self.session = session
        self.episode = episode  # packets of another episode (a world reset) are stale
        self.world = world
        self.name = name
        self.radio = Radio(capacity_bytes_per_s=comm.capacity_bytes_per_s, latency_s=comm.latency_s)
        self.history = TableHistory()
        self.rx = RxCounters()
        self.drops = DropCounter(label=f"{name} radio")
        self.late_packets = 0  # arrived after a poll that should have delivered them
        # Lockstep: packets a peer said it sent that had not come by the tick's timeout
        self.lost_in_transport: Counter[str] = Counter()
        self._last_poll = -1.0
        self._inbox: queue.SimpleQueue[tuple[str, str, bytes]] = queue.SimpleQueue()
        self._pending: list[tuple[float, str, int, int, RadioPacket]] = []
        # Lockstep bookkeeping: packets published per receiver, packets taken in per sender
        self.sent_to: Counter[str] = Counter()
        self.arrived_from: Counter[str] = Counter()
        self._pubs: dict[tuple[str, str], zenoh.Publisher] = {}
        self._seq = 0
        self._arrivals = 0
        self._log: IO[str] | None = None
        if log_path is not None:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = log_path.open("a", buffering=1)
        self._subs = [
            session.declare_subscriber(
                keys.comm_links(world), guard("links", self._put_table, self.drops)
            ),
            session.declare_subscriber(
                keys.radio(world, "*", f"*/{name}"), guard("packet", self._put_packet, self.drops)
            ),
        ]

    def _put_table(self, sample: zenoh.Sample) -> None:
        self._put("links", sample)

    def _put_packet(self, sample: zenoh.Sample) -> None:
        self._put("packet", sample)

    def _put(self, what: str, sample: zenoh.Sample) -> None:
        self._inbox.put((what, str(sample.key_expr), sample.payload.to_bytes()))

    # ------------------------------------------------------------------ state

    @property
    def table(self) -> LinkTable | None:
        return self.history.latest

    def neighbours(self) -> list[str]:
        """Peers the latest table lets this robot send to."""
        table = self.table
        return table.neighbours(self.name) if table is not None else []

    # ------------------------------------------------------------------ sending

    def send(self, dst: str, kind: str, body: bytes, *, now: float) -> bool:
        """Send ``body`` to ``dst`` if the radio lets it through; True when it went out."""
        size = len(body) + HEADER_BYTES
        delivery = self.radio.send(Packet(self.name, dst, size, now))
        if not delivery.delivered:
            self._write(
                ev="drop",
                side="tx",
                t=now,
                src=self.name,
                dst=dst,
                kind=kind,
                bytes=size,
                cause=delivery.cause,
                scenario=delivery.scenario,
            )
            return False
        assert delivery.deliver_time is not None
        self._seq += 1
        pub = self._pubs.get((kind, dst))
        if pub is None:
            pub = reliable(self.session, keys.radio(self.world, self.name, f"{kind}/{dst}"))
            self._pubs[(kind, dst)] = pub
        pub.put(
            encode(
                RadioPacket(
                    src=self.name,
                    dst=dst,
                    kind=kind,
                    seq=self._seq,
                    sent=now,
                    deliver_at=delivery.deliver_time,
                    table_seq=self.history.latest_seq,
                    size=size,
                    body=body,
                    episode=self.episode,
                )
            )
        )
        self.sent_to[dst] += 1
        self._write(
            ev="send",
            t=now,
            src=self.name,
            dst=dst,
            kind=kind,
            bytes=size,
            seq=self._seq,
            deliver_at=delivery.deliver_time,
        )
        return True

    # ------------------------------------------------------------------ receiving

    def poll(self, now: float) -> list[Received]:
        """Take in what arrived, then hand on the packets due by ``now`` that pass the checks."""
        # Tables and packets in arrival order (a tick's table arrives before its clock)
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                break
            self._take(item, now)
        # Deliver what is due, each checked against the tables at both ends of its flight
        self._last_poll = now
        out: list[Received] = []
        while self._pending and self._pending[0][0] <= now + TABLE_EPS_S:
            *_, pkt = heapq.heappop(self._pending)
            cause, by_scenario = self._check(pkt)
            if cause != "ok":
                self.rx.dropped_packets[cause] += 1
                self.rx.dropped_bytes[cause] += pkt.size
                if by_scenario:
                    self.rx.scenario_dropped_packets += 1
                    self.rx.scenario_dropped_bytes += pkt.size
                self._write(
                    ev="drop",
                    side="rx",
                    t=now,
                    src=pkt.src,
                    dst=self.name,
                    kind=pkt.kind,
                    bytes=pkt.size,
                    cause=cause,
                    scenario=by_scenario,
                    sent=pkt.sent,
                    seq=pkt.seq,
                )
                continue
            self.rx.delivered_packets += 1
            self.rx.delivered_bytes += pkt.size
            self._write(
                ev="deliver",
                t=now,
                src=pkt.src,
                dst=self.name,
                kind=pkt.kind,
                bytes=pkt.size,
                sent=pkt.sent,
                deliver_at=pkt.deliver_at,
                seq=pkt.seq,
            )
            out.append(Received(pkt.src, pkt.kind, pkt.body, pkt.sent, now, pkt.size))
        return out

    def _take(self, item: tuple[str, str, bytes], now: float) -> None:
        """One table or packet off the inbox; a handler's exception is counted, never fatal."""
        try:
            self._take_one(item, now)
        except Exception as exc:  # a bug or a bad message the checks let through
            self.drops.add_error(item[0], exc)

    def _take_one(self, item: tuple[str, str, bytes], now: float) -> None:
        what, key, payload = item
        if what == "links":
            self._on_table(payload)
            return
        parts = key.split("/")
        if len(parts) == 6:
            self.arrived_from[parts[3]] += 1
        self._on_packet(key, payload, now)

    def await_sent(
        self, sent: dict[str, int], links_seq: int, *, now: float, timeout_s: float
    ) -> bool:
        """Lockstep: take in, before the tick at ``now`` is served, every packet the peers say
        (through the world's clock) they had sent to this robot, and the link table the world
        had published; False if they did not all arrive within ``timeout_s``.

        Peer packets and the clock travel different routes, so without this a packet sent a
        tick ago could reach the robot a tick early or late and make runs differ."""
        deadline = time.monotonic() + timeout_s

        def missing() -> bool:
            return self.history.latest_seq < links_seq or any(
                self.arrived_from[src] < n for src, n in sent.items() if src != self.name
            )

        while missing():
            left = deadline - time.monotonic()
            if left <= 0:
                # Whatever has not come is lost, and counted: waiting for it again at every
                # later tick would make each of them time out (one lost packet stalled a
                # 6-robot run to 5 s of wall per tick)
                for src, n in sent.items():
                    if src != self.name and self.arrived_from[src] < n:
                        self.lost_in_transport[src] += n - self.arrived_from[src]
                        self.arrived_from[src] = n
                return False
            try:
                self._take(self._inbox.get(timeout=left), now)
            except queue.Empty:
                continue
        return True

    def _on_table(self, payload: bytes) -> None:
        key = keys.comm_links(self.world)
        msg = decode(payload, LinkTableMsg, self.drops, key=key)
        if msg is None:
            return
        if msg.seq > self.history.latest_seq + TABLE_SEQ_AHEAD:  # would shadow the real ones
            self.drops.add("seq_window", key=key)
            return
        try:
            table = table_from_msg(msg)
        except ValueError as exc:
            self.drops.add("malformed", key=key, detail=str(exc))
            return
        if self.history.add(table, int(msg.seq)):
            self.radio.update(table)

    def _on_packet(self, key: str, payload: bytes, now: float) -> None:
        pkt = decode(payload, RadioPacket, self.drops, key=key)
        if pkt is None:
            return
        if pkt.episode != self.episode:  # sent before a world reset: never merged
            self.drops.add("stale_episode", key=key)
            return
        # The key names the sender and the receiver: the payload must agree
        parts = key.split("/")
        if len(parts) != 6 or parts[3] != pkt.src or parts[5] != self.name or pkt.dst != self.name:
            self.drops.add("misaddressed", key=key)
            return
        self.rx.received_packets += 1
        self.rx.received_bytes += pkt.size
        if pkt.deliver_at <= self._last_poll + TABLE_EPS_S:
            self.late_packets += 1
        self._arrivals += 1
        # Ties broken by sender and its numbering, not arrival order: deliveries reproducible
        heapq.heappush(
            self._pending, (float(pkt.deliver_at), pkt.src, int(pkt.seq), self._arrivals, pkt)
        )

    def _check(self, pkt: RadioPacket) -> tuple[str, bool]:
        """(``ok`` or the cause the receiver's own tables give for refusing the packet, whether
        a scenario event held the link down then)."""
        for t in (pkt.sent, pkt.deliver_at):
            table = self.history.at(t)
            if table is None:
                return "unknown", False
            if table.open_link(pkt.src, self.name) is None:
                cause = table.cause_of(pkt.src, self.name)
                by_scenario = table.injected_on(pkt.src, self.name)
                return (cause if cause in DROP_CAUSES else "unknown"), by_scenario
        return "ok", False

    # ------------------------------------------------------------------ reporting

    def stats(self) -> dict[str, Any]:
        return {
            "tx": self.radio.counters.as_dict(),
            "rx": self.rx.as_dict(),
            "in_flight": len(self._pending),
            "in_flight_bytes": sum(int(item[-1].size) for item in self._pending),
            "late_packets": self.late_packets,
            "lost_in_transport": sum(self.lost_in_transport.values()),
            "table_seq": self.history.latest_seq,
            "dropped_messages": self.drops.as_dict(),
        }

    def _write(self, **record: Any) -> None:
        if self._log is not None:
            for key in ("t", "sent", "deliver_at"):
                if key in record:
                    record[key] = round(float(record[key]), 6)
            self._log.write(json.dumps(record) + "\n")

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        if self._log is not None:
            self._log.close()
            self._log = None


def radio_log_path(run_dir: Path | None, name: str) -> Path | None:
    """``<run_dir>/radio/<name>.jsonl``, or None without a run folder."""
    return None if run_dir is None else run_dir / "radio" / f"{name}.jsonl"
