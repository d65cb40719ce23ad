"""SLAM and mapping in a running team: the world scores each agent's estimate and map."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from robot_agent.mapping.export import load_map_server
from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration


def test_agents_localize_and_map(tmp_path: Path) -> None:
    cfg = {
        "run": {
            "name": "slam",
            "seed": 3,
            "mode": "lockstep",
            "duration_s": 25.0,
            "out_dir": str(tmp_path),
        },
        "world": {"size_m": [16, 16], "obstacles": {"density": 0.06}},
        "robots": {"count": 2, "start": "bottom_left"},
    }
    path = tmp_path / "slam.yaml"
    path.write_text(yaml.safe_dump(cfg))
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        start_new_session=True,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    summary = json.loads((run_dir / "summary.json").read_text())
    for name, robot in summary["robots"].items():
        slam, mp = robot["slam"], robot["map"]
        assert slam["poses"] >= 240, name  # one estimate per scan at 10 Hz
        assert slam["distance_m"] > 3.0, name
        # Drift stays small against the known start (wheel odometry alone drifts ~4 %).
        assert slam["ate_rmse_m"] < 0.15 and slam["ate_pct"] < 3.0, (name, slam)
        assert mp["accuracy"] >= 0.95 and mp["occupied_precision"] >= 0.9, (name, mp)
        assert mp["known_area_m2"] > 60.0, (name, mp)
        # The map_server export reloads to the agent's final map (same known area).
        grid = load_map_server(run_dir / "maps" / f"{name}.yaml")
        layers = np.load(run_dir / "maps" / f"{name}_layers.npz")
        values = grid.as_2d()
        trinary = np.where(values < 0, -1, np.where(values >= 65, 1, 0))
        np.testing.assert_array_equal(trinary, layers["state"])
        assert grid.resolution == pytest.approx(0.1)
