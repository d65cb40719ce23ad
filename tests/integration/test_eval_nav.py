"""`usar-swarm eval nav`, a tiny real batch: 3 pairs, 1 robot, known map, lockstep."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration


def test_eval_nav_scores_the_legs_of_a_real_run(tmp_path: Path) -> None:
    cfg = yaml.safe_load((REPO / "configs" / "eval_nav.yaml").read_text())
    cfg["run"]["out_dir"] = str(tmp_path)
    cfg["world"]["size_m"] = [20, 20]
    path = tmp_path / "eval_nav.yaml"
    path.write_text(yaml.safe_dump(cfg))
    argv = [
        "-m",
        "usar_swarm.apps.cli",
        "eval",
        "nav",
        str(path),
        "--pairs",
        "3",
        "--mode",
        "known",
        "--robots",
        "1",
        "--seed",
        "3",
    ]
    res = subprocess.run(
        [sys.executable, *argv],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        start_new_session=True,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.strip().splitlines()
    last = re.fullmatch(r"success=(\d\.\d{3}) collisions=(\d+) robot_collisions=(\d+)", lines[-1])
    assert last, lines[-1]

    # The figures are the run's own: legs from the agent's report, contacts from the world
    where = next(line for line in lines if line.startswith("figures: "))
    figures = json.loads(Path(where.removeprefix("figures: ")).read_text())
    (trial,) = figures["trials"]
    run_dir = Path(trial["run_dir"])
    summary = json.loads((run_dir / "summary.json").read_text())
    route = summary["robots"]["r1"]["agent"]["route"]
    assert route["waypoints"] == 3 and len(route["legs"]) == 3
    reached = sum(leg["outcome"] == "reached" for leg in route["legs"])
    assert float(last.group(1)) == pytest.approx(reached / 3, abs=1e-3)
    assert int(last.group(2)) == summary["robots"]["r1"]["collisions_by_kind"]["obstacle"]
    assert int(last.group(3)) == 0  # one robot: nobody to hit
    assert reached >= 2, route["legs"]  # navigation works on a known map
    for leg, mine in zip(route["legs"], trial["legs"], strict=True):
        assert leg["straight_m"] == pytest.approx(mine["straight_m"], abs=0.5)  # from its start
        assert 8.0 - 0.5 <= leg["straight_m"]
    assert route["nav_ms"]["plans"] >= 3 and route["nav_ms"]["local_steps"] > 50
    # Known-map mode: the agent was handed the truth map as its prior
    effective = yaml.safe_load((run_dir / "config.yaml").read_text())
    prior = Path(effective["agent"]["mapping"]["prior_map"])
    assert prior.is_file() and prior.with_suffix(".pgm").is_file()
