"""The seed profile through real processes: `usar-swarm experiment` on a tiny matrix of two
radios (connected, whole-run blackout), the grid built from the depth camera alone.

World server and agents in lockstep, 2 robots in a 12 x 12 m world: each agent maps every
depth image it is sent (none dropped), the world's clock carries their sequence numbers, and
the report puts the blackout's time over the connected one's with the team figures.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.integration.conftest import REPO

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_seed_profile_maps_from_the_camera_under_two_radios(tmp_path: Path) -> None:
    (tmp_path / "world12.yaml").write_text(
        yaml.safe_dump({"run": {"name": "w12"}, "world": {"size_m": [12, 12]}})
    )
    path = tmp_path / "radios.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "radios",
                "worlds": {12: {"config": "world12.yaml", "time_limit_s": 240}},
                "robots": [2],
                "starts": ["bottom_left"],
                "profiles": {"seed": {}},
                "overrides": {"run.mode": "lockstep"},
                "variants": {
                    "connected": {"comm.model": "connected"},
                    "blackout": {"scenario.events": [{"kind": "blackout", "t_start_s": 0.0}]},
                },
                "jobs": 2,
                "output": str(tmp_path / "out"),
            }
        )
    )
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "experiment", str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
        start_new_session=True,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    with (tmp_path / "out" / "results.csv").open(newline="") as fh:
        rows = {r["variant"]: r for r in csv.DictReader(fh)}
    assert sorted(rows) == ["blackout", "connected"]
    for variant, row in rows.items():
        assert row["reached"] == "True", (variant, row["stop_reason"])
        assert float(row["distance_m"]) > 0 and float(row["goals_per_robot"]) >= 1
        summary = json.loads((Path(row["run_dir"]) / "summary.json").read_text())
        sim_s = float(summary["sim_time_s"])
        for name, robot in summary["robots"].items():
            slam = robot["agent"]["slam"]
            # 1 Hz images from t = 0: all but at most the last, which came after the last scan
            assert slam["depth_images"] >= int(sim_s) - 1, (variant, name, slam)
            assert robot["agent"]["dropped"] == {} and robot["agent"]["late_scans"] == 0
        config = yaml.safe_load((Path(row["run_dir"]) / "config.yaml").read_text())
        assert config["agent"]["mapping"]["sources"] == ["camera"]
    assert (
        json.loads((Path(rows["blackout"]["run_dir"]) / "summary.json").read_text())["comm"][
            "totals"
        ]["delivered_packets"]
        == 0
    )
    report = (tmp_path / "out" / "report.md").read_text()
    ratio = float(rows["blackout"]["exploration_time_s"]) / float(
        rows["connected"]["exploration_time_s"]
    )
    assert "| `seed/blackout` | 12x12 | 2 |" in report and f"{ratio:.2f}x |" in report
    assert (tmp_path / "out" / "variants.png").is_file()
