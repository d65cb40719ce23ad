"""The result files of a run, written once at its end into the run folder.

``trajectories.npz`` and ``commands.npz`` (per robot: true poses and the commands it drove),
``summary.json`` (the run's figures, each robot's distance, collisions, SLAM and map accuracy,
coverage, the episodes), ``coverage.png``, ``team_map.png`` and ``world.png``. The files are
the last episode's; every episode has its record in ``summary.json``. Their schema is
``usar_swarm.base.run_files`` (docs/results.md).
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from usar_swarm.base import atomic
from usar_swarm.base.codec import DropCounter
from usar_swarm.base.config import RobotModelConfig
from usar_swarm.base.eventlog import read_events
from usar_swarm.base.messages import LocalMap, Status, unpack_layer
from usar_swarm.base.metrics.maps import score_map
from usar_swarm.base.metrics.slam_eval import slam_metrics
from usar_swarm.base.reports import draw_world
from usar_swarm.base.run_files import RESET_COUNTS, SUMMARY_VERSION
from world_server.coverage import (
    CoverageMonitor,
    VictimMarks,
    draw_coverage,
    draw_team_map,
    link_event_points,
)
from world_server.sim import SimRobot
from world_server.world import WorldSpec, feature_masks, truth_grid

Estimates = Mapping[str, list[tuple[float, np.ndarray, str]]]


def write_tracks(
    run_dir: Path, robots: Mapping[str, SimRobot], *, compress: bool = True
) -> dict[str, np.ndarray]:
    """``trajectories.npz`` and ``commands.npz``; the trajectories, (t, x, y, yaw, z, roll,
    pitch) rows per robot. The writes during a run are not ``compress``ed: each rewrites the
    whole run so far, and zlib on 6 robots' hour (about 10 MB) would cost the world a second
    every flush; the last write compresses."""
    save = np.savez_compressed if compress else np.savez
    trajectories = {n: np.asarray(r.trajectory) for n, r in robots.items()}
    commands = {n: np.asarray(r.commands) for n, r in robots.items()}
    with atomic.replacing(run_dir / "trajectories.npz") as tmp:
        save(tmp, allow_pickle=False, **trajectories)
    with atomic.replacing(run_dir / "commands.npz") as tmp:
        save(tmp, allow_pickle=False, **commands)
    return trajectories


def robot_entries(robots: Mapping[str, SimRobot]) -> dict[str, dict[str, Any]]:
    """``summary.json``'s ``robots``: what the world counted of each."""
    return {
        n: {
            "distance_m": round(r.distance_m, 3),
            "collisions": sum(r.collisions.values()),
            "collisions_by_kind": r.collisions,
            "scans": r.scan_seq,
            "start": [round(v, 3) for v in r.trajectory[0][1:]] if r.trajectory else None,
        }
        for n, r in robots.items()
    }


def add_agent_metrics(
    summary: dict,
    trajectories: Mapping[str, np.ndarray],
    *,
    estimates: Estimates,
    maps: Mapping[str, LocalMap],
    statuses: Mapping[str, Status],
    spec: WorldSpec,
    model: RobotModelConfig,
    drops: DropCounter,
) -> None:
    """ATE/RPE of each agent's pose estimates, the accuracy of its last map, its last status."""
    for name, entry in summary["robots"].items():
        est = estimates.get(name, [])
        truth = trajectories[name]
        if len(est) >= 2 and truth.shape[0] >= 2:
            entry["slam"] = slam_metrics(truth, est)
        if name in maps:
            entry["map"] = map_metrics(maps[name], spec=spec, model=model, drops=drops)
        if name in statuses:
            entry["agent"] = statuses[name].detail


def map_metrics(
    msg: LocalMap, *, spec: WorldSpec, model: RobotModelConfig, drops: DropCounter
) -> dict:
    """An agent's map scored against the truth on the map's own lattice."""
    try:
        state = unpack_layer(msg.state, msg.shape)
        trav = unpack_layer(msg.traversable, msg.shape)
    except (ValueError, zlib.error):
        drops.add("malformed")
        return {}
    truth = truth_grid(spec, resolution=msg.resolution, robot=model)
    rows, cols = truth.occupied.shape
    off = np.round((np.asarray(msg.origin) - np.asarray(truth.origin)) / msg.resolution)
    r0, c0 = int(off[1]), int(off[0])
    if r0 < 0 or c0 < 0 or r0 + state.shape[0] > rows or c0 + state.shape[1] > cols:
        return {"error": "map lattice does not lie inside the world"}
    occ = truth.occupied[r0 : r0 + state.shape[0], c0 : c0 + state.shape[1]]
    score = score_map(state, occ, resolution=msg.resolution).as_dict()
    steep = ~truth.traversable[r0 : r0 + state.shape[0], c0 : c0 + state.shape[1]] & ~occ
    marked = trav == 0
    score["steep_cells_truth_seen"] = int((steep & (state != -1)).sum())
    score["steep_cells_marked"] = int((steep & marked).sum())
    score["stamp"] = msg.stamp
    return score


