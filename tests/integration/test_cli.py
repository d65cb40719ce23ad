"""The CLI as a user runs it: a bad config stops everything before anything starts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.integration.conftest import REPO


def test_bad_config_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"run:\n  out_dir: {tmp_path / 'runs'}\nrobots:\n  cuont: 3\n")
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(cfg)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert "bad.yaml: robots.cuont: unknown key (did you mean 'count'?)" in res.stderr
    assert not (tmp_path / "runs").exists()


def test_agent_alone_reports_a_missing_world() -> None:
    """An agent started by hand with no world to reach exits with a clear error, not a hang."""
    from usar_swarm.base.transport import free_port

    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "robot_agent",
            "--world",
            "nowhere",
            "--robot",
            "r1",
            "--connect",
            f"tcp/127.0.0.1:{free_port()}",
            "--startup-timeout",
            "3",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 3
    assert "world 'nowhere' did not answer its config query in 3.0 s" in res.stderr
