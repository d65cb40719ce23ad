"""What ``usar-swarm run`` prints about a finished run's summary."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from usar_swarm.apps import cli

SUMMARY = {
    "coverage": 0.97,
    "coverage_target": 0.95,
    "exploration_time_s": 12.5,
    "stop_reason": "duration",
    "robots": {
        f"r{i}": {"distance_m": float(i), "collisions": 0, "explored_share": 0.5}
        for i in (10, 2, 1)
    },
}


@pytest.fixture
def printed(monkeypatch):
    buf = io.StringIO()
    monkeypatch.setattr(cli, "console", Console(file=buf, width=200, highlight=False))
    return buf


def test_a_run_without_a_target_prints_no_target(printed):
    cli._print_outcome(SUMMARY, target=False)
    out = printed.getvalue()
    assert "coverage 97.0%; stop: duration" in out
    assert "target" not in out


def test_a_run_with_a_target_says_when_it_was_reached(printed):
    cli._print_outcome(SUMMARY, target=True)
    assert "coverage 97.0% (target 95% reached at 12.5 s); stop: duration" in printed.getvalue()


def test_robots_are_listed_in_natural_order(printed):
    cli._print_outcome(SUMMARY, target=False, indent="  ")
    lines = [ln.strip() for ln in printed.getvalue().splitlines() if ln.strip().startswith("r")]
    assert [ln.split(":")[0] for ln in lines] == ["r1", "r2", "r10"]
    assert lines[0] == "r1: 1.0 m, collisions 0, explored 50.0%"
