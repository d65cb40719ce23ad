"""Three robots search a 20 x 20 m building for five victims through the CLI, to the end.

Real processes (the world server with the thermal cameras on the embree caster, three robot
agents with KISS-ICP, mapping, navigation, the frontier explorer and the radio) on Zenoh, in
lockstep, on ``configs/building_30x30.yaml``'s floor at 20 x 20 m (rooms off a hall) with five
victims and the ``training`` profile;
``--until-victims 5`` ends the run when the team has found all five. The test prints the time
to find them all, when the last one reached every robot, the localization errors and the false
detections, for the closing note; collisions are printed, not asserted (the building's
collision work is its own).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration

VICTIMS = 5
TIME_LIMIT_S = 600.0
CONFIG = REPO / "configs" / "building_30x30.yaml"


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_three_robots_find_all_five_victims_in_the_building(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable, "-m", "usar_swarm.apps.cli", "run", str(CONFIG),
            "--set", f"world.victims.count={VICTIMS}",
            "--set", "world.size_m=[20, 20]",
            "--set", "run.startup_timeout_s=900",  # agents compile their kernels under load
            "--until-victims", str(VICTIMS),
            "--time-limit", str(TIME_LIMIT_S),
            "--out", str(tmp_path),
            "--profile", "training",
        ],
        cwd=REPO, capture_output=True, text=True, timeout=7200, start_new_session=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = Path(res.stdout.strip().splitlines()[-1])
    world = json.loads((run_dir / "world.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    v = summary["victims"]
    print(res.stdout[-1500:])
    print(json.dumps({k: x for k, x in v.items() if k != "per_victim"}, indent=1))
    for vid, e in v["per_victim"].items():
        print(vid, e)
    print("collisions", {n: r["collisions_by_kind"] for n, r in summary["robots"].items()})

    # The world holds the five victims it was asked for, and says where
    assert len(world["info"]["victims"]) == VICTIMS
    assert sum(o["kind"] == "victim" for o in world["obstacles"]) == VICTIMS
    # All found, and the run stopped for it
    assert v["count"] == VICTIMS and v["found"] == VICTIMS, v
    assert summary["stop_reason"] == f"{VICTIMS} victims found (the target: {VICTIMS})"
    assert v["time_to_find_all_s"] is not None
    assert v["time_to_find_all_s"] <= summary["sim_time_s"] + 1.0
    for e in v["per_victim"].values():
        # A robot's camera saw it before any list held it (confirmation takes a few frames)
        assert e["first_detected_s"] is not None
        assert e["first_detected_s"] <= e["first_known_s"]
        assert e["error_m"] is not None and e["error_m"] <= 2.0
    # Placed well: the team's estimates lie within half a metre on average
    assert v["localization_error_mean_m"] < 0.6
    assert v["false_detections"] <= 1
    # Each victim's truth position is the body's, so the errors are distances to the truth
    for e in v["per_victim"].values():
        assert math.isclose(
            e["error_m"], math.hypot(e["estimate"][0] - e["x"], e["estimate"][1] - e["y"]),
            abs_tol=2e-4,
        )  # fmt: skip
    assert (run_dir / "team_map.png").stat().st_size > 0
    # The closing note is on the CLI's console (stderr, wrapped); stdout holds the run folder
    assert "victims found 5/5" in " ".join(res.stderr.split())
