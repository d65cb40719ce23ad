"""The VLP-16 sweep and its two ray casters, against real PyBullet (DIRECT) scenes.

Ground truth is analytic where the geometry allows it (a box room), and ``rayTestBatch`` (the
``bullet`` backend) where it does not: the ``embree`` mirror must agree with it ray for ray.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config.models import LidarConfig
from usar_swarm.base.geometry import pose_matrix, scan_to_points
from usar_swarm.base.messages import Scan
from world_server.sensors.casters import CASTERS, Heightfield, make_caster
from world_server.sensors.casters.bullet_scene import all_bodies
from world_server.sensors.lidar import BeamPattern, LidarSweep

BACKENDS = sorted(CASTERS)


# --------------------------------------------------------------------------- scene helpers


def add_box(
    cid: int,
    half: tuple[float, float, float],
    pos: tuple[float, float, float],
    *,
    yaw: float = 0.0,
    mass: float = 0.0,
) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    return p.createMultiBody(
        mass,
        shape,
        basePosition=pos,
        baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
        physicsClientId=cid,
    )


def add_cylinder(cid: int, radius: float, height: float, pos: tuple[float, float, float]) -> int:
    shape = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=cid
    )
    return p.createMultiBody(0, shape, basePosition=pos, physicsClientId=cid)


def add_robot(cid: int, x: float, y: float) -> int:
    """A robot-like multi-link body: a base box, two wheel cylinders and a mast box on joints,
    with inertial frames offset from the link frames (so frame handling is exercised)."""
    base = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.3, 0.2, 0.1), physicsClientId=cid)
    wheel = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.12, height=0.06, physicsClientId=cid)
    mast = p.createCollisionShape(
        p.GEOM_BOX,
        halfExtents=(0.06, 0.06, 0.2),
        collisionFramePosition=(0.0, 0.0, 0.1),
        physicsClientId=cid,
    )
    side = p.getQuaternionFromEuler((math.pi / 2, 0, 0))
    return p.createMultiBody(
        10.0,
        base,
        basePosition=(x, y, 0.4),
        baseInertialFramePosition=(0.03, -0.01, 0.0),
        linkMasses=[1.0, 1.0, 0.5],
        linkCollisionShapeIndices=[wheel, wheel, mast],
        linkVisualShapeIndices=[-1, -1, -1],
        linkPositions=[(0.15, 0.25, -0.05), (0.15, -0.25, -0.05), (-0.1, 0.0, 0.1)],
        linkOrientations=[side, side, (0, 0, 0, 1)],
        linkInertialFramePositions=[(0, 0, 0.01), (0, 0, -0.01), (0.02, 0.01, 0.05)],
        linkInertialFrameOrientations=[
            (0, 0, 0, 1),
            (0, 0, 0, 1),
            p.getQuaternionFromEuler((0.1, 0, 0)),
        ],
        linkParentIndices=[0, 0, 0],
        linkJointTypes=[p.JOINT_REVOLUTE] * 3,
        linkJointAxis=[(0, 0, 1), (0, 0, 1), (0, 1, 0)],
        physicsClientId=cid,
    )


def place_robot(cid: int, body: int, x: float, y: float, yaw: float, joints: float) -> None:
    p.resetBasePositionAndOrientation(
        body, (x, y, 0.45), p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=cid
    )
    for j, q in enumerate((joints, -joints, 0.5 * joints)):
        p.resetJointState(body, j, q, physicsClientId=cid)


def ray_box_entry(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact distance to an axis-aligned box from outside (slab method); inf if missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)


# The analytic room: walls 10 x 8 m inside, 1.5 m high (upper beams escape), a plane floor,
# a box obstacle and a thin post nearer than min_range
ROOM_BOXES = [
    ((5.0, -5.0, 0.0), (5.2, 5.0, 1.5)),  # +x wall, inner face x = 5
    ((-5.2, -5.0, 0.0), (-5.0, 5.0, 1.5)),  # -x wall
    ((-5.0, 4.0, 0.0), (5.0, 4.2, 1.5)),  # +y wall
    ((-5.0, -4.2, 0.0), (5.0, -4.0, 1.5)),  # -y wall
    ((1.0, 1.0, 0.0), (2.0, 1.6, 1.2)),  # obstacle
    ((0.1, -0.45, 0.0), (0.2, -0.35, 2.0)),  # post 0.3 m from the sensor
]
SENSOR = (0.3, -0.2, 0.8, 0.0, 0.0, 0.4)  # x, y, z, roll, pitch, yaw


def build_room(cid: int) -> None:
    p.createMultiBody(
        0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid
    )
    for lo, hi in ROOM_BOXES:
        lo_, hi_ = np.array(lo), np.array(hi)
        add_box(cid, tuple((hi_ - lo_) / 2), tuple((hi_ + lo_) / 2))


def room_truth(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    o = np.broadcast_to(origin, dirs.shape)
    t = np.stack([ray_box_entry(o, dirs, np.array(lo), np.array(hi)) for lo, hi in ROOM_BOXES])
    with np.errstate(divide="ignore"):
        floor = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
    return np.minimum(t.min(0), floor)


def full_sweep(sweep: LidarSweep, caster, pose: np.ndarray, *, dt: float = 1 / 240):
    """Run physics steps from t = 0 until the first sweep completes."""
    t, scan = 0.0, None
    while scan is None:
        scan = sweep.step(t, dt, pose, caster)
        t += dt
    return scan


# --------------------------------------------------------------------------- (a) analytic


def test_beam_pattern_matches_the_config() -> None:
    cfg = LidarConfig()
    pat = BeamPattern.from_config(cfg)
    assert pat.directions.shape == (16, 1800, 3)
    np.testing.assert_allclose(np.degrees(pat.elevation), np.arange(-15, 16, 2))
    np.testing.assert_allclose(np.linalg.norm(pat.directions, axis=-1), 1.0)
    np.testing.assert_allclose(np.diff(pat.azimuth), 2 * np.pi / 1800)
    assert pat.period == pytest.approx(0.1)
    np.testing.assert_allclose(pat.col_time[[0, -1]], [0.0, 0.1 - 0.1 / 1800])


@pytest.mark.parametrize("backend", BACKENDS)
def test_ranges_match_the_analytic_room(client: int, backend: str) -> None:
    build_room(client)
    caster = make_caster(backend, client)
    pose = pose_matrix(*SENSOR)
    exact = full_sweep(LidarSweep(LidarConfig(range_noise_std_m=0.0), seed=1), caster, pose)

    # Truth per ray, organized like the scan; nearer than min_range or no hit = 0
    pat = BeamPattern.from_config(LidarConfig())
    truth = room_truth(pose[:3, 3], pat.directions.reshape(-1, 3) @ pose[:3, :3].T)
    truth = truth.reshape(pat.rings, pat.cols)
    gated = np.where(np.isfinite(truth) & (truth >= 0.4), truth, 0.0)
    assert (gated == 0).sum() > 1000 and (gated > 0).sum() > 20000  # both kinds present
    np.testing.assert_allclose(exact.ranges, gated, atol=2e-5, rtol=0)

    # With 3 cm noise: per ring, unbiased with the configured spread, no wild values
    sigma = 0.03
    noisy = full_sweep(LidarSweep(LidarConfig(range_noise_std_m=sigma), seed=2), caster, pose)
    both = (noisy.ranges > 0) & (gated > 0)
    assert both.sum() > 0.99 * (gated > 0).sum()
    for ring in range(pat.rings):
        res = (noisy.ranges[ring] - gated[ring])[both[ring]]
        assert abs(res.mean()) < 4 * sigma / math.sqrt(res.size)
        # A sample std's own spread is sigma / sqrt(2 n): the top rings see 40 to 600 walls
        assert abs(res.std() - sigma) < max(0.1, 4 / math.sqrt(2 * res.size)) * sigma
        assert np.abs(res).max() < 6 * sigma
    # All rings together (about 20,000 returns): the spread within 3 % (6 standard errors)
    pooled = (noisy.ranges - gated)[both]
    assert abs(pooled.std() - sigma) < 0.03 * sigma


# --------------------------------------------------------------------------- (b) agreement


def build_clutter(cid: int) -> tuple[Heightfield, int, int]:
    rng = np.random.default_rng(7)
    p.createMultiBody(
        0,
        p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid),
        basePosition=(0, 0, -0.3),
        physicsClientId=cid,
    )
    # Smooth hills on a heightfield (40 x 32 samples at 0.5 m)
    nx, ny, res = 40, 32, 0.5
    gx, gy = np.meshgrid((np.arange(nx) - (nx - 1) / 2) * res, (np.arange(ny) - (ny - 1) / 2) * res)
    heights = np.zeros_like(gx)
    for _ in range(8):
        cx, cy, s = rng.uniform(-9, 9), rng.uniform(-7, 7), rng.uniform(1.0, 2.5)
        heights += rng.uniform(0.1, 0.5) * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * s * s))
    data = heights.ravel()
    scale = (res, res, 1.0)
    shape = p.createCollisionShape(
        p.GEOM_HEIGHTFIELD,
        meshScale=scale,
        heightfieldData=data.tolist(),
        numHeightfieldRows=nx,
        numHeightfieldColumns=ny,
        physicsClientId=cid,
    )
    mid = (data.max() + data.min()) / 2
    terrain = p.createMultiBody(0, shape, basePosition=(0, 0, mid), physicsClientId=cid)
    # Boxes and cylinders standing on it
    for _ in range(14):
        x, y = rng.uniform(-9, 9), rng.uniform(-7, 7)
        if np.hypot(x, y) < 2.0:
            continue
        half = tuple(rng.uniform(0.2, 0.8, 3))
        add_box(cid, half, (x, y, half[2]), yaw=rng.uniform(-np.pi, np.pi))
        x, y = rng.uniform(-9, 9), rng.uniform(-7, 7)
        if np.hypot(x, y) > 2.0:
            h = rng.uniform(0.6, 1.6)
            add_cylinder(cid, rng.uniform(0.2, 0.6), h, (x, y, h / 2))
    # Compound bodies (one shape array, parts with their own frames), as the world builds them
    for x, y in ((-3.0, -2.5), (3.5, 2.5), (-7.0, 4.0), (7.0, -5.0)):
        col = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_BOX, p.GEOM_CYLINDER, p.GEOM_BOX],
            halfExtents=[[0.6, 0.2, 0.5], [0, 0, 0], [0.1, 0.4, 0.3]],
            radii=[0, 0.25, 0],
            lengths=[0, 1.4, 0],
            collisionFramePositions=[[0, 0, 0.5], [0.8, 0.3, 0.7], [-0.5, 0.5, 0.3]],
            collisionFrameOrientations=[
                p.getQuaternionFromEuler((0, 0, a)) for a in (0.3, 0, -0.7)
            ],
            physicsClientId=cid,
        )
        p.createMultiBody(
            0,
            col,
            basePosition=(x, y, 0.0),
            baseOrientation=p.getQuaternionFromEuler((0, 0, x)),
            physicsClientId=cid,
        )
    r1, r2 = add_robot(cid, 0.0, 0.0), add_robot(cid, 1.5, 0.5)
    return Heightfield(terrain, data, nx, ny, scale), r1, r2


def test_embree_agrees_with_bullet(client: int) -> None:
    hf, r1, r2 = build_clutter(client)
    bullet = make_caster("bullet", client, robots=[r1, r2])
    embree = make_caster("embree", client, robots=[r1, r2], heightfields=[hf])
    dirs_s = BeamPattern.from_config(LidarConfig()).directions.reshape(-1, 3)
    poses = [
        ((0.0, 0.0, 0.3), (1.4, 0.9, 0.6)),
        ((-4.0, 2.0, 2.0), (-2.6, 1.2, -0.4)),
        ((5.0, -3.0, -1.0), (4.0, -4.5, 1.1)),
        ((-6.0, -5.0, 0.8), (-4.8, -4.4, 2.0)),
    ]
    agree, total, r2_seen = 0, 0, 0
    for (x, y, yaw), (x2, y2, yaw2) in poses:
        # Both robots move between casts; the sensor rides on r1, 0.25 m above its base
        place_robot(client, r1, x, y, yaw, joints=x)
        place_robot(client, r2, x2, y2, yaw2, joints=y2)
        bullet.update_dynamic()
        embree.update_dynamic()
        origin = np.array([x, y, 0.7])
        dirs = dirs_s @ pose_matrix(0, 0, 0, 0.05, -0.03, yaw)[:3, :3].T
        origins = np.broadcast_to(origin, dirs.shape)
        db = bullet.cast(origins, dirs, 30.0, exclude_robot=r1)
        de = embree.cast(origins, dirs, 30.0, exclude_robot=r1)
        hit_b, hit_e = np.isfinite(db), np.isfinite(de)
        same = hit_b == hit_e
        both = hit_b & hit_e
        same[both] &= np.abs(db[both] - de[both]) <= 0.01
        agree += int(same.sum())
        total += same.size
        # r2 is really in view: excluding it changes some returns
        without_r2 = embree.cast(origins, dirs, 30.0, exclude_robot=r2)
        r2_seen += int((np.minimum(without_r2, 99) - np.minimum(de, 99) > 0.01).sum())
        assert hit_b.mean() > 0.4
    # Rays from scattered origins (the general path, as line-of-sight tests cast), above every
    # obstacle: from inside a convex shape Bullet does not see that shape, Embree does
    rng = np.random.default_rng(3)
    origins = np.column_stack(
        [rng.uniform(-8, 8, 6000), rng.uniform(-6, 6, 6000), rng.uniform(1.65, 3.0, 6000)]
    )
    dirs = rng.normal(size=(6000, 3))
    # a third aimed near each robot (r2 seen, r1 excluded), the rest anywhere
    for k, (x, y, _) in enumerate(poses[-1]):
        aim = np.array([x, y, 0.45]) + rng.normal(0.0, 0.3, (2000, 3))
        dirs[2000 * k : 2000 * (k + 1)] = aim - origins[2000 * k : 2000 * (k + 1)]
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    db = bullet.cast(origins, dirs, 30.0, exclude_robot=r1)
    de = embree.cast(origins, dirs, 30.0, exclude_robot=r1)
    hit_b, hit_e = np.isfinite(db), np.isfinite(de)
    same, both = hit_b == hit_e, hit_b & hit_e
    same[both] &= np.abs(db[both] - de[both]) <= 0.01
    agree += int(same.sum())
    total += same.size
    share = agree / total
    print(f"embree/bullet agreement: {share:.5f} of {total} rays")
    assert share >= 0.999
    assert r2_seen > 100


def test_embree_agrees_with_bullet_on_jackal_teams(client: int) -> None:
    """Real Jackal URDFs (box chassis, URDF cylinders that PyBullet turns into 32-gon hulls,
    camera box), scanned from sensors 1-2 m from teammates, as a swarm sees itself."""
    from usar_swarm.base.config import load_config, robot_model
    from world_server.robot import Robot

    model = robot_model(load_config())
    add_box(client, (15.0, 15.0, 0.05), (0.0, 0.0, -0.05))
    for k, (x, y) in enumerate([(3.0, 1.0), (-2.0, 3.5), (1.0, -3.0), (-4.0, -2.0)]):
        add_box(client, (0.4 + 0.1 * k, 0.3, 0.5), (x, y, 0.5), yaw=0.3 * k)
    add_cylinder(client, 0.3, 1.2, (2.5, -1.5, 0.6))
    layout = [
        (0.0, 0.0, 0.2),
        (1.3, 0.6, 2.0),
        (-0.9, 1.4, -1.1),
        (0.4, -1.6, 0.7),
        (-1.5, -0.8, 3.0),
    ]
    robots = [
        Robot.spawn(client, model, name=f"r{i}", x=x, y=y, yaw=yaw)
        for i, (x, y, yaw) in enumerate(layout)
    ]
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    for _ in range(60):  # settle on the ground, wheels and all
        p.stepSimulation(physicsClientId=client)
    bullet = make_caster("bullet", client, robots=robots)
    embree = make_caster("embree", client, robots=robots)
    bullet.update_dynamic()
    embree.update_dynamic()
    dirs_s = BeamPattern.from_config(LidarConfig()).directions.reshape(-1, 3)
    agree, total, teammate_hits = 0, 0, 0
    for robot in robots:
        origin, rot = robot.link_pose(model.lidar_link)
        dirs = np.ascontiguousarray(dirs_s @ rot.T)
        origins = np.broadcast_to(origin, dirs.shape)
        db = bullet.cast(origins, dirs, 100.0, exclude_robot=robot.body_id)
        de = embree.cast(origins, dirs, 100.0, exclude_robot=robot.body_id)
        hit_b, hit_e = np.isfinite(db), np.isfinite(de)
        same, both = hit_b == hit_e, hit_b & hit_e
        same[both] &= np.abs(db[both] - de[both]) <= 0.01
        agree += int(same.sum())
        total += same.size
        # teammates really are in these scans: with one of them hidden, some rays go further
        hidden = min(r.body_id for r in robots if r is not robot)
        far = embree.cast(origins, dirs, 100.0, exclude_robot=hidden)
        teammate_hits += int((np.minimum(far, 99) - np.minimum(de, 99) > 0.01).sum())
    share = agree / total
    print(f"embree/bullet agreement on jackals: {share:.5f} of {total} rays")
    assert total == len(robots) * 16 * 1800
    assert share >= 0.999
    assert teammate_hits > 200


# --------------------------------------------------------------------------- (c) self-exclusion


@pytest.mark.parametrize("backend", BACKENDS)
def test_own_body_is_invisible_other_robot_is_not(client: int, backend: str) -> None:
    p.createMultiBody(
        0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client), physicsClientId=client
    )
    r1, r2 = add_robot(client, 0.0, 0.0), add_robot(client, 3.0, 0.0)
    place_robot(client, r1, 0.0, 0.0, 0.0, 0.0)
    place_robot(client, r2, 3.0, 0.0, 0.0, 0.0)
    caster = make_caster(backend, client, robots=[r1, r2])
    caster.update_dynamic()
    # From inside r1's base box towards +x: r2's base box is centred 0.03 behind its inertial
    # frame (which place_robot put at x = 3), so its near face is at 3 - 0.03 - 0.3
    inside = np.array([[0.0, 0.0, 0.45]])
    east = np.array([[1.0, 0.0, 0.0]])
    d = caster.cast(inside, east, 20.0, exclude_robot=r1)
    # (embree grows moving boxes by a GJK shell of its own, see its docstring)
    shell = getattr(caster, "convex_shell", 0.0)
    assert d[0] == pytest.approx(3.0 - 0.03 - 0.3 - shell, abs=1e-4)
    # From above r1's mast looking straight down: through its own mast and base to the floor
    above, down = np.array([[-0.13, 0.01, 1.2]]), np.array([[0.0, 0.0, -1.0]])
    assert caster.cast(above, down, 20.0, exclude_robot=r1)[0] == pytest.approx(1.2, abs=1e-4)
    # ...while a cast that excludes r2 instead sees r1's mast
    assert caster.cast(above, down, 20.0, exclude_robot=r2)[0] < 0.8
    with pytest.raises(ValueError, match="not given as a robot"):
        caster.cast(inside, east, 20.0, exclude_robot=12345)


# --------------------------------------------------------------------------- (d) rolling shutter


class ClockCaster:
    """Answers every ray with 1 + the current step's start time, to see when columns fired."""

    name = "clock"

    def __init__(self) -> None:
        self.t = 0.0

    def cast(self, origins, directions, max_range, *, exclude_robot=None):
        return np.full(len(directions), 1.0 + self.t)


