"""Ports for listeners are drawn outside the range outgoing connections take theirs from."""

from __future__ import annotations

import random
import socket

from usar_swarm.base import transport
from usar_swarm.base.transport import free_port, resolve_endpoints


def test_ports_come_from_below_the_ephemeral_range_and_are_bindable() -> None:
    high = transport._ephemeral_low()
    low = max(1024, high - 12000)
    ports = {free_port() for _ in range(50)}
    if high - low >= 1000:  # a machine whose ephemeral range starts low has no such ports
        assert all(low <= p < high for p in ports)
        assert len(ports) > 40  # drawn at random, not the same port again and again
    for port in list(ports)[:5]:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", port))


def test_a_seeded_global_random_does_not_repeat_the_draws() -> None:
    random.seed(7)
    first = [free_port() for _ in range(5)]
    random.seed(7)
    second = [free_port() for _ in range(5)]
    assert first != second


def test_a_taken_port_is_skipped(monkeypatch) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        taken = held.getsockname()[1]
        held.listen()
        draws = iter([taken, taken, taken + 1 if taken < 65535 else taken - 1])
        monkeypatch.setattr(transport._PORT_PICKER, "randrange", lambda lo, hi: next(draws))
        assert free_port() != taken


def test_an_ephemeral_range_from_the_lowest_port_leaves_the_pick_to_the_os(monkeypatch) -> None:
    monkeypatch.setattr(transport, "_ephemeral_low", lambda: 1024)
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
    assert port >= 1024


def test_port_zero_endpoints_are_resolved_and_others_kept() -> None:
    out = resolve_endpoints(["tcp/127.0.0.1:0", "tcp/127.0.0.1:7447", "udp/127.0.0.1:0"])
    assert out[1] == "tcp/127.0.0.1:7447"
    assert not out[0].endswith(":0") and not out[2].endswith(":0")
