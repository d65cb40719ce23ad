"""Three robots that share no frame explore a scatter world: each starts at the origin of its
own frame, aligns its teammates' maps by registration over the radio, and the team reaches
95 % coverage with every accepted transform close to the truth and no false merge.

Real processes through the CLI (world server, three agents with KISS-ICP, mapping, the
explorer and the radio), lockstep, the robots starting together but each turned its own
way; the same run with a shared frame gives the exploration time to compare with (printed).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.integration.conftest import REPO

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TARGET = 0.95
TIME_LIMIT_S = 200.0
CONFIG = REPO / "configs" / "own_frames.yaml"  # three robots turned their own ways


def run(tmp_path: Path, *, shared_frame: bool) -> dict[str, Any]:
    """``configs/own_frames.yaml`` (the README's run), with or without the shared frame."""
    name = "shared" if shared_frame else "own"
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(CONFIG)]
    argv += ["--set", f"robots.shared_frame={str(shared_frame).lower()}"]
    argv += ["--set", f"run.name={name}", "--out", str(tmp_path / name)]
    argv += ["--until-coverage", str(TARGET), "--time-limit", str(TIME_LIMIT_S)]
    argv += ["--profile", "training"]
    res = subprocess.run(
        argv, cwd=REPO, capture_output=True, text=True, timeout=3000, start_new_session=True
    )
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    return json.loads((run_dir / "summary.json").read_text())


@pytest.mark.timeout(3600)
def test_three_robots_without_a_shared_frame_align_and_explore(tmp_path: Path) -> None:
    own = run(tmp_path, shared_frame=False)
    shared = run(tmp_path, shared_frame=True)

    # Both explore to the target
    for summary in (own, shared):
        assert summary["coverage"] >= TARGET, summary["coverage"]
        assert summary["exploration_time_s"] is not None

    # Every robot aligned at least one teammate's frame; every transform near the truth
    frames = own["frames"]
    assert frames["shared_frame"] is False and frames["false_merges"] == 0, frames
    for name, comm in own["comm"]["robots"].items():
        assert comm["exchange"]["frames"]["aligned"], (name, comm["exchange"]["frames"])
    for t in frames["transforms"]:
        assert t["max_error_m"] <= 0.2 and t["max_error_deg"] <= 2.0, t
    assert "frames" not in shared or shared["frames"] is None

    # The world scored the agents' own-frame poses in its frame: SLAM error stays small
    for name, robot in own["robots"].items():
        assert robot["slam"]["ate_rmse_m"] < 0.5, (name, robot["slam"])

    print(
        f"\nexploration to {TARGET:.0%}: own frames {own['exploration_time_s']} s, "
        f"shared frame {shared['exploration_time_s']} s; transforms accepted "
        f"{frames['accepted']}, max error {frames['max_error_m']} m / "
        f"{frames['max_error_deg']} deg, first accepted {frames['first_accepted_s']}"
    )
