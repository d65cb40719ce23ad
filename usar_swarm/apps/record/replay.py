"""``usar-swarm replay FILE.mcap``: republish a recording on Zenoh as if the run were live.

Messages go out in the order they arrived, each on its recorded key with its payload bytes
unchanged, paced by their sim time (``log_time``) at ``rate`` × real time (0: as fast as the
subscribers take them). Publishers are reliable and block, so no subscriber on the network
misses one. The recorded world config is answered on ``usar/<w>/config``, as the world would,
so a viewer can draw the world. Before the first message the replay waits (at most
``wait_s``) for a subscriber to match its first key.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from usar_swarm.apps.record.mcapfile import META, read_metadata, read_records
from usar_swarm.apps.record.timeline import MonotonicSim
from usar_swarm.base import keys
from usar_swarm.base.transport import reliable


@dataclass
class ReplayStats:
    published: int = 0
    skipped: int = 0
    by_key: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0


def _wait_matching(pub: zenoh.Publisher, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        # zenoh's stub says bool; the object has ``matching``
        if pub.matching_status.matching:  # type: ignore[attr-defined]
            return True
        time.sleep(0.02)
    return False


def replay(
    session: zenoh.Session,
    path: Path,
    *,
    rate: float = 1.0,
    start_s: float = 0.0,
    wait_s: float = 10.0,
    should_stop: Callable[[], bool] = lambda: False,
) -> ReplayStats:
    """Publish the recording at ``path``; messages before sim time ``start_s`` are skipped
    (in the first episode that reaches it)."""
    if rate < 0:
        raise ValueError(f"rate must be >= 0, got {rate}")
    meta = read_metadata(path).get(META, {})
    world, config = meta.get("world"), meta.get("config", "")
    queryable = None
    if world and config:
        answer = config.encode()

        def on_query(query: zenoh.Query) -> None:
            query.reply(keys.config(world), answer)

        queryable = session.declare_queryable(keys.config(world), on_query)
    stats = ReplayStats()
    pubs: dict[str, zenoh.Publisher] = {}
    started = False
    t0_wall = time.monotonic()
    timeline = MonotonicSim()
    t0 = 0.0  # the time line's value at the first message published
    try:
        for rec in read_records(path):
            if should_stop():
                break
            sim = rec.sim_ns / 1e9
            t = timeline.at(sim)
            if not started:
                if sim < start_s:
                    stats.skipped += 1
                    continue
                started = True
                t0 = t
            pub = pubs.get(rec.key)
            if pub is None:
                pub = pubs[rec.key] = reliable(session, rec.key)
                if stats.published == 0 and wait_s > 0:
                    _wait_matching(pub, wait_s)
                    t0_wall = time.monotonic()
            if rate > 0:
                due = t0_wall + (t - t0) / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            pub.put(rec.data)
            stats.published += 1
            stats.by_key[rec.key] = stats.by_key.get(rec.key, 0) + 1
    finally:
        stats.wall_s = time.monotonic() - t0_wall
        for pub in pubs.values():
            pub.undeclare()
        if queryable is not None:
            queryable.undeclare()
    return stats