@pytest.mark.parametrize("dt", [1 / 240, 0.007])
def test_rolling_shutter_fires_each_column_once(dt: float) -> None:
    cfg = LidarConfig(range_noise_std_m=0.0, horizontal_resolution=900, max_range_m=10.0)
    sweep, caster = LidarSweep(cfg, seed=0), ClockCaster()
    period, scans, fired = 0.1, [], []
    for k in range(int(0.55 / dt)):
        t = k * dt
        caster.t = t
        cols = sweep.due_columns(t, dt)
        fired.append(cols)
        if cols.size:
            origins, dirs = sweep.rays(cols, np.eye(4))
            if (done := sweep.record(cols, caster.cast(origins, dirs, 10.0))) is not None:
                scans.append(done)
    assert len(scans) == 5
    # Every column of every sweep exactly once, in order, across the steps
    order = np.concatenate(fired)
    np.testing.assert_array_equal(order[:4500], np.tile(np.arange(900), 5))
    assert np.all(order[4500:] == np.arange(order.size - 4500))
    for k, scan in enumerate(scans):
        assert scan.seq == k and scan.stamp == pytest.approx(k * period)
        assert scan.ranges.shape == (16, 900)
        assert np.all(scan.ranges == scan.ranges[0])  # all rings of a column fired together
        assert scan.col_time[0] == 0 and scan.col_time[-1] < period
        assert np.all(np.diff(scan.col_time) > 0)
        # Each column was cast in the step that contains its firing time
        step_start = scan.ranges[0].astype(np.float64) - 1.0
        fire = scan.stamp + scan.col_time.astype(np.float64)
        assert np.all(step_start <= fire + 1e-6) and np.all(fire < step_start + dt + 1e-6)
    with pytest.raises(ValueError, match="not shorter than the lidar sweep"):
        LidarSweep(cfg).due_columns(0.0, 0.2)


