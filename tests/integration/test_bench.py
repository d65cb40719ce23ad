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

from tests.integration.conftest import REPO

LAST_LINE = re.compile(
    r"^rays_per_core=(?P<rays>\S+) rtf_full6=(?P<full6>\S+) rtf_training4=(?P<training4>\S+)$"
)


def test_bench_quick_prints_its_figures(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "usar_swarm.cli", "bench", "--quick", "--out", str(tmp_path)],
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
    # Both real runs left a run folder with a summary (the team part really ran)
    summaries = sorted(tmp_path.glob("bench-*/summary.json"))
    assert [p.parent.name.split("-")[1] for p in summaries] == ["full6", "training4"]
