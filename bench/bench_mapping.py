"""Milliseconds per full VLP-16 scan (16 x 1800 = 28,800 points) for the occupancy mapper.

A 30 x 30 m world with boundary walls, about 60 obstacles of the world's kinds and a rolling
ground profile; the robot drives 6 m at 1 m/s (a scan every 0.1 m). Scans are generated first
(analytically, ``robot_agent.mapping.synthetic``), then only ``integrate`` is timed. CPU time
of this thread is printed next to wall time because the 2-core machine is shared.

    .venv/bin/python bench/bench_mapping.py [--scans 60] [--noise 0.03] [--yaw 0.3]

``--yaw`` turns the robot (and its drive) off the x axis: at yaw 0 every other beam of the
1800 lies on one of the 900 classification sectors' borders, the classifier's slow case.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from robot_agent.mapping import MappingConfig, OccupancyGrid, world_bounds
from robot_agent.mapping.synthetic import Box, GroundProfile, Scene, room, scan

SIZES = {  # footprint x, y and height (m), roughly the world server's obstacle kinds
    "crate": (0.6, 0.6, 0.6),
    "garbage_bin": (0.6, 0.6, 1.1),
    "traffic_cone": (0.35, 0.35, 0.5),
    "bookshelf": (1.0, 0.4, 1.8),
    "dumpster": (1.8, 1.0, 1.4),
    "rubble": (1.2, 1.2, 0.3),
}


def world(seed: int, size: float = 30.0) -> Scene:
    rng = np.random.default_rng(seed)
    boxes = list(room((size, size)))
    kinds = list(SIZES)
    while len(boxes) < 64:
        sx, sy, h = SIZES[kinds[rng.integers(len(kinds))]]
        x, y = rng.uniform(-size / 2 + 1.5, size / 2 - 1.5, 2)
        if abs(y) < 2.0:  # keep the robot's lane clear
            continue
        boxes.append(Box((x, y, -2.0), (x + sx, y + sy, h)))
    # Rolling ground along x: up to 15 degrees, with one 30-degree bank
    ground = GroundProfile(
        xs=(-15.0, -8.0, -5.0, -2.0, 4.0, 6.0, 9.0, 9.6, 15.0),
        zs=(0.0, 0.0, 0.5, 0.3, 0.3, 0.0, 0.0, 0.35, 0.35),
    )
    return Scene(boxes=tuple(boxes), ground=ground)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=60)
    parser.add_argument("--noise", type=float, default=0.03)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--yaw", type=float, default=0.0, help="heading of the drive (rad)")
    args = parser.parse_args()

    scene = world(args.seed)
    rng = np.random.default_rng(args.seed)
    s = -3.0 + 0.1 * np.arange(args.scans)
    xs, ys = s * np.cos(args.yaw), s * np.sin(args.yaw)
    poses = [
        np.array([x, y, float(scene.ground.height(np.array([x]))[0]) + 0.3])
        for x, y in zip(xs, ys, strict=True)
    ]
    scans = [scan(scene, p, yaw=args.yaw, noise_std=args.noise, rng=rng) for p in poses]
    n_points = len(scans[0][0])

    grid = OccupancyGrid(MappingConfig(bounds=world_bounds((30.0, 30.0))))
    t0 = time.perf_counter()
    grid.integrate(scans[0][0], poses[0], no_return=scans[0][1])
    first = time.perf_counter() - t0

    wall, cpu = [], []
    for (pts, no_ret), origin in zip(scans, poses, strict=True):
        w0, c0 = time.perf_counter(), time.thread_time()
        stats = grid.integrate(pts, origin, no_return=no_ret)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)

    w0, c0 = time.perf_counter(), time.thread_time()
    trav = grid.traversability()
    trav_cpu, trav_wall = time.thread_time() - c0, time.perf_counter() - w0

    def ms(a: list[float], q: float) -> float:
        return 1e3 * float(np.percentile(a, q))

    print(f"grid {grid.shape[1]} x {grid.shape[0]} cells at {grid.resolution} m, "
          f"{n_points} points per scan, {args.scans} scans, "
          f"noise {args.noise} m, yaw {args.yaw}")  # fmt: skip
    print(f"first call (JIT compile or cache load): {first * 1e3:.0f} ms")
    print(f"integrate  cpu ms/scan: median {ms(cpu, 50):.2f}  p90 {ms(cpu, 90):.2f}  "
          f"max {ms(cpu, 100):.2f}")  # fmt: skip
    print(f"integrate wall ms/scan: median {ms(wall, 50):.2f}  p90 {ms(wall, 90):.2f}")
    print(f"traversability (lazy, whole grid): cpu {trav_cpu * 1e3:.1f} ms, "
          f"wall {trav_wall * 1e3:.1f} ms")  # fmt: skip
    print(f"last scan: {stats.classes}, hit cells {stats.hit_cells}, "
          f"miss cells {stats.miss_cells}")  # fmt: skip
    state = grid.state()
    print(f"map: {np.mean(state == 1):.3%} occupied, {np.mean(state == 0):.3%} free, "
          f"{np.mean(trav == 0):.3%} not traversable")  # fmt: skip


if __name__ == "__main__":
    main()
