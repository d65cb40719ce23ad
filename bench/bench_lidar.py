"""Lidar ray-casting throughput of each backend on a cluttered 30 x 30 m world.

The scene is built here with plain PyBullet calls, like the world generator's output: boundary
walls, a heightfield of smooth hills, about 100 boxes, cylinders and two-part compound obstacles,
and 6 robot-like multi-link bodies. Figures are rays per CPU second of this process (= per core:
every backend casts on the calling thread), the best of a few passes, so that other jobs on a
shared machine inflate them as little as they can. Each backend is timed on

- the static scene alone (the same world without its robots, the same rays);
- per-step fans: all 6 robots' columns of one physics step in one ``cast_fans`` call, which is
  how the world server casts;
- per-robot batches of one step and of a full sweep, one ``cast`` each.

``embree`` runs once per scene API (``direct``: Embree's C API called from numba, and
``embreex``: the binding's ``EmbreeScene.run``), both with the caster's default scenes, and
once more with the binding as it comes (``embreex`` with robust, medium-quality scenes) as a
reference, so one run compares them.

    .venv/bin/python bench/bench_lidar.py                    # every backend and API
    .venv/bin/python bench/bench_lidar.py --only embree      # skip the slow reference
    .venv/bin/python bench/bench_lidar.py --flat             # no heightfield
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from functools import partial

import numpy as np
import pybullet as p

from usar_swarm.base.config.models import LidarConfig
from world_server.sensors.casters import CASTERS, SCENE_APIS, Heightfield, make_caster
from world_server.sensors.lidar import BeamPattern

SIZE = 30.0


def build_world(
    cid: int, *, terrain: bool, with_robots: bool = True, seed: int = 0
) -> tuple[list[Heightfield], list[int]]:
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
    if not with_robots:
        return heightfields, []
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


Cast = Callable[[], np.ndarray]


def sweep_casts(caster, origins, bodies, *, batch_cols: int, fans: bool) -> tuple[list[Cast], int]:
    """One callable per cast of every robot's sweep in batches of ``batch_cols`` columns: a
    ``cast`` per robot and batch, or (``fans``) one ``cast_fans`` per batch for all robots.
    ``bodies`` are what each sensor is blind to (None: nothing). Returns them and their rays."""
    dirs = BeamPattern.from_config(LidarConfig()).directions  # (rings, cols, 3)
    cols = dirs.shape[1]
    casts: list[Cast] = []
    rays = 0
    for s in range(0, cols, batch_cols):
        d = np.ascontiguousarray(dirs[:, s : s + batch_cols].reshape(-1, 3))
        if fans:
            fan_d = np.concatenate([d] * len(origins))
            counts = [len(d)] * len(origins)
            casts.append(
                partial(
                    caster.cast_fans,
                    np.array(origins),
                    fan_d,
                    counts,
                    100.0,
                    exclude_robots=list(bodies),
                )
            )
        else:
            for o, body in zip(origins, bodies, strict=True):
                o_rep = np.ascontiguousarray(np.broadcast_to(o, d.shape))
                casts.append(partial(caster.cast, o_rep, d, 100.0, exclude_robot=body))
        rays += len(d) * len(origins)
    return casts, rays


def rays_per_cpu_s(casts: list[Cast], rays: int, *, repeats: int) -> float:
    """Rays per CPU second of this process over all ``casts``, the best of ``repeats`` passes
    (the machine is shared: CPU time is what other jobs inflate least)."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.process_time()
        for cast in casts:
            cast()
        best = max(best, rays / max(time.process_time() - t0, 1e-9))
    return best


def variants(only: str | None) -> list[tuple[str, str, dict]]:
    """(label, backend, options) of every backend, of ``embree`` once per scene API, and of
    ``embreex`` with its own robust medium-quality scenes (the binding as is, a reference)."""
    out = []
    for name in sorted(CASTERS):
        if name == "embree":
            out += [(f"embree/{api}", name, {"api": api}) for api in SCENE_APIS]
            out.append(("embree/embreex,robust", name, {"api": "embreex", "robust": True}))
        else:
            out.append((name, name, {}))
    return [v for v in out if only is None or only in v[0]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flat", action="store_true", help="plane floor instead of a heightfield")
    ap.add_argument("--repeats", type=int, default=5, help="passes per figure (best is kept)")
    ap.add_argument("--only", help="backends whose label contains this, e.g. embree/direct")
    args = ap.parse_args()
    cid = p.connect(p.DIRECT)
    heightfields, robots = build_world(cid, terrain=not args.flat)
    for _ in range(50):  # let the robots settle on the ground
        p.stepSimulation(physicsClientId=cid)
    # The same world without its robots: the static scene alone
    bare = p.connect(p.DIRECT)
    bare_heightfields, _ = build_world(bare, terrain=not args.flat, with_robots=False)
    step_cols = 90  # 1800 columns over 20 physics steps of 5 ms at 10 Hz
    origins = sensor_origins(cid, robots)
    print(
        f"scene: {p.getNumBodies(physicsClientId=cid)} bodies, "
        f"{'flat' if args.flat else 'heightfield'} ground, 6 robots; M rays per CPU second"
    )
    for label, name, options in variants(args.only):
        t = time.process_time()
        hf = {"heightfields": heightfields} if name == "embree" else {}
        caster = make_caster(name, cid, robots=robots, **options, **hf)
        sync = time.process_time() - t
        hf = {"heightfields": bare_heightfields} if name == "embree" else {}
        static = make_caster(name, bare, robots=[], **options, **hf)
        for c in (caster, static):  # warm-up (numba compile)
            c.cast(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), 10.0)
        reps = args.repeats if name == "embree" else 1
        blind = [None] * len(origins)
        figures = {
            "static scene, full sweeps (28,800 rays)": (static, blind, 1800, False),
            f"per-step fans, 6 robots ({6 * step_cols * 16} rays)": (caster, robots, 90, True),
            f"per-step batches, one robot ({step_cols * 16} rays)": (caster, robots, 90, False),
            "full sweeps, one robot (28,800 rays)": (caster, robots, 1800, False),
        }
        tris = getattr(caster, "static_triangles", None)
        print(
            f"{label:22s} sync {sync * 1e3:7.1f} ms CPU"
            + (f", {tris} static triangles" * bool(tris))
        )
        for what, (c, bodies, cols, fans) in figures.items():
            casts, rays = sweep_casts(c, origins, bodies, batch_cols=cols, fans=fans)
            print(f"        {what}: {rays_per_cpu_s(casts, rays, repeats=reps) / 1e6:6.2f}")
        upd = float("inf")
        for _ in range(5):
            t = time.process_time()
            for _ in range(40):
                caster.update_dynamic()
            upd = min(upd, (time.process_time() - t) / 40)
        print(f"        update_dynamic (6 robots): {upd * 1e3:.3f} ms CPU")
    p.disconnect(physicsClientId=bare)
    p.disconnect(physicsClientId=cid)


if __name__ == "__main__":
    main()
