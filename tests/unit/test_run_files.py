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


def _incomplete_run(tmp: Path, *, present: list[str], missing: list[str]) -> Path:
    import json

    import numpy as np

    track = np.column_stack([np.arange(5) * 0.1, np.zeros((5, 6))])
    np.savez(tmp / "trajectories.npz", r1=track)
    (tmp / "events.jsonl").write_text('{"t": 0.0, "wall": 0.1, "event": "start"}\n')
    summary = {
        "summary_version": 1,
        "world": "w0",
        "seed": 0,
        "mode": "lockstep",
        "stop_reason": "the world server died (SIGKILL)",
        "incomplete": {
            "reason": "the world server died (SIGKILL)",
            "world_exit_code": -9,
            "missing": missing,
            "present": present,
        },
        "last_stats": None,
        "exit_codes": {"world": -9, "r1": 5},
        "restarts": {"r1": 0},
    }
    (tmp / "summary.json").write_text(json.dumps(summary))
    return tmp


def test_a_folder_that_lost_its_world_checks_against_what_its_summary_says(tmp_path):
    from usar_swarm.base.run_files import check_run_folder

    ok = _incomplete_run(
        tmp_path, present=["trajectories.npz", "events.jsonl"], missing=["world.png"]
    )
    assert check_run_folder(ok) == []
    (tmp_path / "world.png").write_bytes(b"")
    (tmp_path / "events.jsonl").unlink()
    assert check_run_folder(ok) == [
        "events.jsonl: listed as present, missing",
        "world.png: listed as missing, present",
    ]
