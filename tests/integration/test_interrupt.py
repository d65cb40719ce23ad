"""Ctrl-C as a user presses it: any number of them leaves a complete run folder, no process
behind, and exit code 130."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import yaml

from tests.integration.conftest import REPO, Procs


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def test_three_ctrl_c_a_second_apart_leave_a_complete_run(procs: Procs, tmp_path: Path) -> None:
    cfg = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
    cfg["run"].update(duration_s=120, out_dir=str(tmp_path / "runs"))
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(cfg))
    cli = procs.start("cli", ["-m", "usar_swarm.apps.cli", "run", str(path)])

    # Wait until the run is under way: every agent joined
    deadline = time.monotonic() + 180
    run_dir = None
    while time.monotonic() < deadline and cli.poll() is None:
        dirs = list((tmp_path / "runs").glob("demo-*"))
        events = dirs[0] / "events.jsonl" if dirs else None
        if (
            events is not None
            and events.is_file()
            and events.read_text().count("agent_joined") >= 3
        ):
            run_dir = dirs[0]
            break
        time.sleep(0.5)
    assert run_dir is not None, procs.log("cli")[-3000:]
    time.sleep(2.0)

    # Three Ctrl-C, as a terminal sends them to the CLI's process group
    for _ in range(3):
        os.killpg(cli.pid, signal.SIGINT)
        time.sleep(1.0)
    try:
        code = cli.wait(timeout=120)
    except subprocess.TimeoutExpired:
        code = None
    assert code == 130, procs.log("cli")[-3000:]

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == "ctrl-c"
    for name in ("trajectories.npz", "commands.npz", "world.png", "team_map.png", "config.yaml"):
        assert (run_dir / name).is_file(), name
    assert sorted(p.stem for p in (run_dir / "maps").glob("*.pgm")) == ["r1", "r2", "r3"]
    assert _processes_mentioning(str(run_dir)) == []
