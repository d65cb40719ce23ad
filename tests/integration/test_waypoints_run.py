"""``usar-swarm run CONFIG --waypoints FILE``: every robot visits its waypoints, in order.

Real processes through the CLI (world server, two agents with SLAM, mapping and navigation),
lockstep, a 12 x 12 m world without clutter; the waypoint file is in the seed's format
(§4.3.3: a robot name, then ``x y z roll pitch yaw hold_s`` lines).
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
from usar_swarm.base.waypoints import load_waypoints

pytestmark = pytest.mark.integration

WAYPOINTS = """\
# two robots, three waypoints each (x y z roll pitch yaw hold_s); the robots start at
# (-3.5, -3.5) and (-2.3, -3.5), so r1 takes the left lane and r2 the right one
r1
-4.0 -2.0 0 0 0 nan 0
-2.5 0.0 0 0 0 nan 1
-1.0 2.0 0 0 0 1.57 0
r2
-1.0 -4.0 0 0 0 nan 0
0.5 -2.5 0 0 0 nan 1
2.0 -1.0 0 0 0 nan 0
"""


def test_waypoint_file_run_reaches_every_waypoint_in_order(tmp_path: Path) -> None:
    cfg = {
        "run": {"name": "wp", "seed": 4, "mode": "lockstep", "out_dir": str(tmp_path)},
        "world": {"size_m": [12, 12], "obstacles": {"density": 0.0}},
        "robots": {"count": 2, "start": "bottom_left"},
        "sensors": {"lidar": {"horizontal_resolution": 900}},
    }
    path = tmp_path / "wp.yaml"
    path.write_text(yaml.safe_dump(cfg))
    wp_file = tmp_path / "route.txt"
    wp_file.write_text(WAYPOINTS)
    routes = load_waypoints(wp_file)
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(path),
         "--waypoints", str(wp_file), "--duration", "50"],
        cwd=REPO, capture_output=True, text=True, timeout=600, start_new_session=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    summary = json.loads((run_dir / "summary.json").read_text())
    traj = np.load(run_dir / "trajectories.npz")

    for robot, wps in routes.items():
        route = summary["robots"][robot]["agent"]["route"]
        # The agent's own account: every waypoint visited, each reached
        assert route["waypoints"] == len(wps) == 3
        assert route["visited"] == 3 and route["outcomes"] == ["reached"] * 3, route
        # Ground truth: the robot came within the goal tolerance of each waypoint, in order
        xy = _truth_xy(traj, robot)
        first = []
        for w in wps:
            d = np.hypot(xy[:, 0] - w.x, xy[:, 1] - w.y)
            assert d.min() < 0.6, (robot, w, d.min())
            first.append(int(np.argmax(d < 0.6)))
        assert first == sorted(first) and len(set(first)) == 3, (robot, first)


def _truth_xy(traj: np.lib.npyio.NpzFile, robot: str) -> np.ndarray:
    """Ground-truth (x, y) of one robot: trajectories.npz rows are (t, x, y, yaw, ...)."""
    return np.asarray(traj[robot])[:, 1:3]