def test_dropout_removes_the_configured_share(client: int) -> None:
    build_room(client)
    caster = make_caster("bullet", client)
    cfg = LidarConfig(range_noise_std_m=0.0, dropout_prob=0.2)
    scan = full_sweep(LidarSweep(cfg, seed=3), caster, pose_matrix(*SENSOR))
    clean = full_sweep(LidarSweep(LidarConfig(range_noise_std_m=0.0)), caster, pose_matrix(*SENSOR))
    kept = (scan.ranges > 0).sum() / (clean.ranges > 0).sum()
    assert 0.78 < kept < 0.82
    assert np.all((scan.ranges == clean.ranges) | (scan.ranges == 0))


# --------------------------------------------------------------------------- (e) round trip


def test_scan_to_points_lands_on_the_walls(client: int) -> None:
    build_room(client)
    caster = make_caster("embree", client)
    pose = pose_matrix(*SENSOR)
    sweep = full_sweep(LidarSweep(LidarConfig(range_noise_std_m=0.0), seed=4), caster, pose)
    msg = decode(encode(sweep.to_message(robot="r1", mount=[0.12, 0, 0.05, 0, 0, 0])), Scan)
    assert msg is not None
    pts, ring, t = scan_to_points(
        msg.ranges, msg.elevation, msg.azimuth, msg.col_time, min_range=0.4
    )
    assert len(pts) == (sweep.ranges > 0).sum()
    world = pts @ pose[:3, :3].T + pose[:3, 3]
    # Distance of each point to the nearest box surface or the floor
    gaps = [np.abs(world[:, 2])]
    for lo, hi in ROOM_BOXES:
        lo_, hi_ = np.array(lo), np.array(hi)
        outside = np.linalg.norm(np.maximum(np.maximum(lo_ - world, world - hi_), 0), axis=1)
        inside = np.minimum(world - lo_, hi_ - world).min(axis=1)
        gaps.append(np.where(outside > 0, outside, np.abs(inside)))
    assert np.max(np.min(gaps, axis=0)) < 1e-4
    assert ring.max() == 15 and 0.0 <= t.min() and t.max() < 0.1


