"""docs/protocol.md is the authority on what crosses Zenoh: it names every message type the
codec knows, every field of each, and every key the key module builds."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

import robot_agent.exchange.payloads  # noqa: F401  (registers map_delta, peer_beacon)
import usar_swarm.base.messages  # noqa: F401
from usar_swarm.base import keys
from usar_swarm.base.codec import _REGISTRY

PROTOCOL = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
# Fields every message of an episode carries, described once for all of them
COMMON_FIELDS = {"episode"}


def schema_entries() -> dict[str, str]:
    """Message name -> its entry in the Schemas section (a '- `name`:' item or a '### `name`'
    subsection, up to the next one)."""
    text = PROTOCOL.read_text()
    section = text.split("\n## Schemas", 1)[1].split("\n## ", 1)[0]
    starts = list(re.finditer(r"^(?:- |### )`(\w+)`", section, flags=re.M))
    return {
        m.group(1): section[m.start() : (starts[k + 1].start() if k + 1 < len(starts) else None)]
        for k, m in enumerate(starts)
    }


@pytest.mark.parametrize("name", sorted(_REGISTRY))
def test_every_message_and_field_is_in_the_protocol(name):
    entries = schema_entries()
    assert name in entries, f"protocol.md has no schema for '{name}'"
    fields = {f.name for f in dataclasses.fields(_REGISTRY[name])} - COMMON_FIELDS
    missing = sorted(f for f in fields if f"`{f}`" not in entries[name])
    assert missing == [], f"{name}: fields not in protocol.md: {missing}"


def key_table() -> str:
    text = PROTOCOL.read_text()
    return text.split("\n## Keys", 1)[1].split("\n## ", 1)[0]


def test_every_key_is_in_the_key_table():
    table = key_table()
    w, r = "<w>", "<r>"
    built = [
        keys.config(w),
        keys.clock(w),
        *(
            keys.robot(w, r, t)
            for t in ("scan", "odom", "imu", "camera/stereo", "cmd_vel", "teleop", "status")
        ),
        *(keys.robot(w, r, t) for t in ("start", "last_map", "pose", "map", "comm_stats")),
        keys.world_alive(w),
        keys.ctl(w, "process"),
        keys.policy_obs(w, r),
        keys.policy_goal(w, r),
        keys.alive(w, r),
        keys.truth(w, "poses"),
        keys.metrics(w),
        keys.ctl(w, "stop"),
        keys.ctl(w, "inject"),
        keys.ctl(w, "reset"),
        keys.comm_links(w),
        keys.radio(w, "<src>", "<kind>/<dst>"),
        keys.robot(w, r, "thermal"),
        keys.robot(w, r, "victims"),
    ]
    missing = [k for k in built if f"| `{k}` |" not in table]
    assert missing == []


def test_no_key_is_called_reserved_or_coming():
    text = PROTOCOL.read_text().lower()
    assert "reserved for" not in text and "coming issues" not in text
