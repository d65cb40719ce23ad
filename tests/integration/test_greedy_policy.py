"""examples/greedy_policy.py as its own process drives a team to the coverage target.

The world is launched by ``usar-swarm run`` (behaviour ``policy``, lockstep); the example
attaches over Zenoh to the router endpoint and answers every decision request. The mapper's
range is cut to 3 m so that coverage takes several macro actions per robot.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml

from tests.integration.conftest import REPO, Procs
from usar_swarm.base.run_files import check_run_folder
from usar_swarm.base.transport import free_port

pytestmark = pytest.mark.integration

TARGET = 0.9


def test_greedy_example_explores_a_world_it_attached_to(procs: Procs, tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = yaml.safe_load((REPO / "configs" / "policy_12x12.yaml").read_text())
    cfg["run"].update(out_dir=str(tmp_path / "runs"), seed=5)
    cfg["zenoh"] = {"listen": [endpoint]}
    cfg["agent"]["mapping"] = {"max_range_m": 3.0, "no_return_range_m": 3.0}
    path = tmp_path / "policy.yaml"
    path.write_text(yaml.safe_dump(cfg))

    run = procs.start(
        "run",
        [
            "-m",
            "usar_swarm.apps.cli",
            "run",
            str(path),
            "--until-coverage",
            str(TARGET),
            "--time-limit",
            "150",
        ],
    )
    deadline = time.monotonic() + 120
    logins: list[Path] = []
    while not logins and time.monotonic() < deadline:
        time.sleep(0.5)
        logins = list((tmp_path / "runs").glob("*/credentials/policy.json"))
    policy = procs.start(
        "greedy",
        [str(REPO / "examples" / "greedy_policy.py"), "--connect", endpoint, "--world", "w0"]
        + ["--credentials", str(logins[0])],  # the run takes logins: the policy's own
    )
    codes = procs.wait_all(timeout_s=600)
    assert codes == {"run": 0, "greedy": 0}, procs.log("run")[-3000:]
    assert run.returncode == 0 and policy.returncode == 0

    run_dir = Path(procs.log("run").strip().splitlines()[-1])
    assert check_run_folder(run_dir) == []
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["coverage"] >= TARGET and summary["stop_reason"].startswith("coverage")
    decisions = 0
    for name, robot in summary["robots"].items():
        pol = robot["agent"]["policy"]
        assert pol["stale_goals"] == 0 and pol["decision_timeouts"] == 0, (name, pol)
        assert pol["reasons"]["start"] == 1
        decisions += pol["decisions"]
    # The example answered every request, and the team needed more than its first goals
    answered = procs.log("greedy").count(" #")
    assert answered == decisions > len(summary["robots"])
    print(
        f"coverage {summary['coverage']:.3f} at {summary['exploration_time_s']} s sim, "
        f"{decisions} decisions, wall {summary['wall_time_s']:.0f} s"
    )
