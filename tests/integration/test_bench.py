"""`usar-swarm bench --quick` as a user runs it: the whole bench end to end, real runs included.

Only the output's shape and the backends' agreement are checked, never a timing: the machine is
shared, so speed is printed by the bench, not asserted here.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.integration.conftest import REPO

LAST_LINE = re.compile(
    r"^rays_per_core=(?P<rays>\S+) rtf_full6=(?P<full6>\S+) rtf_training4=(?P<training4>\S+)$"
)


def test_bench_quick_prints_its_figures(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.cli", "bench", "--quick", "--out", str(tmp_path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,  # a hang guard only: about a minute on an idle 2-core machine
    )
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.strip().splitlines()
    match = LAST_LINE.match(lines[-1])
    assert match, f"last line is {lines[-1]!r}"
    for key, text in match.groupdict().items():
        value = float(text)
        assert math.isfinite(value) and value > 0, f"{key}={text}"
    agreement = re.search(r"agreement=([0-9.]+)", res.stdout)
    assert agreement, "no agreement figure printed"
    assert float(agreement.group(1)) >= 0.999
    # The depth camera row: the seed profile's 320 x 180 image on every robot, finite rates
    camera = re.search(r"320 x 180 \S\s+6 \S\s+([0-9.]+) \S\s+([0-9.]+) \S", res.stdout)
    assert camera, "no depth camera row printed"
    assert float(camera.group(1)) > 0 and float(camera.group(2)) > 0
    # Both real runs left a run folder with a summary (the team part really ran)
    summaries = sorted(tmp_path.glob("bench-*/summary.json"))
    assert [p.parent.name.split("-")[1] for p in summaries] == ["full6", "training4"]


def test_profiles_lay_over_the_file_and_under_overrides(tmp_path: Path) -> None:
    from usar_swarm.base.config.profiles import load_config_with_profile

    cfg = tmp_path / "run.yaml"
    cfg.write_text("sensors:\n  lidar:\n    rate_hz: 20\n    range_noise_std_m: 0.05\n")
    plain = load_config_with_profile(cfg)
    assert plain.sensors.lidar.rate_hz == 20
    training = load_config_with_profile(
        cfg, profile="training", overrides={"agent.map_rate_hz": 2.0}
    )
    assert training.sensors.lidar.rate_hz == 5.0  # the profile wins over the file
    assert training.sensors.lidar.range_noise_std_m == 0.05  # what it does not set stays
    assert training.agent.map_rate_hz == 2.0  # explicit overrides win over the profile
    assert training.run.control_dt_s == training.agent.nav.control_dt_s == 0.2
    full = load_config_with_profile(cfg, profile="full")
    assert (full.sensors.lidar.rings, full.sensors.lidar.horizontal_resolution) == (16, 1800)
    assert full.sensors.lidar.rate_hz == 10.0


def test_profile_errors_name_the_profile(tmp_path: Path) -> None:
    from usar_swarm.base.config import ConfigError
    from usar_swarm.base.config.profiles import load_config_with_profile

    typo = r"unknown profile 'trainig' \(did you mean 'training'\?\)"
    with pytest.raises(ConfigError, match=typo):
        load_config_with_profile(None, profile="trainig")
    bad = tmp_path / "bad.yaml"
    bad.write_text("sensors:\n  lidar:\n    ringz: 8\n")
    with pytest.raises(
        ConfigError,
        match=r"bad.yaml: sensors.lidar.ringz: unknown key "
        r"\(did you mean 'rings'\?\)",
    ):
        load_config_with_profile(None, profile=bad)
