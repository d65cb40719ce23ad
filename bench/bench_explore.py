"""CPU-ms of the planning side on a 60 x 60 m map: traversability requests and
explore plans, the two costs that grow with the world rather than with the lidar.

Two robots map a 60 x 60 m synthetic world (walls, crates, a rolling ground; analytic scans of
the training profile's 16 x 450 lidar, ``robot_agent.mapping.synthetic``) along two lawnmower
paths. After every scan of the first robot its grid is asked for ``traversability()``, as the
navigation driver does every tick; every ``--plan-every`` scans the ``explore`` behaviour plans
on that grid plus a team map (the fused tri-state of both robots, refreshed every
``--team-every`` plans, the exchange's rate). Only those requests are timed, in CPU time of this
process (the machine is shared: wall time says little). The goals chosen are printed as a
digest, so runs of two code versions on the same seed can be checked for identical decisions.

    .venv/bin/python bench/bench_explore.py [--scans 200] [--seed 1]
    PYTHONPATH=/some/other/tree .venv/bin/python bench/bench_explore.py   # another version
"""

from __future__ import annotations

import argparse
import hashlib
import time
from types import SimpleNamespace

import numpy as np

from robot_agent.behaviours import Observation
from robot_agent.behaviours.explore import Explore
from robot_agent.behaviours.team import TeamSnapshot
from robot_agent.mapping import MappingConfig, OccupancyGrid, world_bounds
from robot_agent.mapping.synthetic import Box, GroundProfile, Scene, room, scan
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.geometry import planar_pose_matrix

SIZE_M = 60.0
SENSOR_Z = 0.3
SIZES = {  # footprint x, y and height (m), roughly the world server's obstacle kinds
    "crate": (0.6, 0.6, 0.6),
    "garbage_bin": (0.6, 0.6, 1.1),
    "bookshelf": (1.0, 0.4, 1.8),
    "dumpster": (1.8, 1.0, 1.4),
    "rubble": (1.2, 1.2, 0.3),
}


def world(seed: int) -> Scene:
    """Walls at +-30 m, 200 obstacles kept off the two paths' lanes, a rolling ground."""
    rng = np.random.default_rng(seed)
    boxes = list(room((SIZE_M, SIZE_M)))
    kinds = list(SIZES)
    half = SIZE_M / 2
    while len(boxes) < 204:
        sx, sy, h = SIZES[kinds[rng.integers(len(kinds))]]
        x, y = rng.uniform(-half + 1.0, half - 1.0, 2)
        if np.min(np.abs(y - LANES)) < 1.5:
            continue
        boxes.append(Box((x - sx / 2, y - sy / 2, 0.0), (x + sx / 2, y + sy / 2, h)))
    xs = tuple(np.linspace(-half, half, 13))
    zs = tuple(0.4 * np.sin(np.linspace(0, 3 * np.pi, 13)))
    return Scene(boxes=tuple(boxes), ground=GroundProfile(xs=xs, zs=zs))


LANES = np.array([-25.0, -15.0, -5.0, 5.0, 15.0, 25.0])


def lawnmower(lanes: np.ndarray, n: int) -> np.ndarray:
    """n poses (x, y, yaw) along lanes driven alternately +x and -x, turning at the walls."""
    pts = []
    for k, y in enumerate(lanes):
        xs = (-27.0, 27.0) if k % 2 == 0 else (27.0, -27.0)
        pts += [(xs[0], y), (xs[1], y)]
    pts = np.array(pts)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.linspace(0, seg.sum(), n)
    cum = np.concatenate([[0], np.cumsum(seg)])
    x, y = np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return np.stack([x, y, yaw], axis=-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scans", type=int, default=200, help="scans per robot")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--plan-every", type=int, default=5, help="scans between plans (1 s)")
    ap.add_argument("--team-every", type=int, default=2, help="plans between team-map updates")
    args = ap.parse_args()

    scene = world(args.seed)
    ground = scene.ground
    cfg = MappingConfig(bounds=world_bounds((SIZE_M, SIZE_M)), sectors=225)
    own, mate = OccupancyGrid(cfg), OccupancyGrid(cfg)
    paths = (lawnmower(LANES[:3], args.scans), lawnmower(LANES[3:][::-1], args.scans))
    run_cfg = Config()
    behaviour = Explore(
        nav_cfg=run_cfg.agent.nav, model=robot_model(run_cfg), explore_cfg=run_cfg.agent.explore
    )
    team = SimpleNamespace(snapshot=None, team_map=lambda: team.snapshot, teammates=lambda: {})
    behaviour.team = team

    # Time the team-map merge inside the plan too
    merged_ms: list[float] = []
    inner = behaviour._merged

    def timed_merged(grid: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
        t0 = time.process_time()
        out = inner(grid)
        merged_ms.append((time.process_time() - t0) * 1e3)
        return out

    behaviour._merged = timed_merged  # type: ignore[method-assign]

    integrate_ms, trav_ms, plan_ms, goals = [], [], [], []
    plans = 0
    for i in range(args.scans):
        for grid, path in ((own, paths[0]), (mate, paths[1])):
            x, y, yaw = path[i]
            origin = np.array([x, y, SENSOR_Z + float(ground.height(x))])
            pts, no_ret = scan(scene, tuple(origin), yaw=yaw, columns=450, max_range=100.0)
            t0 = time.process_time()
            grid.integrate(pts, origin, no_return=no_ret)
            if grid is own:
                integrate_ms.append((time.process_time() - t0) * 1e3)
        # The navigation driver's request, every tick
        t0 = time.process_time()
        own.traversability()
        trav_ms.append((time.process_time() - t0) * 1e3)
        if i % args.plan_every:
            continue
        # The team map as the exchange holds it: both robots' evidence, at its own rate
        if plans % args.team_every == 0:
            fused = own.log_odds + mate.log_odds
            state = np.full(fused.shape, -1, np.int8)
            state[fused < cfg.free_log_odds] = 0
            state[fused > cfg.occupied_log_odds] = 1
            team.snapshot = TeamSnapshot(state, own.origin, own.resolution)
        plans += 1
        x, y, yaw = paths[0][i]
        per = SimpleNamespace(grid=own, pose=planar_pose_matrix(x, y, yaw), map_version=i)
        t0 = time.process_time()
        behaviour._plan(Observation(0.2 * i, None, None, None, per))
        plan_ms.append((time.process_time() - t0) * 1e3)
        g = behaviour.goal
        goals.append(None if g is None else (g.id, g.xy, round(g.utility, 9)))

    def stats(name: str, ms: list[float]) -> None:
        half = np.asarray(ms[len(ms) // 2 :])  # the second half: a big map
        print(
            f"{name:<28} CPU-ms mean {np.mean(ms):7.2f}   second half mean {half.mean():7.2f}"
            f"  median {np.median(half):7.2f}  (n={len(ms)})"
        )

    known = float((own.state() != -1).mean())
    print(f"grid {own.shape}, own map known {known:.0%}, {plans} plans")
    stats("integrate (context)", integrate_ms)
    stats("traversability request", trav_ms)
    stats("explore plan", plan_ms)
    stats("  of which team-map merge", merged_ms)
    digest = hashlib.sha256(repr(goals).encode()).hexdigest()[:16]
    trav = hashlib.sha256(own.traversability().tobytes()).hexdigest()[:16]
    print(f"goals digest {digest}  ({sum(g is not None for g in goals)} goals)")
    print(f"final traversability digest {trav}")


if __name__ == "__main__":
    main()
