"""A real run's folder matches the documented schema, and a copy of it replays.

One lockstep run through the CLI with a scenario file (3 robots, a partition and a blackout),
checked with ``usar_swarm.base.run_files.check_run_folder``. Then its ``config.yaml`` is
copied to another folder, the scenario file is deleted, and ``usar-swarm run`` of the copy
gives the same ground-truth trajectories.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO
from usar_swarm.base.run_files import SUMMARY_VERSION, check_run_folder

pytestmark = pytest.mark.integration


def run_cli(config: Path, *extra: str) -> Path:
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(config), *extra],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=500,
        start_new_session=True,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return Path(res.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def first_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("results")
    (tmp / "cuts.yaml").write_text(
        yaml.safe_dump(
            {
                "events": [
                    {"kind": "partition", "t_start_s": 1.0, "t_end_s": 3.0, "groups": [["r1"]]},
                    {"kind": "blackout", "t_start_s": 4.0, "t_end_s": 5.0},
                ]
            }
        )
    )
    cfg = {
        "run": {
            "name": "schema",
            "seed": 5,
            "mode": "lockstep",
            "duration_s": 6.0,
            "out_dir": str(tmp / "runs"),
        },
        "world": {"size_m": [10, 10], "obstacles": {"density": 0.05}},
        "robots": {"count": 3},
        "sensors": {"lidar": {"horizontal_resolution": 450}},
        "comm": {"exchange_rate_hz": 2.0},
        "scenario": {"file": "cuts.yaml"},
    }
    (tmp / "run.yaml").write_text(yaml.safe_dump(cfg))
    return run_cli(tmp / "run.yaml")


def test_a_real_run_folder_matches_the_schema(first_run: Path) -> None:
    assert check_run_folder(first_run) == []
    summary = json.loads((first_run / "summary.json").read_text())
    assert summary["summary_version"] == SUMMARY_VERSION
    assert sorted(summary["resets"]) == ["accepted", "done", "rejected"]
    # The scenario ran from the events the config holds
    kinds = [e["kind"] for e in summary["comm"]["events"]]
    assert kinds == ["partition", "blackout"]
    assert summary["comm"]["totals"]["scenario_dropped_packets"] > 0


def test_a_copied_run_folder_replays_with_the_same_trajectories(
    first_run: Path, tmp_path: Path
) -> None:
    # The scenario file is gone; the copy holds the events and a fresh out_dir
    (first_run.parent.parent / "cuts.yaml").unlink()
    copy = tmp_path / "copied"
    copy.mkdir()
    shutil.copy(first_run / "config.yaml", copy / "config.yaml")
    replay = run_cli(copy / "config.yaml", "--out", str(tmp_path / "replays"))
    assert check_run_folder(replay) == []
    first = np.load(first_run / "trajectories.npz")
    again = np.load(replay / "trajectories.npz")
    assert sorted(first.files) == sorted(again.files) == ["r1", "r2", "r3"]
    for name in first.files:
        np.testing.assert_array_equal(first[name], again[name], err_msg=name)
    a = json.loads((first_run / "summary.json").read_text())["comm"]["totals"]
    b = json.loads((replay / "summary.json").read_text())["comm"]["totals"]
    assert a == b