# --------------------------------------------------------------------------- (f) batching


def jackal_team(cid: int, layout: list[tuple[float, float, float]]) -> list:
    """Real Jackals among boxes and a post, settled on a box floor (as the world's robots)."""
    from usar_swarm.base.config import load_config, robot_model
    from world_server.robot import Robot

    model = robot_model(load_config())
    add_box(cid, (15.0, 15.0, 0.05), (0.0, 0.0, -0.05))
    for k, (x, y) in enumerate([(3.0, 1.0), (-2.0, 3.5), (1.0, -3.0), (-4.0, -2.0)]):
        add_box(cid, (0.4 + 0.1 * k, 0.3, 0.5), (x, y, 0.5), yaw=0.3 * k)
    add_cylinder(cid, 0.3, 1.2, (2.5, -1.5, 0.6))
    robots = [
        Robot.spawn(cid, model, name=f"r{i}", x=x, y=y, yaw=yaw)
        for i, (x, y, yaw) in enumerate(layout)
    ]
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    for _ in range(60):
        p.stepSimulation(physicsClientId=cid)
    return robots


TEAM = [(0.0, 0.0, 0.2), (1.3, 0.6, 2.0), (-0.9, 1.4, -1.1), (0.4, -1.6, 0.7)]


@pytest.mark.parametrize("backend", BACKENDS)
def test_cast_fans_equals_one_cast_per_fan(client: int, backend: str) -> None:
    robots = jackal_team(client, TEAM)
    caster = make_caster(backend, client, robots=robots)
    caster.update_dynamic()
    lidar = robots[0].model.lidar_link
    pattern = BeamPattern.from_config(LidarConfig())
    # Fans of different widths (one wrapping past the seam, one empty), one excluding nobody
    spans = [np.arange(1780, 1830) % 1800, np.arange(0), np.arange(400, 700), np.arange(1200, 1290)]
    excludes = [robots[0].body_id, robots[1].body_id, None, robots[3].body_id]
    origins, fans, singles = [], [], []
    for robot, cols, body in zip(robots, spans, excludes, strict=True):
        pos, rot = robot.link_pose(lidar)
        d = np.ascontiguousarray(pattern.by_column[cols].reshape(-1, 3) @ rot.T)
        origins.append(pos)
        fans.append(d)
        singles.append(caster.cast(np.broadcast_to(pos, d.shape), d, 100.0, exclude_robot=body))
    together = caster.cast_fans(
        np.array(origins),
        np.concatenate(fans),
        [len(d) for d in fans],
        100.0,
        exclude_robots=excludes,
    )
    np.testing.assert_array_equal(together, np.concatenate(singles))
    assert np.isfinite(together).mean() > 0.5
    with pytest.raises(ValueError, match="counts add up to"):
        caster.cast_fans(
            np.array(origins), np.concatenate(fans), [1, 2, 3, 4], 100.0, exclude_robots=excludes
        )


