"""Estimate of an experiment's time left, from the trials finished so far.

A trial's wall time is close to (sim seconds) x (robots) x (wall seconds per robot-sim-second):
each robot is one agent process doing SLAM, mapping and planning per scan, and the world's
lidar cost grows with the team too. The rate is measured per profile (a full-profile robot
costs several training-profile robots); a trial's sim time is guessed from finished trials of
its cell, else from the reference table scaled by how our finished trials compare with it,
else its time limit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from usar_swarm.apps.experiment.trials import Trial, cell_label


@dataclass(frozen=True)
class Running:
    """A trial in progress and its current sim time."""

    trial: Trial
    sim_s: float


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def wall_per_robot_sim_s(rows: Iterable[Mapping[str, Any]], *, profile: str | None) -> float | None:
    """Measured wall seconds per robot per sim second (of ``profile``, or of all rows)."""
    wall = robot_sim = 0.0
    for r in rows:
        if profile is not None and r["profile"] != profile:
            continue
        if r.get("sim_time_s") and r.get("wall_s"):
            wall += float(r["wall_s"])
            robot_sim += float(r["sim_time_s"]) * int(r["robots"])
    return wall / robot_sim if robot_sim > 0 else None


def expected_sim_s(
    trial: Trial,
    rows: Sequence[Mapping[str, Any]],
    *,
    reference: Mapping[str, Mapping[int, float]],
) -> float:
    """Guess of the sim seconds a trial will run (see the module docstring)."""
    same_cell = [
        float(r["sim_time_s"])
        for r in rows
        if (cell_label(r["profile"], r.get("variant")), r["world"], int(r["robots"])) == trial.cell
        and r.get("sim_time_s")
    ]
    if same_cell:
        return _mean(same_cell) or trial.time_limit_s
    ref = reference.get(trial.world, {}).get(trial.robots)
    if ref is None:
        return trial.time_limit_s
    ratios = [
        float(r["sim_time_s"]) / reference[r["world"]][int(r["robots"])]
        for r in rows
        if r.get("sim_time_s") and reference.get(r["world"], {}).get(int(r["robots"]))
    ]
    scale = _mean(ratios) or 1.0
    return min(trial.time_limit_s, ref * scale)


def remaining_wall_s(
    *,
    pending: list[Trial],
    running: list[Running],
    rows: Sequence[Mapping[str, Any]],
    reference: Mapping[str, Mapping[int, float]],
    jobs: int,
) -> float | None:
    """Wall seconds until every trial is done, or None before any trial has finished."""
    overall = wall_per_robot_sim_s(rows, profile=None)
    if overall is None:
        return None
    work = 0.0  # wall seconds of one job slot
    for trial, done_s in [(t, 0.0) for t in pending] + [(r.trial, r.sim_s) for r in running]:
        rate = wall_per_robot_sim_s(rows, profile=trial.profile) or overall
        left = max(0.0, expected_sim_s(trial, rows, reference=reference) - done_s)
        work += left * trial.robots * rate
    return work / max(1, min(jobs, len(pending) + len(running)) or 1)
