"""The run-folder schema knows every record the processes write."""

from __future__ import annotations

import re
from pathlib import Path

from usar_swarm.base.run_files import EVENT_KINDS, RADIO_RECORDS

REPO = Path(__file__).resolve().parents[2]


def written_event_kinds() -> set[str]:
    """Event kinds the world server's code writes: ``events.add(<t>, "<kind>", ...)``."""
    kinds: set[str] = set()
    for path in (REPO / "world_server").rglob("*.py"):
        text = path.read_text()
        kinds |= set(re.findall(r'events\.add\(\s*[^,()]+(?:\([^()]*\))?,\s*"(\w+)"', text))
    return kinds


def test_every_event_kind_the_world_writes_is_documented():
    written = written_event_kinds()
    assert len(written) >= 20  # the pattern still finds the calls
    assert written - set(EVENT_KINDS) == set()


def test_every_radio_record_the_agent_writes_is_documented():
    text = (REPO / "robot_agent" / "radio_node.py").read_text()
    written = set(re.findall(r'ev="(\w+)"', text))
    assert written == set(RADIO_RECORDS)