def test_fire_lidars_gives_the_scans_of_one_cast_per_robot(client: int) -> None:
    from world_server.sensors.lidar_batch import fire_lidars

    robots = jackal_team(client, TEAM)
    caster = make_caster("embree", client, robots=robots)
    cfg = LidarConfig(horizontal_resolution=900)
    together = [LidarSweep(cfg, seed=k) for k in range(len(robots))]
    alone = [LidarSweep(cfg, seed=k) for k in range(len(robots))]
    lidar, dt, t = robots[0].model.lidar_link, 0.007, 0.0  # 0.007: steps straddle sweeps
    scans_together, scans_alone = [], []
    for _ in range(40):
        for i, robot in enumerate(robots):  # the robots turn, so the poses change every step
            robot.set_command(0.5, 0.8 * (-1) ** i, t)
            robot.step(dt, now=t)
        p.stepSimulation(physicsClientId=client)
        caster.update_dynamic()
        poses = [r.link_pose(lidar) for r in robots]
        bodies = [r.body_id for r in robots]
        scans_together += fire_lidars(
            together, poses, caster, t_start=t, dt=dt, exclude_robots=bodies
        )
        for sweep, (pos, rot), body in zip(alone, poses, bodies, strict=True):
            scans_alone.append(sweep.step(t, dt, pose_from(pos, rot), caster, exclude_robot=body))
        t += dt
    done = [(a, b) for a, b in zip(scans_together, scans_alone, strict=True) if a or b]
    assert len(done) == 2 * len(robots)  # 0.28 s: two whole sweeps each
    for a, b in done:
        assert a is not None and b is not None
        assert a.stamp == b.stamp and a.seq == b.seq
        np.testing.assert_array_equal(a.ranges, b.ranges)
        assert a.ranges.flags.c_contiguous and (a.ranges > 0).mean() > 0.5


