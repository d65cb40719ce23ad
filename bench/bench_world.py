"""Print how long world generation, the truth grid and the PyBullet scene take per world size.

Run: ``.venv/bin/python bench/bench_world.py`` (prints only; nothing is asserted).
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import pybullet as p

from usar_swarm.base.config.models import ObstaclesConfig, TerrainConfig, WorldConfig
from world_server.world import generate_world, truth_grid
from world_server.world.scene import build_scene

JACKAL_RADIUS_M = 0.5 * math.hypot(0.508, 0.430)


def main() -> None:
    print(
        f"{'size':>6} {'terrain':>7} {'density':>7} {'got':>6} {'obst':>5} {'gen s':>6} "
        f"{'truth s':>7} {'scene s':>7} {'file kB':>7}"
    )
    for size in (20.0, 30.0, 40.0, 60.0):
        for slope, density in ((0.0, 0.06), (25.0, 0.06), (0.0, 0.2)):
            cfg = WorldConfig(
                size_m=(size, size),
                obstacles=ObstaclesConfig(density=density),
                terrain=TerrainConfig(max_slope_deg=slope),
            )
            t0 = time.perf_counter()
            spec = generate_world(cfg, seed=1, robot_radius_m=JACKAL_RADIUS_M)
            t1 = time.perf_counter()
            truth_grid(spec, resolution=0.1)
            t2 = time.perf_counter()
            cid = p.connect(p.DIRECT)
            build_scene(cid, spec)
            t3 = time.perf_counter()
            p.disconnect(physicsClientId=cid)
            with tempfile.TemporaryDirectory() as d:
                kb = spec.save(Path(d) / "w.json").stat().st_size / 1e3
            print(
                f"{size:6.0f} {slope:7.0f} {density:7.2f} {spec.info['density_achieved']:6.3f} "
                f"{len(spec.obstacles):5d} {t1 - t0:6.2f} {t2 - t1:7.2f} {t3 - t2:7.2f} "
                f"{kb:7.0f}"
            )


if __name__ == "__main__":
    main()
