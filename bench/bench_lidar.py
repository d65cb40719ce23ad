"""Lidar ray-casting throughput of each backend on a cluttered 30 x 30 m world.

The scene is built here with plain PyBullet calls, like the world generator's output: boundary
walls, a heightfield of smooth hills, about 100 boxes, cylinders and two-part compound obstacles,
and 6 robot-like multi-link bodies. Every figure is for one thread.

    .venv/bin/python bench/bench_lidar.py            # full VLP-16 (16 x 1800)
    .venv/bin/python bench/bench_lidar.py --flat     # no heightfield
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import pybullet as p

from usar_swarm.config.models import LidarConfig
from world_server.sensors.casters import CASTERS, Heightfield, make_caster
from world_server.sensors.lidar import BeamPattern

SIZE = 30.0


def build_world(cid: int, *, terrain: bool, seed: int = 0) -> tuple[list[Heightfield], list[int]]:
    rng = np.random.default_rng(seed)
    quat = p.getQuaternionFromEuler
    heightfields = []
    if terrain:
        # Hills on a 0.25 m grid, as TerrainConfig's default resolution
        n, res = int(SIZE / 0.25) + 1, 0.25
        g = (np.arange(n) - (n - 1) / 2) * res
        gx, gy = np.meshgrid(g, g)
        h = np.zeros_like(gx)
        for _ in range(30):
            cx, cy, s = rng.uniform(-15, 15), rng.uniform(-15, 15), rng.uniform(1.5, 3.0)
            h += rng.uniform(0.1, 0.6) * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * s * s))
        data = h.ravel()
        shape = p.createCollisionShape(
            p.GEOM_HEIGHTFIELD,
            meshScale=(res, res, 1.0),
            heightfieldData=data.tolist(),
            numHeightfieldRows=n,
            numHeightfieldColumns=n,
            physicsClientId=cid,
        )
        body = p.createMultiBody(
            0, shape, basePosition=(0, 0, (data.max() + data.min()) / 2), physicsClientId=cid
        )
        heightfields.append(Heightfield(body, data, n, n, (res, res, 1.0)))
    else:
        p.createMultiBody(
            0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid
        )
    # Boundary walls
    for x, y, hx, hy in (
        (SIZE / 2, 0, 0.1, SIZE / 2),
        (-SIZE / 2, 0, 0.1, SIZE / 2),
        (0, SIZE / 2, SIZE / 2, 0.1),
        (0, -SIZE / 2, SIZE / 2, 0.1),
    ):
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=(hx, hy, 0.75), physicsClientId=cid)
        p.createMultiBody(0, shape, basePosition=(x, y, 0.75), physicsClientId=cid)
    # About 100 obstacles: boxes, cylinders, two-part compounds
    for k in range(100):
        x, y, yaw = rng.uniform(-14, 14), rng.uniform(-14, 14), rng.uniform(-math.pi, math.pi)
        if k % 3 == 0:
            he = rng.uniform(0.2, 1.0, 3)
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=cid)
            z = he[2]
        elif k % 3 == 1:
            r, hgt = rng.uniform(0.2, 0.6), rng.uniform(0.5, 1.5)
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=r, height=hgt, physicsClientId=cid
            )
            z = hgt / 2
        else:
            shape = p.createCollisionShapeArray(
                shapeTypes=[p.GEOM_BOX, p.GEOM_CYLINDER],
                halfExtents=[[0.8, 0.3, 0.6], [0, 0, 0]],
                radii=[0, 0.3],
                lengths=[0, 1.0],
                collisionFramePositions=[[0, 0, 0.6], [1.1, 0, 0.5]],
                collisionFrameOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
                physicsClientId=cid,
            )
            z = 0.0
        p.createMultiBody(
            0, shape, basePosition=(x, y, z), baseOrientation=quat((0, 0, yaw)), physicsClientId=cid
        )
    # Six robots: base box, four wheels, a mast
    base = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.25, 0.21, 0.09), physicsClientId=cid)
    wheel = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.1, height=0.05, physicsClientId=cid)
    mast = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.05, 0.05, 0.1), physicsClientId=cid)
    side = quat((math.pi / 2, 0, 0))
    robots = []
    for k in range(6):
        robots.append(
            p.createMultiBody(
                17.0,
                base,
                basePosition=(-10 + 4 * k, rng.uniform(-10, 10), 1.0),
                linkMasses=[0.5] * 4 + [0.2],
                linkCollisionShapeIndices=[wheel] * 4 + [mast],
                linkVisualShapeIndices=[-1] * 5,
                linkPositions=[
                    (0.13, 0.24, -0.06),
                    (0.13, -0.24, -0.06),
                    (-0.13, 0.24, -0.06),
                    (-0.13, -0.24, -0.06),
                    (0.12, 0.0, 0.19),
                ],
                linkOrientations=[side] * 4 + [(0, 0, 0, 1)],
                linkInertialFramePositions=[(0, 0, 0)] * 5,
                linkInertialFrameOrientations=[(0, 0, 0, 1)] * 5,
                linkParentIndices=[0] * 5,
                linkJointTypes=[p.JOINT_REVOLUTE] * 4 + [p.JOINT_FIXED],
                linkJointAxis=[(0, 0, 1)] * 5,
                physicsClientId=cid,
            )
        )
    return heightfields, robots


def sensor_origins(cid: int, robots: list[int]) -> list[np.ndarray]:
    return [
        np.asarray(p.getBasePositionAndOrientation(r, physicsClientId=cid)[0]) + (0, 0, 0.3)
        for r in robots
    ]


def bench(caster, cid: int, robots: list[int], *, batch_cols: int, repeats: int) -> float:
    """Rays per second casting every robot's sweep in batches of ``batch_cols`` columns; the
    best of ``repeats`` passes, since the machine is shared with other processes."""
    dirs = BeamPattern.from_config(LidarConfig()).directions  # (rings, cols, 3)
    cols = dirs.shape[1]
    origins = sensor_origins(cid, robots)
    best = 0.0
    for _ in range(repeats):
        rays, t0 = 0, time.perf_counter()
        for body, o in zip(robots, origins, strict=True):
            for s in range(0, cols, batch_cols):
                d = dirs[:, s : s + batch_cols].reshape(-1, 3)
                caster.cast(np.broadcast_to(o, d.shape), d, 100.0, exclude_robot=body)
                rays += len(d)
        best = max(best, rays / (time.perf_counter() - t0))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flat", action="store_true", help="plane floor instead of a heightfield")
    ap.add_argument("--repeats", type=int, default=5, help="passes for embree (best is kept)")
    args = ap.parse_args()
    cid = p.connect(p.DIRECT)
    heightfields, robots = build_world(cid, terrain=not args.flat)
    for _ in range(50):  # let the robots settle on the ground
        p.stepSimulation(physicsClientId=cid)
    step_cols = 90  # 1800 columns over 20 physics steps of 5 ms at 10 Hz
    print(
        f"scene: {p.getNumBodies(physicsClientId=cid)} bodies, "
        f"{'flat' if args.flat else 'heightfield'} ground, 6 robots"
    )
    for name in sorted(CASTERS):
        t = time.perf_counter()
        caster = make_caster(
            name, cid, robots=robots, **({"heightfields": heightfields} if name == "embree" else {})
        )
        sync = time.perf_counter() - t
        caster.cast(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), 10.0)  # warm-up (numba compile)
        reps = args.repeats if name == "embree" else 1
        full = bench(caster, cid, robots, batch_cols=1800, repeats=reps)
        step = bench(caster, cid, robots, batch_cols=step_cols, repeats=reps)
        upd = float("inf")
        for _ in range(5):
            t = time.perf_counter()
            for _ in range(40):
                caster.update_dynamic()
            upd = min(upd, (time.perf_counter() - t) / 40)
        extra = f", {caster.static_triangles} static triangles" if name == "embree" else ""
        print(f"{name:7s} sync {sync * 1e3:7.1f} ms{extra}")
        print(f"        full sweep batches (28,800 rays): {full / 1e6:6.2f} M rays/s")
        print(f"        per-step batches ({step_cols * 16} rays): {step / 1e6:6.2f} M rays/s")
        print(f"        update_dynamic (6 robots): {upd * 1e3:.3f} ms")
    p.disconnect(physicsClientId=cid)


if __name__ == "__main__":
    main()
