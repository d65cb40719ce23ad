"""Radio shaping: whether a packet is delivered over the latest link table, when, or why not.

The agent's radio layer asks :class:`Radio` before it sends anything to a peer. A packet is
delivered only with an :class:`~usar_swarm.base.comm.links.OpenLink`, which only a link table that
holds the link up can hand out, so a packet over a down link cannot be delivered by mistake.
Capacity is a token bucket per directed link (packets beyond it are dropped, as in DARPA SubT's
comm model, not queued); delivery time is send time + latency + serialization time.

A link that goes down while a packet is in flight does not drop it: the link state is sampled
at send time, at the link-table rate.

Every drop has one cause, the table's (so drops by cause add up to the drops); a drop on a
link a scenario event held down also counts in ``scenario_dropped_*``, whatever its cause,
which is the packets the scenario stopped.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from usar_swarm.base.comm.links import LinkTable, OpenLink

DROP_CAUSES: tuple[str, ...] = ("range", "occlusion", "loss", "capacity", "injected", "unknown")


@dataclass(frozen=True)
class Packet:
    src: str
    dst: str
    size_bytes: int
    send_time: float


@dataclass(frozen=True)
class Delivery:
    """What became of a packet: delivered at ``deliver_time`` over ``link``, or dropped.

    Construction checks that a delivered packet has an open link for its own src→dst.
    """

    packet: Packet
    cause: str
    deliver_time: float | None = None
    link: OpenLink | None = None
    scenario: bool = False  # dropped on a link a scenario event held down

    def __post_init__(self) -> None:
        if self.link is None:
            if self.cause not in DROP_CAUSES or self.deliver_time is not None:
                raise ValueError(f"a dropped packet needs a drop cause, got {self.cause!r}")
            return
        if not isinstance(self.link, OpenLink):
            raise TypeError("link must be an OpenLink from a LinkTable")
        if (self.link.src, self.link.dst) != (self.packet.src, self.packet.dst):
            raise ValueError("the open link is not this packet's link")
        if self.cause != "ok" or self.deliver_time is None:
            raise ValueError("a delivered packet has cause 'ok' and a delivery time")

    @property
    def delivered(self) -> bool:
        return self.link is not None


@dataclass
class DeliveryCounters:
    """Packets and bytes handed on, dropped by cause, and dropped by an injected scenario."""

    delivered_packets: int = 0
    delivered_bytes: int = 0
    dropped_packets: Counter[str] = field(default_factory=Counter)
    dropped_bytes: Counter[str] = field(default_factory=Counter)
    scenario_dropped_packets: int = 0
    scenario_dropped_bytes: int = 0

    def _with(self, head: dict[str, int]) -> dict[str, Any]:
        """``head`` (what came in) followed by what was delivered and dropped."""
        return {
            **head,
            "delivered_packets": self.delivered_packets,
            "delivered_bytes": self.delivered_bytes,
            "dropped_packets": {c: self.dropped_packets[c] for c in DROP_CAUSES},
            "dropped_bytes": {c: self.dropped_bytes[c] for c in DROP_CAUSES},
            "scenario_dropped_packets": self.scenario_dropped_packets,
            "scenario_dropped_bytes": self.scenario_dropped_bytes,
        }


@dataclass
class RadioCounters(DeliveryCounters):
    """The world's side: every packet sent and what became of it."""

    sent_packets: int = 0
    sent_bytes: int = 0

    def as_dict(self) -> dict[str, Any]:
        return self._with({"sent_packets": self.sent_packets, "sent_bytes": self.sent_bytes})


class TokenBucket:
    """``rate`` bytes/s refill up to ``depth`` bytes; a packet passes when it fits whole."""

    def __init__(self, *, rate: float, depth: float, t0: float) -> None:
        self.rate, self.depth = rate, depth
        self.tokens, self.t = depth, t0

    def take(self, size: float, t: float) -> bool:
        # Refill for the time since the last packet (time never runs backwards here)
        if t > self.t:
            self.tokens = min(self.depth, self.tokens + (t - self.t) * self.rate)
            self.t = t
        # Send only whole packets
        if size > self.tokens:
            return False
        self.tokens -= size
        return True


class Radio:
    """Shapes the packets of one or more senders against the latest link table.

    ``burst_s`` sets the bucket depth (``capacity × burst_s`` bytes): a packet larger than that
    can never pass. ``serialization`` adds ``size / capacity`` to the delivery time.
    """

    def __init__(
        self,
        *,
        capacity_bytes_per_s: float,
        latency_s: float,
        burst_s: float = 1.0,
        serialization: bool = True,
    ) -> None:
        self.capacity = capacity_bytes_per_s
        self.latency_s = latency_s
        self.depth = capacity_bytes_per_s * burst_s
        self.serialization = serialization
        self.table: LinkTable | None = None
        self.counters = RadioCounters()
        self._buckets: dict[tuple[str, str], TokenBucket] = {}

    def update(self, table: LinkTable) -> None:
        """Use this link table from now on (tables arrive at the link-table rate)."""
        self.table = table

    def send(self, packet: Packet) -> Delivery:
        """Deliver or drop a packet; counts it either way."""
        self.counters.sent_packets += 1
        self.counters.sent_bytes += packet.size_bytes
        delivery = self._shape(packet)
        if delivery.delivered:
            self.counters.delivered_packets += 1
            self.counters.delivered_bytes += packet.size_bytes
        else:
            self.counters.dropped_packets[delivery.cause] += 1
            self.counters.dropped_bytes[delivery.cause] += packet.size_bytes
            if delivery.scenario:
                self.counters.scenario_dropped_packets += 1
                self.counters.scenario_dropped_bytes += packet.size_bytes
        return delivery

    def _shape(self, packet: Packet) -> Delivery:
        # The link must be up in the latest table
        if self.table is None:
            return Delivery(packet, "unknown")
        link = self.table.open_link(packet.src, packet.dst)
        if link is None:
            return Delivery(
                packet,
                self.table.cause_of(packet.src, packet.dst),
                scenario=self.table.injected_on(packet.src, packet.dst),
            )
        # The link's capacity must hold the whole packet
        key = (packet.src, packet.dst)
        bucket = self._buckets.get(key)
        if bucket is None:
            bucket = TokenBucket(rate=self.capacity, depth=self.depth, t0=packet.send_time)
            self._buckets[key] = bucket
        if not bucket.take(packet.size_bytes, packet.send_time):
            return Delivery(packet, "capacity")
        # Delivered after latency and serialization
        delay = self.latency_s
        if self.serialization:
            delay += packet.size_bytes / self.capacity
        return Delivery(packet, "ok", deliver_time=packet.send_time + delay, link=link)