def test_a_cast_over_several_steps_is_the_cast_of_each_step(client: int) -> None:
    """A sensor turning at 2 rad/s and driving at 1 m/s, cast every 40 ms (the training
    profile's two 50 Hz steps): each column must be cast as its own step would have cast it,
    turned to the heading it fired at, from where the sensor was at the end of its step. Cast
    from the end pose alone, the columns of a cast smear by up to 0.08 rad and 2 cm."""
    from world_server.sensors.lidar_batch import fire_lidars

    build_room(client)
    caster = make_caster("embree", client)
    cfg = LidarConfig(horizontal_resolution=450, rate_hz=5.0, range_noise_std_m=0.0)
    start, omega, speed, step, n = np.array(SENSOR[:3]), 2.0, 1.0, 0.02, 2

    def pose(t: float) -> tuple[np.ndarray, np.ndarray]:
        turned = pose_matrix(0, 0, 0, 0, 0, SENSOR[5] + omega * t)[:3, :3]
        return start + (speed * t, 0.0, 0.0), turned

    scans = {}
    for stepwise in (True, False):
        sweep, t, done = LidarSweep(cfg, seed=1), 0.0, [None]
        while done[0] is None:
            previous = [pose(t)] if stepwise else None
            done = fire_lidars(
                [sweep], [pose(t + n * step)], caster, t_start=t, dt=n * step,
                exclude_robots=[None], previous_poses=previous, substeps=n,
            )  # fmt: skip
            t += n * step
        scans[stepwise] = done[0].ranges
    # Truth: every column from the heading at its firing time, from the end of its step
    pat = BeamPattern.from_config(cfg)
    truth = np.empty((pat.rings, pat.cols))
    for c in range(pat.cols):
        fired = float(pat.col_time[c])
        origin = pose((math.floor(fired / step + 1e-9) + 1) * step)[0]
        truth[:, c] = room_truth(origin, pat.directions[:, c] @ pose(fired)[1].T)
    hit = (scans[True] > 0) & np.isfinite(truth) & (truth < 20)
    assert hit.mean() > 0.5
    assert np.abs(scans[True] - truth)[hit].max() < 0.005
    # The end pose alone is off by a cast's turn: the check can tell them apart
    assert np.abs(scans[False] - truth)[hit].max() > 0.1


