"""Three robots that share no frame explore a scatter world and a building: each starts at the
origin of its own frame, aligns its teammates' maps by registration over the radio, and the
team reaches 95 % coverage with every accepted transform close to the truth and no false merge.

Real processes through the CLI (world server, three agents with KISS-ICP, mapping, the
explorer and the radio), lockstep, the ``training`` profile; the same run with a shared frame
gives the exploration time to compare with (printed, with every accepted transform's error
and when it was accepted). In the scatter world the robots start together but each turned its
own way; in the building (``configs/building_30x30.yaml``) they start in its corner, where
corridors and rooms of one size make look-alike matches that verification must refuse.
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
SCATTER = REPO / "configs" / "own_frames.yaml"  # three robots turned their own ways
BUILDING = REPO / "configs" / "building_30x30.yaml"


def run(tmp_path: Path, config: Path, *, shared_frame: bool, time_limit_s: float) -> dict[str, Any]:
    """``config`` with or without the shared frame, to the target or the time limit."""
    name = "shared" if shared_frame else "own"
    argv = [sys.executable, "-m", "usar_swarm.apps.cli", "run", str(config)]
    argv += ["--set", f"robots.shared_frame={str(shared_frame).lower()}"]
    argv += ["--set", f"run.name={name}", "--out", str(tmp_path / name)]
    argv += ["--until-coverage", str(TARGET), "--time-limit", str(time_limit_s)]
    argv += ["--profile", "training"]
    res = subprocess.run(
        argv, cwd=REPO, capture_output=True, text=True, timeout=7200, start_new_session=True
    )
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    return json.loads((run_dir / "summary.json").read_text())


def check_aligned(own: dict[str, Any]) -> None:
    """Every robot aligned a teammate's frame; every accepted transform near the truth."""
    frames = own["frames"]
    assert frames["shared_frame"] is False and frames["false_merges"] == 0, frames
    for name, comm in own["comm"]["robots"].items():
        assert comm["exchange"]["frames"]["aligned"], (name, comm["exchange"]["frames"])
    assert frames["transforms"], frames
    for t in frames["transforms"]:
        assert t["max_error_m"] <= 0.2 and t["max_error_deg"] <= 2.0, t


def report(label: str, own: dict[str, Any], shared: dict[str, Any]) -> None:
    frames = own["frames"]
    print(
        f"\n{label}: exploration to {TARGET:.0%}: own frames {own['exploration_time_s']} s "
        f"(coverage {own['coverage']}), shared frame {shared['exploration_time_s']} s "
        f"(coverage {shared['coverage']}); transforms accepted "
        f"{frames['accepted']}, max error {frames['max_error_m']} m / "
        f"{frames['max_error_deg']} deg, first accepted {frames['first_accepted_s']}"
    )
    for t in frames["transforms"]:
        print(
            f"  {t['robot']} holds T_{t['a']}_{t['b']}: accepted at {t['accepted_at_s']} s, "
            f"error {t['max_error_m']} m / {t['max_error_deg']} deg (max over "
            f"{t['reports']} reports), confidence {t['confidence']}"
        )
    for name, comm in sorted(own["comm"]["robots"].items()):
        print(f"  {name} registrations: {comm['exchange']['frames']['counts']}")


@pytest.mark.timeout(3600)
def test_three_robots_without_a_shared_frame_align_and_explore(tmp_path: Path) -> None:
    own = run(tmp_path, SCATTER, shared_frame=False, time_limit_s=200.0)
    shared = run(tmp_path, SCATTER, shared_frame=True, time_limit_s=200.0)

    # Both explore to the target
    for summary in (own, shared):
        assert summary["coverage"] >= TARGET, summary["coverage"]
        assert summary["exploration_time_s"] is not None
    check_aligned(own)
    assert "frames" not in shared or shared["frames"] is None
    # The world scored the agents' own-frame poses in its frame: SLAM error stays small
    for name, robot in own["robots"].items():
        assert robot["slam"]["ate_rmse_m"] < 0.5, (name, robot["slam"])
    report("scatter", own, shared)


@pytest.mark.timeout(7200)
def test_three_robots_without_a_shared_frame_align_and_explore_the_building(
    tmp_path: Path,
) -> None:
    own = run(tmp_path, BUILDING, shared_frame=False, time_limit_s=900.0)
    shared = run(tmp_path, BUILDING, shared_frame=True, time_limit_s=900.0)

    # The frames first: a run that falls short of the target still says how they did
    report("building", own, shared)
    check_aligned(own)
    for summary in (own, shared):
        assert all(r["collisions"] == 0 for r in summary["robots"].values())
        assert summary["coverage"] >= TARGET, summary["coverage"]
        assert summary["exploration_time_s"] is not None
