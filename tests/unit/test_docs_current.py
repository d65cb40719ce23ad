"""The generated reference documents match the code they are generated from."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pydantic import ValidationError

from usar_swarm.apps.docgen import (
    COMMAND,
    CONFIG_DOC,
    RESULTS_COMMAND,
    RESULTS_DOC,
    SCHEMA_COMMAND,
    SUMMARY_SCHEMA,
    _models_in,
    render_config_reference,
    render_results_reference,
    render_summary_schema,
    result_sections,
    sections,
    undocumented_fields,
    unit_of,
    write_or_check,
)
from usar_swarm.base.config import Config
from usar_swarm.base.config.profiles import flatten
from usar_swarm.base.run_files import SUMMARY_VERSION, CommTotals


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
        "| `physics_dt_s` | float | s | `0.005` | &gt; 0, ≤ 0.05 | seed: `0.02`; training: "
        "`0.02` | physics step (sim s) |"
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


@pytest.mark.parametrize("doc", ["config", "results", "summary-schema"])
def test_the_command_checks_the_checked_in_file(doc):
    done = subprocess.run(
        [sys.executable, "-m", "usar_swarm.apps.docgen", doc, "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr


def test_docs_results_md_is_current():
    current = RESULTS_DOC.read_text() if RESULTS_DOC.is_file() else ""
    assert current == render_results_reference(), (
        f"docs/results.md is stale: run `{RESULTS_COMMAND}`"
    )


def test_every_summary_key_has_a_meaning_and_a_row():
    text = render_results_reference()
    for section in result_sections():
        for key, info in section.model.model_fields.items():
            models, how = _models_in(info.annotation)
            # A field holding one section needs no words of its own: that section has them
            assert (models and how == "") or (info.description or "").strip(), key
            assert f"| `{key}` |" in text, f"{section.path}.{key}"


def test_docs_summary_schema_is_current_and_requires_the_version():
    current = SUMMARY_SCHEMA.read_text() if SUMMARY_SCHEMA.is_file() else ""
    assert current == render_summary_schema(), f"stale: run `{SCHEMA_COMMAND}`"
    schema = json.loads(current)
    assert "summary_version" in schema["required"]
    assert schema["properties"]["summary_version"]["const"] == SUMMARY_VERSION


def test_comm_totals_that_do_not_add_up_are_refused():
    causes = {"range": 2, "injected": 1}
    fine = dict(
        sent_packets=10,
        delivered_packets=6,
        dropped_packets=causes,
        in_flight_packets=1,
        in_transport_packets=1,
        held_packets=0,
        scenario_dropped_packets=2,
        sent_bytes=0,
        delivered_bytes=0,
        dropped_bytes={},
        in_flight_bytes=0,
        in_transport_bytes=0,
        held_bytes=0,
        scenario_dropped_bytes=0,
    )
    assert CommTotals(**fine).sent_packets == 10
    with pytest.raises(
        ValidationError, match=r"sent_packets 10 != delivered \+ dropped \+ in flight 9"
    ):
        CommTotals(**{**fine, "in_flight_packets": 0})
