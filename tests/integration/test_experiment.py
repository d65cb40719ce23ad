"""`usar-swarm experiment` on a tiny real matrix: two trials at once, resumed, interrupted.

Real processes through the CLI (world servers, robot agents, lockstep, training profile) in a
12 x 12 m world with 2 robots from 2 starts: the results, the report, a rerun that runs
nothing, a rerun after a lost trial that runs exactly that one, and Ctrl-C leaving no process.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration

IDS = ["training-w12-r2-bottom_left-s2", "training-w12-r2-top_right-s2"]


def _experiment(tmp: Path, *, time_limit_s: float = 25.0, target: float = 0.95) -> Path:
    (tmp / "world12.yaml").write_text(
        yaml.safe_dump(
            {
                "run": {"name": "w12"},
                "world": {"size_m": [12, 12], "obstacles": {"density": 0.05}},
            }
        )
    )
    path = tmp / "tiny.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "tiny",
                "worlds": {12: {"config": "world12.yaml", "time_limit_s": time_limit_s}},
                "robots": [2],
                "starts": ["bottom_left", "top_right"],
                "profiles": {"training": {}},
                "seed": {"base": 2},
                "coverage_target": target,
                "overrides": {
                    "run.mode": "lockstep",
                    "run.stop_when_done": target < 1.0,
                    # A trial that must run until stopped maps to 3 m only: with the full 15 m a
                    # 12 m world is wholly known within seconds, and reaching 100 % ends the trial
                    **(
                        {"agent.mapping.max_range_m": 3.0, "agent.mapping.no_return_range_m": 3.0}
                        if target >= 1.0
                        else {}
                    ),
                },
                "reference": {"times_s": {12: {2: 60.0}}},
                "jobs": 2,
                "output": str(tmp / "out"),
            }
        )
    )
    return path


def _cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "experiment", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        start_new_session=True,
    )


def _rows(out: Path) -> list[dict]:
    with (out / "results.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def _procs_mentioning(text: str) -> list[int]:
    """Live processes whose command line names ``text`` (the test's folder)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


def test_tiny_matrix_runs_resumes_and_reports(tmp_path: Path) -> None:
    path = _experiment(tmp_path)
    out = tmp_path / "out"

    res = _cli(str(path))
    assert res.returncode == 0, res.stderr[-3000:]
    rows = _rows(out)
    assert sorted(r["trial_id"] for r in rows) == IDS
    for row in rows:
        summary = json.loads((Path(row["run_dir"]) / "summary.json").read_text())
        assert Path(row["run_dir"]) == out / "trials" / row["trial_id"]
        assert row["start"] in row["trial_id"] and row["robots"] == "2" and row["seed"] == "2"
        config = yaml.safe_load((Path(row["run_dir"]) / "config.yaml").read_text())
        assert config["robots"]["start"] == row["start"] and config["run"]["seed"] == 2
        assert config["sensors"]["lidar"]["horizontal_resolution"] == 450  # training profile
        assert float(row["sim_time_s"]) == pytest.approx(summary["sim_time_s"])
        assert float(row["coverage"]) == pytest.approx(summary["coverage"])
        assert (row["reached"] == "True") == (summary["exploration_time_s"] is not None)
        if row["reached"] == "True":
            assert float(row["exploration_time_s"]) == pytest.approx(summary["exploration_time_s"])
            assert summary["coverage"] >= 0.95
        assert float(row["wall_s"]) > 0 and float(row["sim_time_s"]) <= 25.0 + 0.5
    for name in ("report.md", "figure21.png", "coverage_curves.png", "experiment.yaml"):
        assert (out / name).is_file(), name
    report = (out / "report.md").read_text()
    assert "| 12x12 |" in report and "/ 60.0 = " in report  # ours / theirs = ratio
    assert "wall time of the matrix on this machine" in report
    assert res.stdout.strip().splitlines()[-1].startswith("trials=2/2 ")

    # A rerun runs nothing and leaves the results as they were
    before = (out / "results.csv").read_bytes()
    res = _cli(str(path))
    assert res.returncode == 0, res.stderr[-3000:]
    assert "0 to run" in res.stderr.replace("\n", " ")
    assert (out / "results.csv").read_bytes() == before
    sessions = [json.loads(s) for s in (out / "sessions.jsonl").read_text().splitlines()]
    assert [s["trials_run"] for s in sessions] == [2, 0]
    # Each session names the commit its trials ran on, and which trials they were
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
    ).stdout.strip()
    assert head and all(s["code"].startswith(head) for s in sessions)
    assert sorted(sessions[0]["trial_ids"]) == sorted(IDS) and sessions[1]["trial_ids"] == []
    assert f"code the trials ran on: `{head[:12]}" in (out / "report.md").read_text()

    # A trial killed midway (no row, no summary) is run again, and only that one
    lost = IDS[1]
    kept = [r for r in rows if r["trial_id"] != lost]
    with (out / "results.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(kept)
    (out / "trials" / lost / "summary.json").unlink()
    dry = _cli(str(path), "--dry-run", timeout=60)
    assert f"{IDS[0]}  done" in dry.stdout and f"{lost}  to run" in dry.stdout
    res = _cli(str(path), "--only", "start=top_right")
    assert res.returncode == 0, res.stderr[-3000:]
    assert sorted(r["trial_id"] for r in _rows(out)) == IDS
    assert (out / "trials" / lost / "summary.json").is_file()
    sessions = [json.loads(s) for s in (out / "sessions.jsonl").read_text().splitlines()]
    assert [s["trials_run"] for s in sessions] == [2, 0, 1]


def test_ctrl_c_tears_every_trial_down(tmp_path: Path) -> None:
    path = _experiment(tmp_path, time_limit_s=600.0, target=1.0)  # runs until stopped
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "usar_swarm.apps.cli", "experiment", str(path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        # Wait until both trials' worlds and agents are up
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(_procs_mentioning(str(out))) < 6:
            time.sleep(0.5)
        assert len(_procs_mentioning(str(out))) >= 6, "trials did not start"
        # ... and both worlds are past their start (the runner is polling, not launching)
        while time.monotonic() < deadline and len(list(out.glob("trials/*/events.jsonl"))) < 2:
            time.sleep(0.5)
        time.sleep(3.0)
        os.kill(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr[-3000:]
    assert _procs_mentioning(str(out)) == []
    # Neither trial counts as done: a rerun would run both
    assert not (out / "results.csv").exists() or len(_rows(out)) == 0
    dry = _cli(str(path), "--dry-run", timeout=60)
    assert "2 to run" in dry.stdout
