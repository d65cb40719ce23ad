"""``usar-swarm eval nav``: seeded start/goal pairs in a cluttered world, scored per leg.

The experimenter draws the goals on the ground truth (reachable free cells with room for the
robot, at least ``min_leg_m`` apart); the robots never see it and drive on their own SLAM pose
and map through the navigation stack (costmap, A*, DWA, recovery).

* Modes: ``known`` (each robot starts with the truth map as a prior, as nav2 with a
  map_server map: ``agent.mapping.prior_map``) and ``unknown`` (the robot starts with nothing;
  unknown cells are plannable at a cost).
* Teams: ``1`` (one run; the robot drives its ``pairs`` legs one after the other) and ``4``
  (``ceil(pairs / 4)`` trials, one run each: four robots on a circle round an open centre
  swap to the antipodal points at the same time, so that their paths cross there).

A leg succeeds when its goal ends ``reached``. Collisions come from the world's contact
events (``events.jsonl``), each assigned to the leg during which it happened; a robot-robot
contact is counted once per pair of robots. Path ratio = distance driven / straight line.
Planner and DWA milliseconds are the agents' own means (status detail ``route.nav_ms``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy import ndimage

from usar_swarm.apps.evals.runner import run_watched
from usar_swarm.apps.launcher import new_run_dir
from usar_swarm.base import atomic
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.messages import Status

MODES = ("known", "unknown")
TEAMS = (1, 4)
XY = tuple[float, float]


# --------------------------------------------------------------------------- goal design


@dataclass(frozen=True)
class FreeSpace:
    """Where goals may go: cells with ``clearance_m`` of room, in one connected region of
    the space the planner can pass (cells with ``passable_m`` of room)."""

    ok: np.ndarray  # bool (rows, cols): goal cells
    origin: XY
    resolution: float
    clearance: np.ndarray  # float (rows, cols): metres to the nearest blocked cell

    def centres(self, mask: np.ndarray | None = None) -> np.ndarray:
        """[N, 2] (x, y) of the cells of ``mask`` (default: the goal cells)."""
        rows, cols = np.nonzero(self.ok if mask is None else mask)
        return np.column_stack(
            [
                self.origin[0] + (cols + 0.5) * self.resolution,
                self.origin[1] + (rows + 0.5) * self.resolution,
            ]
        )

    def nearest_ok(self, xy: np.ndarray, *, within_m: float) -> XY | None:
        """The goal cell centre nearest ``xy``, if one lies within ``within_m``."""
        c = int(np.floor((xy[0] - self.origin[0]) / self.resolution))
        r = int(np.floor((xy[1] - self.origin[1]) / self.resolution))
        k = int(math.ceil(within_m / self.resolution))
        rows, cols = self.ok.shape
        r0, r1, c0, c1 = max(r - k, 0), min(r + k + 1, rows), max(c - k, 0), min(c + k + 1, cols)
        if r0 >= r1 or c0 >= c1:
            return None
        sub = self.ok[r0:r1, c0:c1]
        if not sub.any():
            return None
        rr, cc = np.nonzero(sub)
        px = self.origin[0] + (cc + c0 + 0.5) * self.resolution
        py = self.origin[1] + (rr + r0 + 0.5) * self.resolution
        d = np.hypot(px - xy[0], py - xy[1])
        i = int(np.argmin(d))
        if d[i] > within_m:
            return None
        return (round(float(px[i]), 2), round(float(py[i]), 2))


def free_space(
    blocked: np.ndarray,
    *,
    origin: XY,
    resolution: float,
    clearance_m: float,
    passable_m: float,
) -> FreeSpace:
    """Goal cells of a truth grid: ``clearance_m`` from anything blocked, in the largest region
    connected through cells with ``passable_m`` of room (so every pair is joined by a path the
    inflated costmap leaves open)."""
    clearance = ndimage.distance_transform_edt(~blocked) * resolution
    labels, n = ndimage.label(clearance >= passable_m)
    if n == 0:
        raise ValueError("no passable cell in the world")
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    region = labels == int(np.argmax(sizes))
    ok = region & (clearance >= clearance_m)
    if not ok.any():
        raise ValueError(f"no cell with {clearance_m} m of clearance")
    return FreeSpace(ok, origin, resolution, clearance)


def sequential_legs(
    space: FreeSpace,
    rng: np.random.Generator,
    *,
    start_xy: XY,
    n: int,
    min_leg_m: float,
    max_leg_m: float = math.inf,
) -> list[XY]:
    """``n`` goals, each a random goal cell ``min_leg_m`` to ``max_leg_m`` (straight line)
    from the previous one."""
    centres = space.centres()
    here = np.asarray(start_xy, dtype=float)
    goals: list[XY] = []
    for _ in range(n):
        d = np.hypot(*(centres - here).T)
        far = centres[(d >= min_leg_m) & (d <= max_leg_m)]
        if len(far) == 0:
            raise ValueError(f"no goal cell {min_leg_m}-{max_leg_m} m from {tuple(here)}")
        x, y = far[rng.integers(len(far))]
        goals.append((round(float(x), 2), round(float(y), 2)))
        here = np.array(goals[-1])
    return goals


@dataclass(frozen=True)
class CrossingTrial:
    """Robots on a circle round ``centre`` driving to the antipodal points."""

    centre: XY
    starts: list[tuple[float, float, float]]  # (x, y, yaw facing the goal)
    goals: list[XY]


def crossing_trial(
    space: FreeSpace,
    rng: np.random.Generator,
    *,
    robots: int = 4,
    min_leg_m: float = 8.0,
    max_leg_m: float = 12.0,
    centre_clearance_m: float = 1.5,
    snap_m: float = 0.8,
    tries: int = 500,
) -> CrossingTrial:
    """A trial whose straight paths all cross at one open spot (the classic swap test).

    The centre is a random cell with ``centre_clearance_m`` of room; the 2 ``robots`` points
    on a circle of diameter in [min_leg_m, max_leg_m] at a random rotation, each snapped to
    the nearest goal cell within ``snap_m``. Snapping can shorten a leg, so legs below
    ``min_leg_m`` and robots closer than 2 m at the start or goal reject the draw.
    """
    centres = space.centres(space.ok & (space.clearance >= centre_clearance_m))
    if len(centres) == 0:
        raise ValueError(f"no cell with {centre_clearance_m} m of clearance for a centre")
    for _ in range(tries):
        cx, cy = centres[rng.integers(len(centres))]
        radius = 0.5 * rng.uniform(min_leg_m, max_leg_m) + snap_m
        phase = rng.uniform(0.0, 2.0 * math.pi)
        angles = phase + 2.0 * math.pi * np.arange(robots) / robots
        ring = np.column_stack([cx + radius * np.cos(angles), cy + radius * np.sin(angles)])
        snapped = [space.nearest_ok(p, within_m=snap_m) for p in ring]
        opposite = [space.nearest_ok(2.0 * np.array([cx, cy]) - p, within_m=snap_m) for p in ring]
        starts = [p for p in snapped if p is not None]
        goals = [p for p in opposite if p is not None]
        if len(starts) < robots or len(goals) < robots:
            continue
        s, g = np.array(starts, dtype=float), np.array(goals, dtype=float)
        if np.hypot(*(g - s).T).min() < min_leg_m:
            continue
        if _min_spacing(s) < 2.0 or _min_spacing(g) < 2.0:
            continue
        yaws = np.arctan2(g[:, 1] - s[:, 1], g[:, 0] - s[:, 0])
        return CrossingTrial(
            centre=(round(float(cx), 2), round(float(cy), 2)),
            starts=[(a[0], a[1], round(float(y), 3)) for a, y in zip(starts, yaws, strict=True)],
            goals=list(goals),
        )
    raise ValueError(f"no crossing trial found in {tries} draws")


def _min_spacing(points: np.ndarray) -> float:
    d = np.hypot(*(points[:, None] - points[None]).transpose(2, 0, 1))
    d[np.diag_indices(len(points))] = np.inf
    return float(d.min())


# --------------------------------------------------------------------------- scoring


@dataclass
class Leg:
    robot: str
    goal: XY
    straight_m: float
    outcome: str = "not run"  # until the robot's report says otherwise
    time_s: float | None = None
    distance_m: float | None = None
    t_start: float | None = None
    t_end: float | None = None
    obstacle_hits: int = 0
    robot_hits: int = 0

    @property
    def reached(self) -> bool:
        return self.outcome == "reached"


@dataclass
class Trial:
    """One run: its legs, its contacts and the agents' planner timings."""

    mode: str
    team: int
    run_dir: Path
    legs: list[Leg]
    robot_contacts: int = 0
    obstacle_contacts: int = 0
    nav_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    stop_reason: str = ""


