"""When the world server dies: the launcher's ``summary.json`` of what is left.

The world writes its trajectories and commands during the run (``run.flush_interval_s``) and
its event log line by line, and each agent writes its map when its world goes away; what
only the world writes at its end (the summary, the pictures) is then missing. This writes a
``summary.json`` in the form ``usar_swarm.base.run_files.IncompleteSummary`` describes: the
world server's exit, the files present and missing, the last stats the launcher had, every
process's exit code and restarts.
"""

from __future__ import annotations

import json
import signal
from typing import Any

from usar_swarm.apps.watcher import WatchedRun
from usar_swarm.base import atomic
from usar_swarm.base.config import Config
from usar_swarm.base.run_files import SUMMARY_VERSION

WORLD_FILES = (
    "config.yaml",
    "events.jsonl",
    "trajectories.npz",
    "commands.npz",
    "world.json",
    "summary.json",
    "world.png",
    "coverage.png",
    "team_map.png",
)


def exit_text(code: int | None) -> str:
    """'exit 1', 'SIGKILL', or 'still running'."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"exit {code}"


def expected_files(robots: list[str]) -> list[str]:
    """The result files of a complete run folder, the process logs aside."""
    per_robot = [f"maps/{n}{ext}" for n in robots for ext in (".pgm", ".yaml", "_layers.npz")]
    return [*WORLD_FILES, *per_robot]


def write_incomplete_summary(
    run: WatchedRun, config: Config, codes: dict[str, int | None]
) -> dict[str, Any]:
    """``summary.json`` for a run whose world server exited without writing one."""
    world_code = run.handle.server.proc.returncode
    reason = f"the world server died ({exit_text(world_code)}) before it wrote its results"
    robots = config.robots.robot_names()
    files = [f for f in expected_files(robots) if f != "summary.json"]
    present = [f for f in files if (run.run_dir / f).is_file()]
    stats = run.latest
    summary = {
        "summary_version": SUMMARY_VERSION,
        "world": config.run.world_name,
        "seed": config.run.seed,
        "mode": config.run.mode,
        "stop_reason": reason,
        "incomplete": {
            "reason": reason,
            "world_exit_code": world_code,
            "missing": [f for f in files if f not in present],
            "present": present,
        },
        "last_stats": None
        if stats is None
        else {
            "stamp": stats.stamp,
            "wall_s": stats.wall_s,
            "state": stats.state,
            "alive": list(stats.alive),
            "episode": stats.episode,
            "coverage": stats.coverage,
        },
        "exit_codes": dict(codes),
        "restarts": {n: sum(1 for name, _ in run.restarts if name == n) for n in robots},
    }
    atomic.write_text(run.run_dir / "summary.json", json.dumps(summary, indent=2))
    return summary
