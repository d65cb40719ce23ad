"""Bad values on the command line or in a config: exit code 2 and one line naming the key,
before any process starts."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from usar_swarm.apps.cli import app
from usar_swarm.base.config import ConfigError, load_config

DEMO = Path(__file__).resolve().parents[2] / "configs" / "demo.yaml"


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("run.seed", -1, r"run\.seed: Input should be greater than or equal to 0"),
        ("run.duration_s", float("inf"), r"run\.duration_s: Input should be a finite number"),
        ("run.duration_s", float("nan"), r"run\.duration_s: Input should be a finite number"),
        ("world.file", "/nonexistent/world.json", r"world\.file: no such file"),
        (
            "zenoh.listen",
            ["tcp/127.0.0.1:99999"],
            r"zenoh\.listen\.0: Value error, expected a Zenoh endpoint like tcp/127\.0\.0\.1:7447",
        ),
        ("zenoh.connect", ["localhost"], r"zenoh\.connect\.0: .*expected a Zenoh endpoint"),
        ("world.size_m", [1e6, 1e6], r"world\.size_m: .*each side must be at most 300 m"),
        ("world.size_m", [3, 30], r"world\.size_m: .*each side must be at least 4 m"),
    ],
)
def test_a_bad_value_names_its_key(key, value, message):
    with pytest.raises(ConfigError, match=message):
        load_config(DEMO, overrides={key: value})


def test_good_endpoints_pass():
    cfg = load_config(
        DEMO, overrides={"zenoh.listen": ["tcp/0.0.0.0:7447", "udp/[::1]:7448", "tcp/host-1:0"]}
    )
    assert cfg.zenoh.listen[1] == "udp/[::1]:7448"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "robots.count=[1,2"], "the value is not YAML"),
        (["--set", "=3"], "expected KEY.PATH=VALUE"),
        (["--out", "/proc/no-such-dir/runs"], "run.out_dir (--out): cannot write to"),
        (["--seed", "-1"], "run.seed"),
        (
            [
                "--set",
                "robots.count=30",
                "--set",
                "world.size_m=[6,6]",
                "--set",
                "world.obstacles.density=0",
            ],
            "robots.count: no room for 30 robots",
        ),
    ],
)
def test_the_cli_exits_2_before_anything_starts(args, message, tmp_path):
    result = CliRunner().invoke(app, ["run", str(DEMO), *args])
    assert result.exit_code == 2, result.output
    assert "config error" in result.output
    assert message in result.output
