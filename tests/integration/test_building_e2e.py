"""Three robots explore the 30 x 30 m building to 95 % through the CLI, with and without radio.

Real processes (the world server, three robot agents with KISS-ICP, mapping, navigation, the
frontier explorer and the radio) on Zenoh, in lockstep, on ``configs/building_30x30.yaml`` with
the ``training`` profile.
The second run blacks the radio out for the whole run (a scenario event from t = 0). Both must
reach the target with no collision; the test prints both exploration times, each robot's goal
decisions and the share of link time the blackout cost, for the closing note.

A density the generator cannot meet fails before any process starts, with exit code 2 and the
key named.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration

TARGET = 0.95
TIME_LIMIT_S = 900.0
CONFIG = REPO / "configs" / "building_30x30.yaml"


def _run(config: Path, tmp_path: Path) -> dict:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "usar_swarm.apps.cli",
            "run",
            str(config),
            "--until-coverage",
            str(TARGET),
            "--time-limit",
            str(TIME_LIMIT_S),
            "--out",
            str(tmp_path),
            "--profile",
            "training",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=7200,
        start_new_session=True,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    # The printout says what the world holds (on the console: stderr, wrapped)
    assert "world building 30 x 30 m" in " ".join(res.stderr.split())
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    world = json.loads((run_dir / "world.json").read_text())
    assert world["info"]["kind"] == "building" and world["info"]["building"]["doors"] > 10
    return json.loads((run_dir / "summary.json").read_text())


def _connected_s(summary: dict) -> float:
    return sum(p["connected_s"] for p in summary["comm"]["pairs"].values())


@pytest.mark.slow
@pytest.mark.timeout(7200)  # two runs of minutes of wall time each: not the default 300 s
def test_three_robots_explore_the_building_with_and_without_radio(tmp_path: Path) -> None:
    radio = _run(CONFIG, tmp_path / "radio")
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["run"]["name"] = "building30_blackout"
    cfg["scenario"] = {"events": [{"kind": "blackout", "t_start_s": 0.0}]}
    dark_cfg = tmp_path / "blackout.yaml"
    dark_cfg.write_text(yaml.safe_dump(cfg))
    dark = _run(dark_cfg, tmp_path / "dark")

    for summary in (radio, dark):
        assert summary["exploration_time_s"] is not None, summary["coverage"]
        assert summary["coverage"] >= TARGET
        assert all(r["collisions"] == 0 for r in summary["robots"].values())
    assert _connected_s(radio) > 0.0 and _connected_s(dark) == 0.0
    print(
        f"\nexploration time: radio {radio['exploration_time_s']:.1f} s, "
        f"blackout {dark['exploration_time_s']:.1f} s "
        f"(ratio {dark['exploration_time_s'] / radio['exploration_time_s']:.2f})"
    )
    for label, summary in (("radio", radio), ("blackout", dark)):
        goals = {n: r["agent"]["explore"]["goals_issued"] for n, r in summary["robots"].items()}
        print(f"goal decisions ({label}): {goals}")


def test_a_density_that_cannot_be_met_fails_before_anything_starts(tmp_path: Path) -> None:
    cfg = {
        "run": {"name": "dense", "out_dir": str(tmp_path)},
        "world": {"size_m": [12, 12], "obstacles": {"density": 0.35}},
    }
    path = tmp_path / "dense.yaml"
    path.write_text(yaml.safe_dump(cfg))
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        start_new_session=True,
    )
    assert res.returncode == 2, (res.stdout[-2000:], res.stderr[-2000:])
    assert "world.obstacles.density: requested 0.35, achievable 0." in res.stderr
    assert not any(tmp_path.glob("dense-*"))  # no run folder: nothing started
