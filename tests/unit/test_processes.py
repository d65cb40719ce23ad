"""The world's record of its agents' processes: what the launcher reports, checked before it
is kept; every death and restart is an event."""

from __future__ import annotations

from pathlib import Path

from usar_swarm.base.eventlog import EventLog, read_events
from world_server.processes import ProcessLog


def test_deaths_and_restarts_are_kept_per_robot_and_logged(tmp_path: Path) -> None:
    events = EventLog(tmp_path / "events.jsonl")
    log = ProcessLog(["r1", "r2"], events=events)
    log.joined("r2")
    log.left("r2")
    died = {"robot": "r2", "event": "died", "code": -9, "signal": "SIGKILL"}
    assert log.report(3.25, died) is None
    assert log.report(3.25, {"robot": "r2", "event": "restarted", "code": None}) is None
    log.joined("r2")
    events.close()

    r2 = log.summary()["r2"]
    assert r2 == {
        "joins": 2,
        "leaves": 1,
        "deaths": [{"t": 3.25, "code": -9, "signal": "SIGKILL"}],
        "restarts": 1,
        "given_up": False,
    }
    assert log.summary()["r1"]["deaths"] == []
    kinds = [(e["event"], e["robot"]) for e in read_events(tmp_path / "events.jsonl")]
    assert kinds == [("agent_died", "r2"), ("agent_restarted", "r2")]


def test_a_report_that_does_not_add_up_is_refused_and_not_kept() -> None:
    log = ProcessLog(["r1"])
    bad = [
        {"robot": "r9", "event": "died"},
        {"robot": "r1", "event": "exploded"},
        {"robot": "r1", "event": "died", "code": 2**40},
        {"robot": "r1", "event": "died", "code": True},
        {"robot": "r1", "event": "died", "signal": ["SIGKILL"]},
    ]
    reasons = [log.report(1.0, args) for args in bad]
    assert all(isinstance(r, str) for r in reasons)
    assert log.summary()["r1"]["deaths"] == [] and log.summary()["r1"]["restarts"] == 0