def contacts(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The world's collision events, a robot-robot contact once (both robots report it)."""
    out, seen = [], set()
    for ev in events:
        if ev.get("event") != "collision":
            continue
        if ev.get("kind") == "robot":
            key = (frozenset((ev["robot"], ev.get("other"))), round(float(ev["t"]), 1))
            if key in seen:
                continue
            seen.add(key)
        out.append(ev)
    return out


def score_trial(trial: Trial, summary: dict[str, Any], events: list[dict[str, Any]]) -> None:
    """Fill the legs' outcomes from the agents' reports and assign each contact to a leg."""
    robots = summary.get("robots", {})
    by_robot: dict[str, list[Leg]] = {}
    for leg in trial.legs:
        by_robot.setdefault(leg.robot, []).append(leg)
    for name, legs in by_robot.items():
        route = robots.get(name, {}).get("agent", {}).get("route", {})
        for leg, rep in zip(legs, route.get("legs", []), strict=False):
            leg.outcome = rep["outcome"]
            leg.time_s, leg.distance_m = rep["time_s"], rep["distance_m"]
            leg.t_start, leg.t_end = rep["t_start"], rep["t_end"]
        trial.nav_ms[name] = route.get("nav_ms", {})
    for ev in contacts(events):
        robot_kind = ev.get("kind") == "robot"
        trial.robot_contacts += robot_kind
        trial.obstacle_contacts += not robot_kind
        for leg in by_robot.get(ev["robot"], []):
            if leg.t_start is not None and leg.t_start <= ev["t"] <= (leg.t_end or math.inf):
                leg.robot_hits += robot_kind
                leg.obstacle_hits += not robot_kind
                break
    trial.sim_time_s = float(summary.get("sim_time_s", 0.0))
    trial.wall_time_s = float(summary.get("wall_time_s", 0.0))
    trial.stop_reason = str(summary.get("stop_reason", ""))


@dataclass
class CellFigures:
    """The figures of one (mode, team) cell of the table."""

    mode: str
    team: int
    pairs: int
    reached: int
    obstacle_collisions: int
    robot_collisions: int
    trials: int
    clean_trials: int  # trials without a robot-robot contact
    path_ratio: float
    mean_leg_s: float
    plan_ms: float
    dwa_ms: float
    costmap_ms: float

    @property
    def success(self) -> float:
        return self.reached / self.pairs if self.pairs else math.nan


def _weighted(trials: list[Trial], mean_key: str, count_key: str) -> float:
    """Mean over every agent of the trials, weighted by the agents' counts."""
    parts = [t for tr in trials for t in tr.nav_ms.values()]
    n = sum(t.get(count_key, 0) for t in parts)
    total = sum(t.get(mean_key, 0.0) * t.get(count_key, 0) for t in parts)
    return total / n if n else math.nan


def cell_figures(trials: list[Trial]) -> CellFigures:
    legs = [leg for tr in trials for leg in tr.legs]
    done = [leg for leg in legs if leg.reached and leg.straight_m > 0 and leg.distance_m]
    return CellFigures(
        mode=trials[0].mode,
        team=trials[0].team,
        pairs=len(legs),
        reached=sum(leg.reached for leg in legs),
        obstacle_collisions=sum(tr.obstacle_contacts for tr in trials),
        robot_collisions=sum(tr.robot_contacts for tr in trials),
        trials=len(trials),
        clean_trials=sum(tr.robot_contacts == 0 for tr in trials),
        path_ratio=float(np.mean([(leg.distance_m or 0.0) / leg.straight_m for leg in done]))
        if done
        else math.nan,
        mean_leg_s=float(np.mean([leg.time_s or 0.0 for leg in done])) if done else math.nan,
        plan_ms=_weighted(trials, "plan_ms", "plans"),
        dwa_ms=_weighted(trials, "local_ms", "local_steps"),
        costmap_ms=_weighted(trials, "costmap_ms", "costmaps"),
    )


# --------------------------------------------------------------------------- running


@dataclass
class NavEvalReport:
    run_dir: Path
    cells: list[CellFigures]
    trials: list[Trial]

    def success(self, mode: str | None = None) -> float:
        cells = [c for c in self.cells if mode is None or c.mode == mode]
        pairs = sum(c.pairs for c in cells)
        return sum(c.reached for c in cells) / pairs if pairs else math.nan

    @property
    def collisions(self) -> int:
        return sum(c.obstacle_collisions for c in self.cells)

    @property
    def robot_collisions(self) -> int:
        return sum(c.robot_collisions for c in self.cells)

    def last_line(self) -> str:
        return (
            f"success={self.success():.3f} collisions={self.collisions} "
            f"robot_collisions={self.robot_collisions}"
        )

    def table(self) -> Table:
        t = Table(title=f"eval nav ({self.run_dir})")
        for col in (
            "mode", "robots", "pairs", "reached", "success", "obstacle hits", "robot hits",
            "clean trials", "path / straight", "leg s", "A* ms", "DWA ms", "costmap ms",
        ):  # fmt: skip
            t.add_column(col, justify="right")
        for c in self.cells:
            t.add_row(
                c.mode, str(c.team), str(c.pairs), str(c.reached), f"{c.success:.1%}",
                str(c.obstacle_collisions), str(c.robot_collisions),
                f"{c.clean_trials}/{c.trials}", f"{c.path_ratio:.3f}", f"{c.mean_leg_s:.1f}",
                f"{c.plan_ms:.2f}", f"{c.dwa_ms:.2f}", f"{c.costmap_ms:.2f}",
            )  # fmt: skip
        return t

    def as_dict(self) -> dict[str, Any]:
        return {
            "run_dir": str(self.run_dir),
            "success": self.success(),
            "success_by_mode": {m: self.success(m) for m in sorted({c.mode for c in self.cells})},
            "collisions": self.collisions,
            "robot_collisions": self.robot_collisions,
            "cells": [dict(vars(c), success=c.success) for c in self.cells],
            "trials": [
                {
                    "mode": tr.mode,
                    "team": tr.team,
                    "run_dir": str(tr.run_dir),
                    "sim_time_s": tr.sim_time_s,
                    "wall_time_s": tr.wall_time_s,
                    "stop_reason": tr.stop_reason,
                    "robot_contacts": tr.robot_contacts,
                    "obstacle_contacts": tr.obstacle_contacts,
                    "legs": [vars(leg) for leg in tr.legs],
                }
                for tr in self.trials
            ],
        }


@dataclass(frozen=True)
class NavEvalOptions:
    pairs: int = 50
    modes: tuple[str, ...] = MODES
    teams: tuple[int, ...] = TEAMS
    min_leg_m: float = 8.0
    max_leg_m: float = 14.0
    goal_clearance_m: float = 0.9
    leg_timeout_s: float = 30.0  # per leg, plus leg_timeout_per_m per straight-line metre
    leg_timeout_per_m: float = 4.0


def _legs_done(expected: int):
    def done(statuses: dict[str, Status]) -> bool:
        if len(statuses) < expected:
            return False
        for st in statuses.values():
            route = st.detail.get("route") if isinstance(st.detail, dict) else None
            if not route or route["visited"] < route["waypoints"]:
                return False
        return True

    return done


def _describe(statuses: dict[str, Status]) -> str:
    parts = []
    for name, st in sorted(statuses.items()):
        route = st.detail.get("route", {}) if isinstance(st.detail, dict) else {}
        reached = sum(1 for o in route.get("outcomes", []) if o == "reached")
        parts.append(f"{name} {reached}/{route.get('waypoints', '?')}")
    return " ".join(parts)


def _run_config(
    base: Config,
    *,
    mode: str,
    starts: list[tuple[float, float, float]],
    goals: dict[str, list[XY]],
    prior: Path,
    opts: NavEvalOptions,
) -> tuple[Config, list[Leg]]:
    """The run config of one trial and its legs (straight lines from each leg's start)."""
    cfg = base.model_copy(deep=True)
    cfg.robots.names = None
    cfg.robots.poses = list(starts)  # (poses before start: each assignment is validated)
    cfg.robots.count = len(starts)
    cfg.robots.start = "explicit"
    names = cfg.robots.robot_names()
    cfg.agent.behaviour = "waypoints"
    cfg.agent.waypoints = {n: [(x, y, math.nan, 0.0) for x, y in goals[n]] for n in names}
    cfg.agent.mapping.prior_map = prior if mode == "known" else None
    cfg.agent.nav.goal_timeout_s = opts.leg_timeout_s
    cfg.agent.nav.goal_timeout_per_m = opts.leg_timeout_per_m
    legs: list[Leg] = []
    longest = 0.0
    for name, (sx, sy, _) in zip(names, starts, strict=True):
        here, budget = (sx, sy), 0.0
        for g in goals[name]:
            straight = math.hypot(g[0] - here[0], g[1] - here[1])
            legs.append(Leg(name, g, straight))
            budget += opts.leg_timeout_s + opts.leg_timeout_per_m * straight + 5.0
            here = g
        longest = max(longest, budget)
    cfg.run.duration_s = round(longest + 30.0, 1)
    cfg.run.stop_when_done = False
    cfg.run.until_coverage = None
    return cfg, legs


def _read_events(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run_nav_eval(
    config: Config, *, console: Console, options: NavEvalOptions | None = None
) -> NavEvalReport:
    """Design every trial from the config's world and seed, run them one at a time, score."""
    from robot_agent.mapping.export import save_map_server
    from robot_agent.mapping.grid import GridGeometry
    from world_server.world import truth_grid, world_from_config

    opts = options or NavEvalOptions()
    root = new_run_dir(config)
    model = robot_model(config)
    spec = world_from_config(config.world, seed=config.run.seed, robot_radius_m=model.radius_m)
    world_file = root / "eval_world.json"
    spec.save(world_file)
    base = config.model_copy(deep=True)
    base.world.file = world_file

    # The truth map: goal design, and the known-map mode's prior (map_server files)
    truth = truth_grid(spec, resolution=config.agent.mapping.resolution_m, robot=model)
    blocked = truth.occupied | ~truth.traversable
    origin = (float(truth.origin[0]), float(truth.origin[1]))
    geometry = GridGeometry(origin, truth.resolution, (blocked.shape[0], blocked.shape[1]))
    _, prior = save_map_server(_TruthMap(geometry, blocked), root / "truth_map")
    nav = config.agent.nav
    passable = model.radius_m + nav.footprint_padding_m + 2.0 * truth.resolution
    space = free_space(
        blocked,
        origin=truth.origin,
        resolution=truth.resolution,
        clearance_m=opts.goal_clearance_m,
        passable_m=passable,
    )

    # Every trial is drawn before any runs, from one seeded generator: same seed, same trials
    rng = np.random.default_rng(config.run.seed)
    designs: list[tuple[str, int, list[tuple[float, float, float]], dict[str, list[XY]]]] = []
    names = [f"r{i + 1}" for i in range(max(opts.teams))]
    for team in opts.teams:
        if team == 1:
            sx, sy = space.centres()[rng.integers(int(space.ok.sum()))]
            start = (round(float(sx), 2), round(float(sy), 2), round(rng.uniform(-3.14, 3.14), 3))
            route = sequential_legs(
                space,
                rng,
                start_xy=start[:2],
                n=opts.pairs,
                min_leg_m=opts.min_leg_m,
                max_leg_m=opts.max_leg_m,
            )
            for mode in opts.modes:
                designs.append((mode, 1, [start], {names[0]: route}))
        else:
            trials = [
                crossing_trial(
                    space, rng, robots=team, min_leg_m=opts.min_leg_m, max_leg_m=opts.max_leg_m
                )
                for _ in range(math.ceil(opts.pairs / team))
            ]
            for mode in opts.modes:
                for tr in trials:
                    per_robot = {names[i]: [g] for i, g in enumerate(tr.goals)}
                    designs.append((mode, team, tr.starts, per_robot))
    (root / "trials.json").write_text(json.dumps(designs, indent=1))

    # Run them one at a time
    done: list[Trial] = []
    for k, (mode, team, starts, goals) in enumerate(designs):
        cfg, legs = _run_config(base, mode=mode, starts=starts, goals=goals, prior=prior, opts=opts)
        run_dir = root / f"{k:02d}-{mode}-{team}"
        (run_dir / "logs").mkdir(parents=True)
        console.print(
            f"trial {k + 1}/{len(designs)}: {mode} map, {team} robot(s), {len(legs)} legs "
            f"({run_dir.name})"
        )
        summary, _ = run_watched(
            cfg,
            run_dir=run_dir,
            console=console,
            finished=_legs_done(team),
            describe=_describe,
        )
        if not summary:  # the world did not run (config error, crash): no figures to score
            raise RuntimeError(f"trial {run_dir.name}: the world wrote no summary; see its logs")
        trial = Trial(mode, team, run_dir, legs)
        score_trial(trial, summary, _read_events(run_dir / "events.jsonl"))
        reached = sum(leg.reached for leg in legs)
        console.print(
            f"  {reached}/{len(legs)} reached, {trial.obstacle_contacts} obstacle and "
            f"{trial.robot_contacts} robot contacts, sim {trial.sim_time_s:.0f} s in "
            f"{trial.wall_time_s:.0f} s wall ({trial.stop_reason})"
        )
        done.append(trial)

    cells = [
        cell_figures([t for t in done if (t.mode, t.team) == (mode, team)])
        for team in opts.teams
        for mode in opts.modes
    ]
    report = NavEvalReport(root, cells, done)
    atomic.write_text(root / "nav_eval.json", json.dumps(report.as_dict(), indent=1, default=str))
    return report


@dataclass(frozen=True)
class _TruthMap:
    """The truth grid in the shape ``save_map_server`` takes (blocked = occupied)."""

    geometry: Any  # robot_agent.mapping.grid.GridGeometry
    blocked: np.ndarray

    def state(self) -> np.ndarray:
        return np.where(self.blocked, 1, 0).astype(np.int8)
