"""The generated reference documents match the code they are generated from."""

from __future__ import annotations

import subprocess
import sys

from usar_swarm.apps.docgen import (
    COMMAND,
    CONFIG_DOC,
    render_config_reference,
    sections,
    undocumented_fields,
    unit_of,
    write_or_check,
)
from usar_swarm.base.config import Config
from usar_swarm.base.config.profiles import flatten


def test_docs_config_md_is_current():
    current = CONFIG_DOC.read_text() if CONFIG_DOC.is_file() else ""
    assert current == render_config_reference(), f"docs/config.md is stale: run `{COMMAND}`"


def test_every_config_key_has_a_meaning():
    assert undocumented_fields() == []


def test_the_reference_has_a_row_for_every_key_of_every_section():
    text = render_config_reference()
    blocks = {b.split("`", 1)[0]: b for b in text.split("\n## `")[1:]}
    for section in sections():
        block = blocks[section.path]
        for key in section.model.model_fields:
            assert f"\n| `{key}` |" in block, f"{section.path}.{key} has no row"


def test_every_default_leaf_of_a_default_config_is_in_the_reference():
    text = render_config_reference()
    for dotted in flatten(Config().model_dump(mode="json")):
        *parents, key = dotted.split(".")
        if parents and parents[-1] in ("kinds", "waypoints"):  # dict entries, not keys
            continue
        assert f"## `{'.'.join(parents)}`" in text, dotted
        assert f"| `{key}` |" in text, dotted


def test_profile_overrides_and_defaults_are_in_the_row():
    rows = [r for r in render_config_reference().splitlines() if r.startswith("| `physics_dt_s`")]
    assert rows == [
        "| `physics_dt_s` | float | s | `0.005` | &gt; 0, ≤ 0.05 | training: `0.02` "
        "| physics step (sim s) |"
    ]


def test_policy_defaults_the_policy_docs_refer_to_are_stated():
    block = render_config_reference().split("## `agent.policy`", 1)[1].split("\n## ", 1)[0]
    for key, default in [
        ("idle_hold_s", "2.0"),
        ("teammate_radius_m", "3.0"),
        ("min_macro_s", "2.0"),
        ("macro_timeout_s", "30.0"),
        ("macro_timeout_per_m", "3.0"),
        ("teammate_fresh_s", "2.5"),
    ]:
        assert f"| `{key}` | float | {unit_of(key)} | `{default}` |" in block, key


def test_units_come_from_the_key_suffix():
    assert [unit_of(k) for k in ("duration_s", "range_m", "rate_hz", "max_speed_mps")] == [
        "s",
        "m",
        "Hz",
        "m/s",
    ]
    assert unit_of("capacity_bytes_per_s") == "B/s"
    assert unit_of("macro_timeout_per_m") == "s/m"
    assert unit_of("density") == ""


def test_check_fails_on_a_stale_file_and_passes_on_a_current_one(tmp_path):
    out = tmp_path / "config.md"
    out.write_text("old\n")
    assert write_or_check("new\n", out=out, check=True) == 1
    assert write_or_check("new\n", out=out, check=False) == 0
    assert write_or_check("new\n", out=out, check=True) == 0


def test_the_command_checks_the_checked_in_file():
    done = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.docgen", "config", "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
