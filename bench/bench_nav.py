"""Timings of the navigation cores on this machine (not a test: numbers are printed).

    .venv/bin/python bench/bench_nav.py [--size 600] [--repeat 20]

* costmap build over an N x N grid (0.1 m cells) with random box obstacles,
* A* corner to corner on it: first call (numba compile, or load from its on-disk cache) and warm,
* DWA step with a realistic obstacle load (a 2D lidar ring of points plus lethal cells and two
  teammates), and a full ``Navigator.step`` (costmap reused, as with an unchanged grid version).

Every figure is the median (and max) wall time and, beside it, the median CPU time of the
process (``time.process_time``: the machine is shared, and wall time there measures the load
as much as the code). The issue's targets (A* under 50 ms, DWA step under 5 ms) are checked
against the CPU figure.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np


def _timed(fn: Callable[[], object], repeat: int) -> tuple[float, float, float]:
    """(median wall ms, max wall ms, median CPU ms) of ``repeat`` calls."""
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
    return statistics.median(wall), max(wall), statistics.median(cpu)


def _world(size: int, rng: np.random.Generator) -> np.ndarray:
    state = np.zeros((size, size), np.int8)
    for _ in range(int(1.5 * size)):
        r, c = rng.integers(0, size, 2)
        h, w = rng.integers(2, 12, 2)
        state[r : r + h, c : c + w] = 1
    state[:15, :15] = 0
    state[-15:, -15:] = 0
    return state


def _ring_scan(state: np.ndarray, pose: np.ndarray, res: float, beams: int = 1800) -> np.ndarray:
    """A 2D lidar by ray marching the grid: one point per beam that hits within 10 m."""
    ang = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    r = np.arange(0.0, 10.0, res / 2)
    xy = pose[:2] + r[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], -1)[:, None, :]
    ij = np.floor(xy / res).astype(int)
    inside = (ij >= 0).all(-1) & (ij[..., 0] < state.shape[1]) & (ij[..., 1] < state.shape[0])
    hit = np.zeros(inside.shape, bool)
    hit[inside] = state[ij[..., 1][inside], ij[..., 0][inside]] == 1
    first = np.argmax(hit, axis=1)
    has = hit.any(axis=1)
    return xy[np.arange(beams)[has], first[has]]


def main(size: int, repeat: int) -> None:
    from robot_agent.nav import DWAPlanner, NavConfig, NavGrid, Navigator, RobotLimits
    from robot_agent.nav.astar import astar_cells
    from robot_agent.nav.costmap import LETHAL, build_costmap

    rng = np.random.default_rng(0)
    res = 0.1
    limits = RobotLimits(0.5 * (0.508**2 + 0.430**2) ** 0.5, 2.0, 4.0, 2.0, 6.0)
    cfg = NavConfig()
    state = _world(size, rng)
    trav = np.ones_like(state, bool)

    def costmap() -> np.ndarray:
        return build_costmap(
            state,
            trav,
            resolution=res,
            robot_radius=limits.radius_m,
            inflation_radius=cfg.inflation_radius_m,
            cost_scaling=cfg.cost_scaling_factor,
            unknown_cost=cfg.unknown_cost,
        )

    med, worst, cpu = _timed(costmap, repeat)
    cost = costmap()
    print(
        f"costmap {size}x{size}: {med:.2f} ms median, {worst:.2f} ms max, cpu {cpu:.2f} ms "
        f"({(cost >= 253).mean():.0%} blocked)"
    )

    start, goal = (5, 5), (size - 5, size - 5)
    t0 = time.perf_counter()
    found = astar_cells(cost, start, goal, cost_weight=cfg.cost_weight)
    first = (time.perf_counter() - t0) * 1e3
    assert found is not None, "no corner-to-corner path in this random world"
    med, worst, cpu = _timed(
        lambda: astar_cells(cost, start, goal, cost_weight=cfg.cost_weight), repeat
    )
    print(
        f"A* corner to corner: first call {first:.0f} ms (compile or cache load), "
        f"warm {med:.1f} ms median / {worst:.1f} ms max, cpu {cpu:.1f} ms "
        f"[target 50 ms: {'ok' if cpu < 50 else 'OVER'}], {found[2]} cells expanded, "
        f"path {len(found[0])} cells"
    )
    for hw in (1.5, 3.0):
        med, _, cpu = _timed(
            lambda hw=hw: astar_cells(
                cost, start, goal, cost_weight=cfg.cost_weight, heuristic_weight=hw
            ),
            repeat,
        )
        print(f"  weighted A* (heuristic x{hw}): {med:.1f} ms median, cpu {cpu:.1f} ms")

    # DWA: a robot in the middle of the world, moving, with a lidar ring around it
    free = np.argwhere(cost == 0)
    cell = free[np.argmin(np.abs(free - size // 2).sum(axis=1))]
    pose = np.array([(cell[1] + 0.5) * res, (cell[0] + 0.5) * res, 0.3])
    scan = _ring_scan(state, pose, res)
    mates = pose[:2] + np.array([[1.5, 0.5], [-1.0, 2.0]])
    path = pose[:2] + np.linspace(0, 4, 40)[:, None] * np.array([np.cos(0.3), np.sin(0.3)])
    dwa = DWAPlanner(cfg, limits)
    lethal = cost == LETHAL

    def dwa_step() -> object:
        field = dwa.local_field(
            pose[:2],
            scan_xy=scan,
            teammates_xy=mates,
            lethal=lethal,
            origin=(0.0, 0.0),
            resolution=res,
        )
        return dwa.plan(pose=pose, velocity=(0.4, 0.0), path_xy=path, field=field)

    dwa_step()
    med, worst, cpu = _timed(dwa_step, repeat)
    out = dwa_step()
    print(
        f"DWA step ({len(scan)} scan points, 2 teammates, {out.n_samples} samples x "
        f"{len(dwa.times)} poses): {med:.2f} ms median / {worst:.2f} ms max, cpu {cpu:.2f} ms "
        f"[target 5 ms: {'ok' if cpu < 5 else 'OVER'}], mode {out.mode}"
    )

    nav = Navigator(cfg, limits)
    grid = NavGrid(state, trav, (0.0, 0.0), res, version=0)
    nav.set_goal(*(pose[:2] + [3.0, 1.0]))
    nav.step(0.0, pose, (0.4, 0.0), grid, scan, mates)
    ticks = iter(range(1, 10_000))
    med, worst, cpu = _timed(
        lambda: nav.step(0.1 * next(ticks), pose, (0.4, 0.0), grid, scan, mates), repeat
    )
    print(
        f"Navigator.step (costmap reused, replans every {cfg.replan_period_s} s): "
        f"{med:.2f} ms median / {worst:.2f} ms max, cpu {cpu:.2f} ms"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=600, help="grid side in cells")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    main(args.size, args.repeat)
