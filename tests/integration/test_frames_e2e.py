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
import yaml

from tests.integration.conftest import REPO

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TARGET = 0.95
TIME_LIMIT_S = 200.0
# Within radio range of each other, each turned its own way
POSES = [[-6.5, -5.0, 0.5], [-5.0, -6.5, 2.4], [-4.5, -4.5, -2.0]]


def run(tmp_path: Path, *, shared_frame: bool) -> dict[str, Any]:
    name = "shared" if shared_frame else "own"
    cfg = {
        "run": {"name": name, "seed": 7, "mode": "lockstep", "out_dir": str(tmp_path / name)},
        "world": {"size_m": [16, 16], "obstacles": {"density": 0.06}},
        # A short mapping range: the first scans see a corner, exploring takes driving
        "sensors": {"lidar": {"horizontal_resolution": 900}},
        "agent": {"mapping": {"max_range_m": 3.0, "no_return_range_m": 3.0}},
        "robots": {
            "count": 3,
            "start": "explicit",
            "poses": POSES,
            "shared_frame": shared_frame,
        },
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(path)]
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
