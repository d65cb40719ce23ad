"""Results of an experiment: one CSV row per finished trial, and what a rerun still has to do.

The experiment folder is the state: ``results.csv`` (appended as trials finish) and one folder
per trial under ``trials/<id>/`` holding the run (``summary.json`` written by the world at the
end). A trial counts as finished when its row is in the CSV, or when its summary shows a run
that ended on its own (target reached, time limit, explorer done) - a summary whose row was
lost to a kill between the two writes is turned back into its row instead of run again. A run
that was interrupted, or whose agents never joined, is run again from an empty folder.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from usar_swarm.apps.experiment.trials import Trial
from usar_swarm.base import atomic

COLUMNS = (
    "trial_id",
    "world",
    "robots",
    "start",
    "profile",
    "seed",
    "reached",
    "exploration_time_s",
    "coverage",
    "sim_time_s",
    "wall_s",
    "rtf",
    "collisions",
    "stop_reason",
    "run_dir",
    # Added later, so appended: older results.csv files keep their header
    "variant",
    "distance_m",
    "goals_per_robot",
    "explored_twice",
)

# Stop reasons (world_server) of a run that ended by itself; anything else is rerun.
_NATURAL_STOPS = ("coverage", "duration reached", "every robot reports")


def results_path(out_dir: Path) -> Path:
    return out_dir / "results.csv"


def trial_dir(out_dir: Path, trial: Trial) -> Path:
    return out_dir / "trials" / trial.id


def ended_by_itself(summary: dict[str, Any]) -> bool:
    """Whether a summary is a trial's result (and not an interrupted or failed start)."""
    reason = str(summary.get("stop_reason") or "")
    return bool(summary.get("agents_joined")) and reason.startswith(_NATURAL_STOPS)


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    """The run's summary, or None while it is missing or half written."""
    try:
        return json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def result_row(
    trial: Trial, summary: dict[str, Any], *, run_dir: Path, wall_s: float | None = None
) -> dict[str, Any]:
    """The CSV row of a finished trial. ``wall_s`` is the launcher's wall time (start-up and
    teardown included); without it, the world's own."""
    t = summary.get("exploration_time_s")
    robots = summary.get("robots", {})
    return {
        "trial_id": trial.id,
        "world": trial.world,
        "robots": trial.robots,
        "start": trial.start,
        "profile": trial.profile,
        "seed": trial.seed,
        "reached": t is not None,
        "exploration_time_s": "" if t is None else t,
        "coverage": summary.get("coverage", ""),
        "sim_time_s": summary.get("sim_time_s", ""),
        "wall_s": round(wall_s if wall_s is not None else summary.get("wall_time_s", 0.0), 2),
        "rtf": summary.get("rtf", ""),
        "collisions": sum(int(r.get("collisions", 0)) for r in robots.values()),
        "stop_reason": summary.get("stop_reason", ""),
        "run_dir": str(run_dir),
        "variant": trial.variant,
        **team_figures(summary),
    }


def team_figures(summary: dict[str, Any]) -> dict[str, Any]:
    """What the team did beyond the time: distance driven (all robots, m), goals the explorer
    chose per robot, and the share of the explored area two or more robots mapped themselves
    (coverage less what only one robot knew, over coverage); empty where the summary lacks
    them."""
    robots = summary.get("robots", {}).values()
    out: dict[str, Any] = {"distance_m": "", "goals_per_robot": "", "explored_twice": ""}
    if not robots:
        return out
    if all("distance_m" in r for r in robots):
        out["distance_m"] = round(sum(float(r["distance_m"]) for r in robots), 2)
    goals = [(r.get("agent") or {}).get("explore", {}).get("goals_issued") for r in robots]
    if all(g is not None for g in goals):
        out["goals_per_robot"] = round(sum(goals) / len(goals), 2)
    coverage = summary.get("coverage")
    if coverage and all("unique_share" in r for r in robots):
        unique = sum(float(r["unique_share"]) for r in robots)
        out["explored_twice"] = round(max(0.0, coverage - unique) / coverage, 4)
    return out


def _typed(row: dict[str, str]) -> dict[str, Any]:
    """A CSV row with numbers and booleans back (empty cells as None)."""
    out: dict[str, Any] = dict(row)
    for key in ("robots", "seed", "collisions"):
        out[key] = int(row[key]) if row.get(key) not in (None, "") else None
    for key in (
        "exploration_time_s", "coverage", "sim_time_s", "wall_s", "rtf",
        "distance_m", "goals_per_robot", "explored_twice",
    ):  # fmt: skip
        out[key] = float(row[key]) if row.get(key) not in (None, "") else None
    out["reached"] = str(row.get("reached")).lower() == "true"
    out["variant"] = row.get("variant") or ""
    return out


def read_results(out_dir: Path) -> list[dict[str, Any]]:
    """Rows of ``results.csv``, typed, the last row of a trial winning."""
    path = results_path(out_dir)
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        rows = {r["trial_id"]: _typed(r) for r in csv.DictReader(fh) if r.get("trial_id")}
    return list(rows.values())


def append_result(out_dir: Path, row: dict[str, Any]) -> None:
    """Append one row (header first in a new file); flushed at once, so a kill loses nothing.
    A file written with fewer columns (an older version) is first rewritten with them all."""
    path = results_path(out_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.is_file() or path.stat().st_size == 0
    if not new:
        _upgrade_header(path)
    with path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)


def _upgrade_header(path: Path) -> None:
    """Rewrite ``path`` (atomically) under today's COLUMNS if its header lacks some."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) == COLUMNS:
            return
        rows = list(reader)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", restval="")
    writer.writeheader()
    writer.writerows(rows)
    atomic.write_text(path, buf.getvalue())


@dataclass
class Plan:
    """What a (re)run of an experiment does: trials already done, rows to recover from their
    summaries, trials to run."""

    done: list[Trial] = field(default_factory=list)
    recovered: list[tuple[Trial, dict[str, Any]]] = field(default_factory=list)
    todo: list[Trial] = field(default_factory=list)


def plan(trials: list[Trial], out_dir: Path) -> Plan:
    """Sort trials into done / recoverable / to run, from the experiment folder alone."""
    have = {r["trial_id"] for r in read_results(out_dir)}
    out = Plan()
    for trial in trials:
        run_dir = trial_dir(out_dir, trial)
        summary = read_summary(run_dir) if trial.id not in have else None
        if trial.id in have:
            out.done.append(trial)
        elif summary is not None and ended_by_itself(summary):
            out.recovered.append((trial, result_row(trial, summary, run_dir=run_dir)))
        else:
            out.todo.append(trial)
    return out


def clear_trial_dir(out_dir: Path, trial: Trial) -> Path:
    """An empty folder for a trial about to run (what a killed attempt left is removed)."""
    run_dir = trial_dir(out_dir, trial)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    (run_dir / "logs").mkdir(parents=True)
    return run_dir


def load_curves(out_dir: Path, trials: list[Trial]) -> dict[Trial, Any]:
    """Each finished trial's coverage curve ([t, coverage] rows) from its summary."""
    import numpy as np

    have = {r["trial_id"]: r for r in read_results(out_dir)}
    curves = {}
    for trial in trials:
        row = have.get(trial.id)
        if row is None:
            continue
        summary = read_summary(Path(row["run_dir"])) or read_summary(trial_dir(out_dir, trial))
        curve = (summary or {}).get("coverage_curve") or []
        curves[trial] = np.asarray(curve, dtype=float).reshape(-1, 2)
    return curves
