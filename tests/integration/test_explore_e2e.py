"""Two robots explore a small world with the default behaviour until the coverage target.

Real processes through the CLI: the world server, two robot agents (KISS-ICP, mapping,
navigation, the frontier explorer, the radio), lockstep. The mapper's range is cut to 3 m so
that the first scans see only about a third of the world: reaching 90 % takes driving to
frontiers, which is what the test is about.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration

TARGET = 0.9
TIME_LIMIT_S = 90.0


def test_two_robots_explore_until_the_coverage_target(tmp_path: Path) -> None:
    cfg = {
        "run": {"name": "explore", "seed": 3, "mode": "lockstep", "out_dir": str(tmp_path)},
        "world": {"size_m": [10, 10], "obstacles": {"density": 0.05}},
        "robots": {"count": 2, "start": "bottom_left"},
        "sensors": {"lidar": {"horizontal_resolution": 900}},
        "agent": {"mapping": {"max_range_m": 3.0, "no_return_range_m": 3.0}},
    }
    path = tmp_path / "explore.yaml"
    path.write_text(yaml.safe_dump(cfg))
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "usar_swarm.apps.cli",
            "run",
            str(path),
            "--until-coverage",
            str(TARGET),
            "--time-limit",
            str(TIME_LIMIT_S),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=400,
        start_new_session=True,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    summary = json.loads((run_dir / "summary.json").read_text())

    # The target was reached before the time limit, and the world stopped there
    assert summary["coverage"] >= TARGET, summary["coverage"]
    t = summary["exploration_time_s"]
    assert t is not None and 0 < t < TIME_LIMIT_S
    assert summary["stop_reason"].startswith("coverage"), summary["stop_reason"]
    assert summary["sim_time_s"] == pytest.approx(t, abs=0.2)

    # The curve: one sample per sim second, monotone, from a partial first view to the target
    curve = np.array(summary["coverage_curve"])
    assert curve.shape[1] == 2 and len(curve) >= 3
    assert np.all(np.diff(curve[:, 0]) >= 0) and np.all(np.diff(curve[:, 1]) >= 0)
    assert curve[0, 1] < 0.6, curve[0]  # the first scans do not see the world
    assert curve[-1, 1] == pytest.approx(summary["coverage"])
    assert summary["reachable_area_m2"] > 50

    # Per robot: moved, explored a share, ran the explorer
    for name, robot in summary["robots"].items():
        assert robot["distance_m"] > 1.0, name
        assert 0 < robot["explored_share"] <= summary["coverage"] + 1e-9, name
        explore = robot["agent"]["explore"]
        assert explore["goals_issued"] >= 1 and explore["plans"] >= 1, (name, explore)

    # Pictures
    for picture in ("coverage.png", "team_map.png", "world.png"):
        assert (run_dir / picture).stat().st_size > 10_000, picture