def pose_from(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


@pytest.mark.parametrize("backend", BACKENDS)
def test_static_resync_gives_the_rays_of_a_full_sync(client: int, backend: str) -> None:
    """A world reset: the scene is replaced around the same robots, then only re-read."""
    robots = jackal_team(client, TEAM)
    caster = make_caster(backend, client, robots=robots)
    link_scenes = list(getattr(caster, "_scenes", []))
    # The new episode's scene: the old static bodies go, others (and a heightfield) come
    ids = {r.body_id for r in robots}
    for uid in [b for b in all_bodies(client) if b not in ids]:
        p.removeBody(uid, physicsClientId=client)
    add_box(client, (15.0, 15.0, 0.05), (0.0, 0.0, -0.05))
    add_box(client, (0.5, 2.0, 0.6), (2.5, 0.0, 0.6), yaw=0.4)
    add_cylinder(client, 0.2, 1.0, (-1.8, -1.0, 0.5))
    nx, ny, scale = 8, 6, (0.5, 0.5, 1.0)
    data = np.random.default_rng(2).uniform(0.0, 0.3, nx * ny)
    shape = p.createCollisionShape(
        p.GEOM_HEIGHTFIELD,
        meshScale=scale,
        heightfieldData=data.tolist(),
        numHeightfieldRows=nx,
        numHeightfieldColumns=ny,
        physicsClientId=client,
    )
    terrain = p.createMultiBody(0, shape, basePosition=(-3.0, 3.0, 0.15), physicsClientId=client)
    hf = Heightfield(terrain, data, nx, ny, scale)
    options = {"heightfields": [hf]} if backend == "embree" else {}
    dirs_s = BeamPattern.from_config(LidarConfig()).directions.reshape(-1, 3)
    lidar = robots[0].model.lidar_link
    pos, rot = robots[0].link_pose(lidar)
    d0 = np.ascontiguousarray(dirs_s @ rot.T)
    before = caster.cast(np.broadcast_to(pos, d0.shape), d0, 100.0, exclude_robot=robots[0].body_id)
    caster.sync_static(**options)
    fresh = make_caster(backend, client, robots=robots, **options)
    assert list(getattr(caster, "_scenes", [])) == link_scenes  # the robots' meshes were kept
    for robot in robots[:2]:
        pos, rot = robot.link_pose(lidar)
        d = np.ascontiguousarray(dirs_s @ rot.T)
        o = np.broadcast_to(pos, d.shape)
        kept = caster.cast(o, d, 100.0, exclude_robot=robot.body_id)
        np.testing.assert_array_equal(kept, fresh.cast(o, d, 100.0, exclude_robot=robot.body_id))
        assert np.isfinite(kept).mean() > 0.4
    # The new scene really is what the rays see: the old boxes are gone, new ones came
    after = caster.cast(np.broadcast_to(pos, d0.shape), d0, 100.0, exclude_robot=robots[0].body_id)
    assert (np.abs(np.minimum(after, 99) - np.minimum(before, 99)) > 0.05).sum() > 500


def test_embree_link_frames_are_pybullets(client: int) -> None:
    """The caster's own quaternion-to-matrix and batched link-state reads match PyBullet's."""
    from world_server.sensors.casters.bullet_scene import inertial_poses

    robots = jackal_team(client, TEAM[:2])
    caster = make_caster("embree", client, robots=robots)
    for robot in robots:
        robot.set_command(0.6, 1.0, 0.0)
    for _ in range(30):
        for robot in robots:
            robot.step(1 / 240, now=0.0)
        p.stepSimulation(physicsClientId=client)
    caster.update_dynamic()
    rot, pos = [], []
    for body, links in zip(caster._bodies, caster._body_links, strict=True):
        r, x = inertial_poses(client, body, links)
        rot.append(r)
        pos.append(x)
    np.testing.assert_allclose(caster._rot, np.concatenate(rot), atol=1e-12)
    np.testing.assert_allclose(caster._pos, np.concatenate(pos), atol=1e-12)