def add_coverage(
    summary: dict,
    trajectories: dict[str, np.ndarray],
    *,
    coverage: CoverageMonitor,
    spec: WorldSpec,
    run_dir: Path,
    events_path: Path,
    label: str,
    sim_t: float,
    victims: dict | None = None,
) -> None:
    """Coverage fields of the summary (and of each robot), ``coverage.png``, ``team_map.png``
    (with the victims of ``victims``, the summary's section, marked found or missed).

    ``coverage`` has taken its last sample, from the final maps."""
    cov = coverage.summary()
    per_robot = cov.pop("per_robot")
    summary.update(cov)
    for name, entry in summary["robots"].items():
        entry.update(per_robot.get(name, {}))
    title = f"{label}, coverage {cov['coverage']:.1%} at {sim_t:.0f} s"
    if victims is not None:
        title += f", {victims['found']}/{victims['count']} victims found"
    draw_coverage(
        run_dir / "coverage.png",
        coverage.tracker.curve,
        target=coverage.target,
        reached_at=cov["exploration_time_s"],
        title=title,
    )
    frames = summary.get("frames")
    map_title = title
    if frames is not None:  # robots in their own frames: how well their maps were aligned
        map_title += (
            f"\nown frames: {frames['accepted']} transforms accepted, max error "
            f"{frames['max_error_m']:.2f} m / {frames['max_error_deg']:.1f}°, "
            f"{frames['false_merges']} false merges"
        )
    events = read_events(events_path) if events_path.exists() else []
    starts = [k for k, ev in enumerate(events) if ev.get("event") == "episode_start"]
    events = events[starts[-1] :] if starts else events  # this episode's only
    draw_team_map(
        run_dir / "team_map.png",
        state=coverage.team_state(),
        reachable=coverage.reachable,
        origin=coverage.origin,
        resolution=coverage.resolution,
        trajectories=trajectories,
        link_events=link_event_points(events, trajectories),
        title=map_title,
        features=feature_masks(
            spec,
            shape=coverage.reachable.shape,
            origin=coverage.origin,
            resolution=coverage.resolution,
        ),
        victims=victim_marks(victims),
    )


def victim_marks(victims: dict | None) -> VictimMarks | None:
    """What ``team_map.png`` marks of the victims' summary section."""
    if victims is None:
        return None
    per = victims["per_victim"].values()
    return VictimMarks(
        found=[(v["x"], v["y"]) for v in per if v["first_known_s"] is not None],
        missed=[(v["x"], v["y"]) for v in per if v["first_known_s"] is None],
        estimates=[tuple(v["estimate"]) for v in per if v["estimate"] is not None],
        false=[tuple(xy) for xy in victims["false_estimates"]],
    )


def write_summary(run_dir: Path, summary: dict) -> None:
    """``summary.json`` as ``usar_swarm.base.run_files.Summary`` describes it: the schema
    version first, and every reset count named (0 when none happened)."""
    resets = summary.get("resets") or {}
    out = {
        "summary_version": SUMMARY_VERSION,
        **summary,
        "resets": {k: int(resets.get(k, 0)) for k in RESET_COUNTS},
    }
    atomic.write_text(run_dir / "summary.json", json.dumps(out, indent=2))


def draw_world_png(
    run_dir: Path,
    *,
    spec: WorldSpec,
    model: RobotModelConfig,
    trajectories: Mapping[str, np.ndarray],
    robots: Mapping[str, SimRobot],
    title: str,
) -> None:
    """``world.png``: the truth grid with each robot's path and collisions."""
    grid = truth_grid(spec, resolution=0.05, robot=model)
    draw_world(
        run_dir / "world.png",
        occupied=grid.occupied,
        origin=grid.origin,
        resolution=grid.resolution,
        steep=~grid.traversable & ~grid.occupied,
        trajectories={n: t[:, 1:3] for n, t in trajectories.items() if t.size},
        collisions={n: r.collision_xy for n, r in robots.items()},
        features=feature_masks(
            spec, shape=grid.occupied.shape, origin=grid.origin, resolution=grid.resolution
        ),
        title=title,
    )
