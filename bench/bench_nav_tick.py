"""CPU-ms of a navigating robot's control tick, split by stage, on a training-profile map.

A robot drives a lawnmower path through a 30 x 30 m synthetic world (walls, crates, a rolling
ground; analytic scans of the training profile's 16 x 450 lidar at 5 Hz,
``robot_agent.mapping.synthetic``), one scan per control tick. Each tick the grid integrates the
scan (context, not a stage of the tick) and the navigation driver steps as in the agent: a new
``NavGrid`` every ``nav.grid_period_s`` (the map's derived layers brought up to date), the
obstacle memory, the costmap, DWA's local field and plan. Two teammates drive beside it. The
explorer's layer request (``traversability()``) comes every ``--plan-every`` ticks.

Stages are timed in CPU time of this process (the machine is shared: wall time says little).
The commands of every tick are printed as a digest, so two code versions on the same seed can
be checked for identical behaviour:

    .venv/bin/python bench/bench_nav_tick.py [--ticks 300] [--seed 1]
    PYTHONPATH=/some/other/tree .venv/bin/python bench/bench_nav_tick.py   # another version
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from robot_agent.behaviours import Observation
from robot_agent.behaviours.navigate import NavDriver
from robot_agent.behaviours.team import Teammate
from robot_agent.mapping import MappingConfig, OccupancyGrid, world_bounds
from robot_agent.mapping.synthetic import Box, GroundProfile, Scene, room, scan
from robot_agent.nav import Navigator
from robot_agent.nav.dwa import DWAPlanner
from robot_agent.nav.obstacle_memory import ObstacleMemory
from robot_agent.perception import MappedScan
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.geometry import planar_pose_matrix

SIZE_M = 30.0
SENSOR_Z = 0.3
DT = 0.2  # the training profile's control tick and lidar period
LANES = np.array([-12.0, -6.0, 0.0, 6.0, 12.0])


def world(seed: int) -> Scene:
    """Walls at +-15 m, 60 obstacles kept off the lanes, a rolling ground."""
    rng = np.random.default_rng(seed)
    half, n = SIZE_M / 2, 60
    # Centres off the lanes, then footprints and heights
    xy = rng.uniform(-half + 1.0, half - 1.0, (8 * n, 2))
    xy = xy[np.min(np.abs(xy[:, 1:2] - LANES), axis=1) >= 1.5][:n]
    foot = np.c_[rng.choice([0.6, 1.0, 1.8], n), rng.choice([0.4, 0.6, 1.0], n)]
    top = rng.choice([0.3, 1.1], n)
    lo, hi = np.c_[xy - foot / 2, np.zeros(n)], np.c_[xy + foot / 2, top]
    boxes = tuple(room((SIZE_M, SIZE_M))) + tuple(
        Box(tuple(a), tuple(b)) for a, b in zip(lo.tolist(), hi.tolist(), strict=True)
    )
    ground = GroundProfile(
        xs=tuple(np.linspace(-half, half, 9)), zs=tuple(0.3 * np.sin(np.linspace(0, 2 * np.pi, 9)))
    )
    return Scene(boxes=boxes, ground=ground)


def lawnmower(n: int, speed: float) -> np.ndarray:
    """n poses (x, y, yaw) DT apart at ``speed`` along the lanes, alternately +x and -x."""
    pts = []
    for k, y in enumerate(LANES):
        xs = (-13.0, 13.0) if k % 2 == 0 else (13.0, -13.0)
        pts += [(xs[0], y), (xs[1], y)]
    pts = np.array(pts)
    cum = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    s = np.minimum(speed * DT * np.arange(n), cum[-1])
    x, y = np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return np.stack([x, y, yaw], axis=-1)


class _Timer:
    """Wraps methods to sum their CPU-ms by stage name (nested stages count in both)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = defaultdict(float)

    def wrap(self, owner: Any, name: str, stage: str) -> None:
        inner: Callable[..., Any] = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            c0 = time.process_time()
            try:
                return inner(*args, **kwargs)
            finally:
                self.ms[stage] += (time.process_time() - c0) * 1e3

        setattr(owner, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=float, default=0.6, help="m/s along the path")
    ap.add_argument("--plan-every", type=int, default=5, help="ticks between layer requests")
    ap.add_argument("--warmup", type=int, default=10, help="ticks not timed (JIT, first map)")
    ap.add_argument("--cprofile", help="write a cProfile of the timed calls to this file")
    ap.add_argument("--scan-cache", help="npz file keeping the scans between runs")
    args = ap.parse_args()

    scene = world(args.seed)
    run_cfg = Config()
    cfg = MappingConfig(bounds=world_bounds((SIZE_M, SIZE_M)), sectors=225, gap_fill_deg=0.2)
    grid = OccupancyGrid(cfg)
    model = robot_model(run_cfg)
    nav_cfg = run_cfg.agent.nav.model_copy(update={"control_dt_s": DT})
    path = lawnmower(args.ticks, args.speed)
    mates = {"r2": SimpleNamespace(stamp=0.0, pose=(0.0, 0.0, 0.0))}
    team = SimpleNamespace(teammates=lambda: mates)
    driver = NavDriver(nav_cfg, model, team=team, robot="r1")

    timer = _Timer()
    timer.wrap(driver, "_nav_grid", "nav grid (layers, state, lone flags)")
    timer.wrap(driver, "scan_xy", "scan_xy + obstacle memory")
    timer.wrap(driver.navigator, "step", "Navigator.step")
    timer.wrap(driver.navigator, "_costmap", "  costmap")
    timer.wrap(driver.navigator.local, "local_field", "  DWA local_field")
    timer.wrap(driver.navigator.local, "plan", "  DWA plan")
    timer.wrap(driver.navigator, "_replan", "  A* replans")
    assert isinstance(driver.navigator, Navigator)
    assert isinstance(driver.navigator.local, DWAPlanner)
    assert isinstance(driver.memory, ObstacleMemory)

    scans = _scans(scene, path, args.scan_cache)
    prof = cProfile.Profile() if args.cprofile else None
    digest = hashlib.sha256()
    tick_ms: list[float] = []
    layers_ms: list[float] = []
    integrate_ms = 0.0
    for i in range(args.ticks):
        if i == args.warmup:
            timer.ms.clear()
            tick_ms.clear()
            layers_ms.clear()
            integrate_ms = 0.0
        now = DT * i
        x, y, yaw = path[i]
        z = SENSOR_Z + float(scene.ground.height(np.array([x]))[0])
        origin = np.array([x, y, z])
        pts, no_ret = scans[i]
        c0 = time.process_time()
        grid.integrate(pts, origin, no_return=no_ret)
        integrate_ms += (time.process_time() - c0) * 1e3
        pose = planar_pose_matrix(x, y, yaw)
        base = (pts - pose[:3, 3]) @ pose[:3, :3]
        assert grid.last_classes is not None
        per = SimpleNamespace(
            grid=grid,
            map_version=i,
            mapped=MappedScan(base, pts, origin, grid.last_classes),
            pose=pose,
            last_result=SimpleNamespace(time=now),
            odom=SimpleNamespace(pose_at=lambda _t, p=pose: p),
        )
        # A teammate driving the same lanes 3 m behind, and a goal 4 m ahead on the path
        j = max(i - int(3.0 / (args.speed * DT)), 0)
        mates["r2"] = Teammate(now, tuple(path[j]), None, None)
        k = min(i + int(4.0 / (args.speed * DT)), args.ticks - 1)
        if i % 25 == 0:
            driver.navigator.set_goal(path[k, 0], path[k, 1], None, hold_s=0.0, now=now)
        obs = Observation(now, object(), SimpleNamespace(v=args.speed, w=0.0), None, per)  # type: ignore[arg-type]
        if prof is not None and i >= args.warmup:
            prof.enable()
        c0 = time.process_time()
        v, w = driver.step(obs)
        tick_ms.append((time.process_time() - c0) * 1e3)
        digest.update(np.array([v, w]).tobytes())
        if i % args.plan_every == 0:
            c0 = time.process_time()
            grid.traversability()
            layers_ms.append((time.process_time() - c0) * 1e3)
        if prof is not None:
            prof.disable()
    digest.update(grid.traversability().tobytes())

    n = args.ticks - args.warmup
    print(f"grid {grid.shape}, {n} ticks timed, known {np.mean(grid.state() != -1):.0%}")
    print(f"integrate (context)                     {integrate_ms / n:7.2f} CPU-ms/tick")
    print(f"NavDriver.step                          {np.mean(tick_ms):7.2f} CPU-ms/tick")
    for stage, ms in timer.ms.items():
        print(f"  {stage:<38}{ms / n:7.2f} CPU-ms/tick")
    what = f"explorer layer request (every {args.plan_every})"
    print(f"{what:<40}{np.mean(layers_ms):7.2f} CPU-ms/call")
    print(f"digest {digest.hexdigest()[:16]}")
    if prof is not None:
        prof.dump_stats(args.cprofile)


def _scans(scene: Scene, path: np.ndarray, cache: str | None) -> list[tuple[np.ndarray, ...]]:
    """The scan of every pose of ``path`` (cast once, kept in ``cache`` if given)."""
    if cache and Path(cache).exists():
        with np.load(cache) as f:
            if len(f.files) == 2 * len(path):
                return [(f[f"p{i}"], f[f"n{i}"]) for i in range(len(path))]
    out = []
    for x, y, yaw in path:
        z = SENSOR_Z + float(scene.ground.height(np.array([x]))[0])
        out.append(scan(scene, (x, y, z), yaw=yaw, columns=450, max_range=100.0))
    if cache:
        arrays = {f"p{i}": p for i, (p, _) in enumerate(out)}
        arrays.update({f"n{i}": n for i, (_, n) in enumerate(out)})
        np.savez(cache, **arrays)
    return out


if __name__ == "__main__":
    main()
