"""Lidar odometry on synthetic VLP-16 sweeps cast in a real PyBullet scene.

There is no world server here: each test builds its own headless PyBullet scene (a walled
30 x 30 m area with boxes and cylinders, a straight corridor, or an empty floor), drives a
scripted trajectory through it and casts every sweep column from the pose at that column's
firing time (a rolling shutter, so deskewing matters). Wheel odometry is the true motion with
3 % multiplicative noise and a yaw-rate bias. ``bench/bench_slam.py`` reuses these helpers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import pybullet as p
import pytest

from robot_agent.slam import LidarOdometry, SlamConfig
from robot_agent.slam.degeneracy import PlanarInformation, hold_weak, weak_directions
from robot_agent.slam.kiss_config import to_kiss_config
from robot_agent.slam.metrics import ate, drift, kiss_ate, path_length, rpe
from robot_agent.slam.se3 import se3_exp, se3_inv, se3_log, se3_scale, so3_log
from usar_swarm.base.geometry import planar_pose_matrix, pose_matrix

MOUNT = pose_matrix(0.12, 0.0, 0.3, 0.0, 0.0, 0.3)  # yawed on purpose: exercises the mount
MAX_RAY_BATCH = 16_383  # PyBullet refuses larger batches

# --------------------------------------------------------------------------- scenes


@contextmanager
def bullet() -> Iterator[int]:
    """A headless PyBullet client that is always disconnected."""
    cid = p.connect(p.DIRECT)
    try:
        yield cid
    finally:
        p.disconnect(cid)


def _box(cid: int, centre, half, yaw: float = 0.0) -> None:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    orn = p.getQuaternionFromEuler((0.0, 0.0, yaw))
    p.createMultiBody(0, shape, basePosition=centre, baseOrientation=orn, physicsClientId=cid)


def _cylinder(cid: int, centre, radius: float, height: float) -> None:
    shape = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=cid
    )
    p.createMultiBody(0, shape, basePosition=centre, physicsClientId=cid)


def add_floor(cid: int) -> None:
    p.createMultiBody(
        0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid
    )


def cluttered_world(
    cid: int,
    *,
    keep_clear: np.ndarray,
    size: float = 30.0,
    n_obstacles: int = 60,
    clearance: float = 1.0,
    seed: int = 0,
) -> None:
    """Walled ``size`` square with random boxes and cylinders at least ``clearance`` from
    every point of ``keep_clear`` (the robot's path)."""
    rng = np.random.default_rng(seed)
    add_floor(cid)
    h, t = size / 2.0, 0.1
    for cx, cy, hx, hy in ((0, h, h, t), (0, -h, h, t), (h, 0, t, h), (-h, 0, t, h)):
        _box(cid, (cx, cy, 1.0), (hx, hy, 1.0))
    placed = 0
    while placed < n_obstacles:
        x, y = rng.uniform(-h + 1.0, h - 1.0, size=2)
        r = rng.uniform(0.2, 0.8)
        if np.min(np.hypot(keep_clear[:, 0] - x, keep_clear[:, 1] - y)) < clearance + r:
            continue
        height = rng.uniform(0.4, 2.0)
        if rng.random() < 0.6:
            _box(
                cid,
                (x, y, height / 2),
                (r, rng.uniform(0.2, 0.8), height / 2),
                yaw=rng.uniform(0, np.pi),
            )
        else:
            _cylinder(cid, (x, y, height / 2), r, height)
        placed += 1


def corridor_world(cid: int, *, length: float = 400.0, width: float = 3.0) -> None:
    """Two parallel walls along x and a floor: nothing fixes the position along the corridor."""
    add_floor(cid)
    for y in (width / 2 + 0.1, -width / 2 - 0.1):
        _box(cid, (0.0, y, 1.0), (length / 2, 0.1, 1.0))


# --------------------------------------------------------------------------- motion


@dataclass(frozen=True)
class Trajectory:
    """Planar base motion along a polyline at constant speed; ``pose(t)`` is the truth."""

    xy: np.ndarray
    s: np.ndarray
    yaw: np.ndarray
    speed: float

    @classmethod
    def from_polyline(cls, xy: np.ndarray, *, speed: float) -> Trajectory:
        seg = np.diff(xy, axis=0)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
        yaw = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        return cls(xy=xy, s=s, yaw=np.concatenate([yaw, yaw[-1:]]), speed=speed)

    @property
    def duration(self) -> float:
        return float(self.s[-1] / self.speed)

    def pose(self, t: float) -> np.ndarray:
        return self.poses(np.array([t]))[0]

    def poses(self, t: np.ndarray) -> np.ndarray:
        """Base poses [N, 4, 4] at times ``t`` [N]."""
        s = self.speed * np.asarray(t, dtype=np.float64)
        yaw = np.interp(s, self.s, self.yaw)
        out = np.zeros((s.size, 4, 4))
        out[:, 0, 0] = out[:, 1, 1] = np.cos(yaw)
        out[:, 1, 0] = np.sin(yaw)
        out[:, 0, 1] = -out[:, 1, 0]
        out[:, 0, 3] = np.interp(s, self.s, self.xy[:, 0])
        out[:, 1, 3] = np.interp(s, self.s, self.xy[:, 1])
        out[:, 2, 2] = out[:, 3, 3] = 1.0
        return out


def rounded_rectangle(
    width: float, height: float, radius: float, *, step: float = 0.01, centre=(0.0, 0.0)
) -> np.ndarray:
    """A closed counter-clockwise loop starting mid bottom edge, sampled every ``step`` m."""
    ax, ay = width / 2 - radius, height / 2 - radius
    pts = []
    for (cx, cy), a0 in (
        ((ax, -ay), -np.pi / 2),
        ((ax, ay), 0.0),
        ((-ax, ay), np.pi / 2),
        ((-ax, -ay), np.pi),
    ):
        a = np.linspace(a0, a0 + np.pi / 2, max(int(radius * np.pi / 2 / step), 2))
        pts.append(np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a)], axis=1))
    loop = np.concatenate([[[0.0, -height / 2]], *pts, [[0.0, -height / 2]]])
    # Resample the straight edges too, so the polyline heading changes smoothly.
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
    si = np.arange(0.0, s[-1], step)
    return np.stack([np.interp(si, s, loop[:, 0]), np.interp(si, s, loop[:, 1])], axis=1) + centre


# --------------------------------------------------------------------------- sensors


@dataclass(frozen=True)
class Sweep:
    points: np.ndarray
    times: np.ndarray


def cast_sweep(
    cid: int,
    poses_at: Callable[[np.ndarray], np.ndarray],
    t0: float,
    *,
    rings: int = 16,
    columns: int = 900,
    period: float = 0.1,
    max_range: float = 50.0,
    noise: float = 0.03,
    mount: np.ndarray = MOUNT,
    rng: np.random.Generator,
    caster=None,
) -> Sweep:
    """One VLP-16 sweep: column ``c`` fires at ``t0 + c / columns * period`` from the sensor
    pose at that instant; points come back in the sensor frame of their own firing time."""
    elev = np.deg2rad(np.linspace(-15.0, 15.0, rings))
    az = 2.0 * np.pi * np.arange(columns) / columns
    col_t = np.arange(columns) / columns * period
    d = np.stack(
        [
            np.cos(elev)[:, None] * np.cos(az),
            np.cos(elev)[:, None] * np.sin(az),
            np.broadcast_to(np.sin(elev)[:, None], (rings, columns)),
        ],
        axis=-1,
    )
    poses = poses_at(t0 + col_t) @ mount  # sensor poses [C, 4, 4], one per column
    origin = np.ascontiguousarray(
        np.broadcast_to(poses[:, :3, 3], (rings, columns, 3)).reshape(-1, 3)
    )
    d_world = np.einsum("cij,rcj->rci", poses[:, :3, :3], d).reshape(-1, 3)
    frac = np.ones(origin.shape[0])
    if caster is not None:  # the world's Embree caster (a heightfield is slow in Bullet)
        dist = caster.cast(origin, np.ascontiguousarray(d_world), max_range)
        frac = np.where(np.isfinite(dist), dist / max_range, 1.0)
    for a in range(0, origin.shape[0] if caster is None else 0, MAX_RAY_BATCH):
        b = min(a + MAX_RAY_BATCH, origin.shape[0])
        hits = p.rayTestBatch(
            origin[a:b], origin[a:b] + max_range * d_world[a:b], numThreads=1, physicsClientId=cid
        )
        frac[a:b] = [h[2] if h[0] >= 0 else 1.0 for h in hits]
    hit = frac < 1.0
    r = frac[hit] * max_range + rng.normal(0.0, noise, size=int(hit.sum()))
    times = np.broadcast_to(col_t, (rings, columns)).reshape(-1)[hit]
    return Sweep(points=d.reshape(-1, 3)[hit] * r[:, None], times=times)


def se2_delta(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    d = se3_inv(a) @ b
    return float(d[0, 3]), float(d[1, 3]), float(np.arctan2(d[1, 0], d[0, 0]))


def noisy_wheel(
    delta: tuple[float, float, float],
    dt: float,
    rng: np.random.Generator,
    *,
    slip: float = 0.03,
    yaw_bias: float = 0.02,
) -> np.ndarray:
    """Wheel odometry: 3 % multiplicative noise on each component and a yaw-rate bias."""
    dx, dy, dth = delta
    n = rng.normal(0.0, slip, size=3)
    return planar_pose_matrix(dx * (1 + n[0]), dy * (1 + n[1]), dth * (1 + n[2]) + yaw_bias * dt)


@dataclass
class Run:
    truth: list[np.ndarray]
    estimate: list[np.ndarray]
    wheel: list[np.ndarray]
    statuses: list[str]
    reasons: list[str]
    seconds: list[float]


def drive(
    cid: int,
    traj: Trajectory,
    cfg: SlamConfig,
    *,
    n_scans: int,
    columns: int = 900,
    seed: int = 1,
    period: float = 0.1,
) -> Run:
    """Drive ``traj`` for ``n_scans`` sweeps, feeding LidarOdometry with noisy wheel deltas.

    The pose of scan ``k`` refers to the time of its last column, ``k * period + t_last``;
    the truth, the wheel deltas and the start pose are taken at those instants.
    """
    import time

    rng = np.random.default_rng(seed)
    t_last = (columns - 1) / columns * period
    ref = [k * period + t_last for k in range(n_scans)]
    truth = [traj.pose(t) for t in ref]
    odo = LidarOdometry(cfg, start_pose=truth[0], mount=MOUNT)
    run = Run(truth, [], [truth[0]], [], [], [])
    for k in range(n_scans):
        sweep = cast_sweep(cid, traj.poses, k * period, columns=columns, period=period, rng=rng)
        wheel = np.eye(4) if k == 0 else noisy_wheel(se2_delta(truth[k - 1], truth[k]), period, rng)
        if k > 0:
            run.wheel.append(run.wheel[-1] @ wheel)
        tic = time.perf_counter()
        res = odo.update(sweep.points, sweep.times, wheel)
        run.seconds.append(time.perf_counter() - tic)
        assert res.time == pytest.approx(t_last)
        run.estimate.append(res.pose_base_map)
        run.statuses.append(res.status)
        run.reasons.append(res.reason)
    return run


# --------------------------------------------------------------------------- tests


def test_cluttered_loop_beats_wheel_odometry() -> None:
    """A 29 m loop at 1.5 m/s (194 sweeps, corners at 1 rad/s): ATE under 1 % of distance."""
    path = rounded_rectangle(11.0, 5.0, 1.5, centre=(-2.0, 3.0))
    traj = Trajectory.from_polyline(path, speed=1.5)
    n = int(traj.duration / 0.1) - 1
    with bullet() as cid:
        cluttered_world(cid, keep_clear=path)
        run = drive(cid, traj, SlamConfig(), n_scans=n)
    lidar, wheel = ate(run.truth, run.estimate), ate(run.truth, run.wheel)
    assert run.statuses[0] == "init"
    np.testing.assert_allclose(run.estimate[0], run.truth[0], atol=1e-9)
    assert run.statuses[1:].count("icp") >= 0.95 * (n - 1), set(run.reasons)
    assert lidar.distance_m > 25.0
    assert lidar.percent < 1.0, lidar
    assert lidar.rmse_m < 0.5 * wheel.rmse_m, (lidar, wheel)
    # Per sweep the wheels are steadier (mm vs ICP's cm jitter); over metres the lidar wins.
    assert drift(run.truth, run.estimate)[0] < 0.5 * drift(run.truth, run.wheel)[0]
    assert (
        rpe(run.truth, run.estimate, step=20).trans_rmse_m
        < rpe(run.truth, run.wheel, step=20).trans_rmse_m
    )
    # Back where it started: the loop closes without any loop closure.
    end_err = np.linalg.norm(run.estimate[-1][:2, 3] - run.truth[-1][:2, 3])
    assert end_err < 0.01 * lidar.distance_m


@pytest.mark.parametrize("policy", ["fallback", "hold"])
def test_an_empty_floor_falls_back_on_wheel_odometry(policy: str) -> None:
    """An empty floor leaves x, y and yaw free: the wheels' pose whatever the policy."""
    line = np.stack([np.linspace(0.0, 10.0, 1001), np.zeros(1001)], axis=1)
    traj = Trajectory.from_polyline(line, speed=1.0)
    with bullet() as cid:
        add_floor(cid)
        run = drive(cid, traj, SlamConfig(degenerate_policy=policy), n_scans=12)
    assert run.statuses[0] == "init"
    assert set(run.statuses[1:]) == {"wheel_fallback"}, run.reasons
    assert all(r.startswith("degenerate geometry") for r in run.reasons[1:]), set(run.reasons)
    for est, wheel in zip(run.estimate, run.wheel, strict=True):
        np.testing.assert_allclose(est, wheel, atol=1e-9)


def test_a_featureless_corridor_falls_back_on_wheel_odometry_with_fallback_policy() -> None:
    line = np.stack([np.linspace(0.0, 10.0, 1001), np.zeros(1001)], axis=1)
    traj = Trajectory.from_polyline(line, speed=1.0)
    with bullet() as cid:
        corridor_world(cid)
        run = drive(cid, traj, SlamConfig(degenerate_policy="fallback"), n_scans=30)
    assert set(run.statuses[1:]) == {"wheel_fallback"}, run.reasons
    assert all(r.startswith("degenerate geometry: x") for r in run.reasons[1:]), set(run.reasons)
    for est, wheel in zip(run.estimate, run.wheel, strict=True):
        np.testing.assert_allclose(est, wheel, atol=1e-9)


def test_a_featureless_corridor_holds_only_its_length_to_the_wheels() -> None:
    """In a corridor the walls fix y and yaw, nothing fixes x: ICP's y and yaw, the wheels' x.

    The wheels' yaw-rate bias turns their path into the wall over 6 m; the held estimate
    stays on the corridor's axis and pointing along it, and advances as the wheels do.
    """
    line = np.stack([np.linspace(0.0, 10.0, 1001), np.zeros(1001)], axis=1)
    traj = Trajectory.from_polyline(line, speed=1.0)
    with bullet() as cid:
        corridor_world(cid)
        run = drive(cid, traj, SlamConfig(degenerate_policy="hold"), n_scans=60)
    assert set(run.statuses[1:]) == {"icp"}, set(run.reasons)
    assert all(r.startswith("registered; x held to wheel odometry") for r in run.reasons[1:])

    def yaw(t: np.ndarray) -> float:
        return float(np.arctan2(t[1, 0], t[0, 0]))

    est, wheel, truth = run.estimate[-1], run.wheel[-1], run.truth[-1]
    assert abs(est[1, 3] - truth[1, 3]) < 0.3 * abs(wheel[1, 3] - truth[1, 3])
    assert abs(yaw(est) - yaw(truth)) < 0.3 * abs(yaw(wheel) - yaw(truth))

    def steps(poses: list[np.ndarray]) -> np.ndarray:
        return np.array([(se3_inv(a) @ b)[0, 3] for a, b in zip(poses, poses[1:], strict=False)])

    # Along the corridor the estimate advances by the wheels' deltas (0.1 m a sweep)
    np.testing.assert_allclose(steps(run.estimate), steps(run.wheel), atol=0.01)


def test_holding_a_direction_keeps_the_correction_in_the_others() -> None:
    delta = planar_pose_matrix(0.3, -0.2, 0.1)
    along_x = np.array([[1.0], [0.0], [0.0]])
    held = hold_weak(delta, along_x)
    np.testing.assert_allclose(held, planar_pose_matrix(0.0, -0.2, 0.1), atol=1e-12)
    yaw_only = hold_weak(delta, np.array([[0.0], [0.0], [1.0]]))
    np.testing.assert_allclose(yaw_only, planar_pose_matrix(0.3, -0.2, 0.0), atol=1e-12)
    np.testing.assert_allclose(hold_weak(delta, np.zeros((3, 0))), delta)
    info = PlanarInformation(np.diag([0.01, 0.4, 0.3]), 0.01, np.array([1.0, 0, 0]), 100)
    weak = weak_directions(info, 0.05)
    assert weak.shape == (3, 1) and abs(weak[0, 0]) == pytest.approx(1.0)


def test_too_few_points_falls_back_and_keeps_the_pose_sane() -> None:
    cfg = SlamConfig()
    rng = np.random.default_rng(3)
    odo = LidarOdometry(cfg, start_pose=planar_pose_matrix(1.0, 2.0, 0.5), mount=MOUNT)
    cloud = rng.uniform(-10, 10, size=(5000, 3))
    assert odo.update(cloud, np.linspace(0, 0.1, 5000), np.eye(4)).status == "init"
    step = planar_pose_matrix(0.1, 0.0, 0.01)
    res = odo.update(cloud[:20], np.linspace(0, 0.1, 20), step)
    assert res.status == "wheel_fallback" and res.degenerate
    assert res.reason == f"too few points: {res.n_points} < {cfg.min_points}"
    np.testing.assert_allclose(res.pose_base_map, planar_pose_matrix(1.0, 2.0, 0.5) @ step)
    # Equal stamps (KISS-ICP would abort on 0/0), NaN points and an empty scan are all survivable.
    res = odo.update(np.array([[1.0, 2.0, 0.0], [np.nan, 0.0, 0.0]]), np.zeros(2), step)
    assert res.status == "wheel_fallback" and np.all(np.isfinite(res.pose_base_map))
    res = odo.update(np.empty((0, 3)), np.empty(0), step)
    assert res.status == "wheel_fallback" and res.n_points == 0


def test_wheel_disagreement_falls_back() -> None:
    """ICP that lands far from the wheel prediction (a 90 degree symmetric room) is refused."""
    cfg = SlamConfig(max_wheel_disagreement_rad=0.05, min_planar_information=0.0)
    odo = LidarOdometry(cfg, start_pose=np.eye(4), mount=np.eye(4))
    # A square room seen from its centre: ICP snaps a 0.3 rad wheel rotation back towards 0.
    g = np.linspace(-5.0, 5.0, 101)
    z = np.linspace(-0.5, 1.0, 7)
    walls = [
        np.stack(np.broadcast_arrays(*c), -1).reshape(-1, 3)
        for c in (
            (g[:, None], 5.0, z[None]),
            (g[:, None], -5.0, z[None]),
            (5.0, g[:, None], z[None]),
            (-5.0, g[:, None], z[None]),
        )
    ]
    room = np.concatenate(walls)
    odo.update(room, np.zeros(len(room)), np.eye(4))
    res = odo.update(room, np.zeros(len(room)), planar_pose_matrix(0.0, 0.0, 0.3))
    assert res.status == "wheel_fallback"
    assert res.reason.startswith("ICP disagrees with wheel odometry by"), res.reason
    np.testing.assert_allclose(res.pose_base_map, planar_pose_matrix(0.0, 0.0, 0.3))


def test_deskew_moves_points_to_the_last_stamp_through_the_mount() -> None:
    """Points seen during a fast turn land where the sensor at the last stamp would see them."""
    rng = np.random.default_rng(5)
    world = rng.uniform(-8.0, 8.0, size=(3000, 3))
    world[:, 2] = rng.uniform(0.1, 2.0, size=3000)
    times = np.sort(rng.uniform(0.01, 0.09, size=3000))  # does not span the whole period
    delta = planar_pose_matrix(0.15, 0.02, 0.2)  # over dt = 0.1 s: 1.5 m/s and 2 rad/s
    start = planar_pose_matrix(3.0, -1.0, 1.0)
    base_at = [start @ se3_scale(delta, t / 0.1) for t in times]
    seen = np.stack(
        [se3_inv(b @ MOUNT) @ np.append(w, 1.0) for b, w in zip(base_at, world, strict=True)]
    )[:, :3]
    odo = LidarOdometry(
        SlamConfig(min_range_m=0.0, max_range_m=100.0), start_pose=start, mount=MOUNT
    )
    res = odo.update(seen, times, delta)
    base_last = start @ se3_scale(delta, times[-1] / 0.1)
    expected = (se3_inv(base_last) @ np.c_[world, np.ones(len(world))].T).T[:, :3]
    assert res.time == times[-1]
    np.testing.assert_allclose(res.points_base, expected, atol=1e-6)


def test_config_rejects_unknown_keys_and_maps_onto_kiss() -> None:
    with pytest.raises(ValueError, match="voxel_sz"):
        SlamConfig(voxel_sz=0.3)
    with pytest.raises(ValueError, match="min_range_m must be below max_range_m"):
        SlamConfig(min_range_m=60.0)
    kiss = to_kiss_config(SlamConfig(voxel_size_m=0.3, threads=2))
    assert kiss.mapping.voxel_size == 0.3 and kiss.registration.max_num_threads == 2
    assert kiss.data.max_range == 50.0 and kiss.data.deskew


def test_metrics_match_kiss_icp_and_definitions() -> None:
    rng = np.random.default_rng(7)
    steps = [planar_pose_matrix(0.1, 0.0, w) for w in rng.normal(0.0, 0.05, size=300)]
    gt = [np.eye(4)]
    est = [np.eye(4)]
    for s in steps:
        gt.append(gt[-1] @ s)
        est.append(est[-1] @ s @ planar_pose_matrix(*rng.normal(0.0, [0.003, 0.003, 0.002])))
    aligned = ate(gt, est, align="se3")
    assert aligned.rmse_m == pytest.approx(kiss_ate(gt, est)[1], rel=1e-6)
    assert aligned.rmse_m <= ate(gt, est).rmse_m
    assert path_length(gt) == pytest.approx(30.0)
    shifted = [planar_pose_matrix(0.5, 0.0, 0.0) @ g for g in gt]
    assert ate(gt, shifted).rmse_m == pytest.approx(0.5)
    assert ate(gt, shifted, align="se3").rmse_m == pytest.approx(0.0, abs=1e-9)
    assert rpe(gt, shifted).trans_rmse_m == pytest.approx(0.0, abs=1e-9)
    line = [planar_pose_matrix(0.1 * i, 0.0, 0.0) for i in range(100)]
    stretched = [planar_pose_matrix(0.102 * i, 0.0, 0.0) for i in range(100)]
    assert drift(line, stretched, lengths=(5.0,)) == pytest.approx((2.0, 0.0), abs=1e-9)
    assert np.isnan(drift(line, stretched, lengths=(50.0,))[0])


def test_se3_exp_log_round_trip_including_near_pi() -> None:
    rng = np.random.default_rng(11)
    special = [[0.1, 0.2, 0.3, 0.0, 0.0, np.pi - 1e-6], [1.0, 0.0, 0.0, 1e-12, 0.0, 0.0]]
    for xi in [*rng.normal(0.0, 1.0, size=(50, 6)), *np.array(special)]:
        t = se3_exp(xi)
        np.testing.assert_allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(se3_exp(se3_log(t)), t, atol=1e-8)
        np.testing.assert_allclose(se3_scale(t, 0.5) @ se3_scale(t, 0.5), t, atol=1e-8)
        np.testing.assert_allclose(se3_inv(t) @ t, np.eye(4), atol=1e-12)


# --------------------------------------------------------------------------- gravity on hills

RAMP_SLOPE, RAMP_FROM_M, RAMP_TO_M = 0.25, -6.0, 4.0  # a 14 degree climb, eased in and out


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


def hill_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A ramp across the x axis, eased over a metre at both ends, banked a little (roll)."""
    rise = _softplus(x - RAMP_FROM_M) - _softplus(x - RAMP_TO_M)
    return RAMP_SLOPE * rise * (1.0 + 0.1 * y)


def hills_world(cid: int, *, size: float = 30.0, spacing: float = 0.25):
    """A heightfield of ``hill_height`` in a walled square with posts taller than the ramp (they
    fix x and y); returns an Embree caster of the scene, the world server's default."""
    from world_server.sensors.casters import make_caster
    from world_server.sensors.casters.bullet_scene import Heightfield

    n = int(size / spacing) + 1
    g = (np.arange(n) - (n - 1) / 2) * spacing
    gx, gy = np.meshgrid(g, g)
    heights = hill_height(gx, gy)
    shape = p.createCollisionShape(
        p.GEOM_HEIGHTFIELD,
        meshScale=[spacing, spacing, 1.0],
        heightfieldData=heights.ravel().tolist(),
        numHeightfieldRows=n,
        numHeightfieldColumns=n,
        physicsClientId=cid,
    )
    z_mid = 0.5 * (heights.min() + heights.max())  # Bullet centres it on its height range
    ground = p.createMultiBody(0, shape, basePosition=[0.0, 0.0, z_mid], physicsClientId=cid)
    h, t = size / 2.0, 0.1
    for cx, cy, hx, hy in ((0, h, h, t), (0, -h, h, t), (h, 0, t, h), (-h, 0, t, h)):
        _box(cid, (cx, cy, 2.0), (hx, hy, 3.0))
    rng = np.random.default_rng(3)
    for _ in range(25):
        x, y = rng.uniform(-h + 1.0, h - 1.0), rng.choice([-1, 1]) * rng.uniform(2.5, h - 1.0)
        _box(cid, (x, y, 2.0), (0.3, 0.3, 3.0), yaw=rng.uniform(0, np.pi))
    hf = Heightfield(ground, heights.ravel(), n, n, (spacing, spacing, 1.0))
    return make_caster("embree", cid, heightfields=[hf])


def hill_poses(t: np.ndarray, *, speed: float = 1.0, x0: float = -9.0) -> np.ndarray:
    """Base poses [N, 4, 4] driving along +x up the ramp, weaving a little, wheels on the
    ground: the base z axis is the surface normal, x the heading projected onto it."""
    x = x0 + speed * np.asarray(t, dtype=np.float64)
    y = 0.6 * np.sin(0.3 * x)
    e = 1e-4
    dhx = (hill_height(x + e, y) - hill_height(x - e, y)) / (2 * e)
    dhy = (hill_height(x, y + e) - hill_height(x, y - e)) / (2 * e)
    normal = np.stack([-dhx, -dhy, np.ones_like(x)], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    heading = np.stack([np.ones_like(x), 0.18 * np.cos(0.3 * x), np.zeros_like(x)], axis=1)
    fwd = heading - np.sum(heading * normal, axis=1, keepdims=True) * normal
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    out = np.zeros((x.size, 4, 4))
    out[:, :3, 0], out[:, :3, 1], out[:, :3, 2] = fwd, np.cross(normal, fwd), normal
    out[:, :3, 3] = np.stack([x, y, hill_height(x, y) + 0.1], axis=1)
    out[:, 3, 3] = 1.0
    return out


def imu_samples(t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(specific force, angular velocity) [N, 3] in the base frame along ``hill_poses``, with
    the world's default IMU noise: turn-on biases and white noise."""
    dt = 1e-3
    poses = [hill_poses(t + k * dt) for k in (-1, 0, 1)]
    pos = [q[:, :3, 3] for q in poses]
    accel_world = (pos[0] - 2 * pos[1] + pos[2]) / dt**2
    rot = poses[1][:, :3, :3]
    force = np.einsum("nji,nj->ni", rot, accel_world + (0.0, 0.0, 9.81))
    turn = np.einsum("nji,njk->nik", poses[0][:, :3, :3], poses[2][:, :3, :3])
    omega = np.array([so3_log(r) for r in turn]) / (2 * dt)
    force += rng.normal(0.0, 0.02, 3) + rng.normal(0.0, 0.05, force.shape)
    omega += rng.normal(0.0, 0.002, 3) + rng.normal(0.0, 0.005, omega.shape)
    return force, omega


def tilt_deg(est: np.ndarray, truth: np.ndarray) -> float:
    """Angle between the estimated and the true base z axes."""
    return float(np.degrees(np.arccos(np.clip(est[:3, 2] @ truth[:3, 2], -1.0, 1.0))))


def test_gravity_holds_attitude_and_height_on_a_ramp() -> None:
    """Up a 14 degree ramp raw ICP stays nearly level (point-to-point matching of the ground
    rings, which move with the sensor, holds the pitch) and its height falls behind; levelled
    with the IMU's gravity, roll/pitch and z stay close to the truth."""
    from robot_agent.slam.gravity import GravityEstimator

    period, columns, n = 0.1, 450, 120
    t_last = (columns - 1) / columns * period
    ref = np.arange(n) * period + t_last
    truth = hill_poses(ref)
    rng = np.random.default_rng(5)
    with bullet() as cid:
        caster = hills_world(cid)
        sweeps = [
            cast_sweep(cid, hill_poses, k * period, columns=columns, rng=rng, caster=caster)
            for k in range(n)
        ]
    wheel = [np.eye(4)] + [
        noisy_wheel(se2_delta(truth[k - 1], truth[k]), period, rng) for k in range(1, n)
    ]
    imu_t = np.arange(0.0, ref[-1] + 0.01, 0.01)
    accel, gyro = imu_samples(imu_t, rng)
    wheel_t = np.arange(0.0, ref[-1] + 0.02, 0.02)
    step = hill_poses(wheel_t + 1e-3)[:, :3, 3] - hill_poses(wheel_t)[:, :3, 3]
    speed = np.linalg.norm(step, axis=1) / 1e-3  # the wheels roll along the surface

    def run(cfg: SlamConfig, *, with_imu: bool) -> tuple[list[np.ndarray], list[float | None]]:
        odo = LidarOdometry(cfg, start_pose=truth[0], mount=MOUNT)
        grav = GravityEstimator()
        est, tilts = [], []
        for k, sw in enumerate(sweeps):
            t0 = k * period
            # Samples up to the end of the sweep, as the agent has them when the scan arrives
            for i in np.flatnonzero((imu_t > (ref[k - 1] if k else -1.0)) & (imu_t <= ref[k])):
                if with_imu:
                    grav.add_imu(imu_t[i], accel[i], gyro[i])
            for i in np.flatnonzero((wheel_t > (ref[k - 1] if k else -1.0)) & (wheel_t <= ref[k])):
                grav.add_wheel(wheel_t[i], speed[i], 0.0)
            obs = grav.up_between(ref[k - 1] if k else 0.0, ref[k])
            res = odo.update(sw.points, t0 + sw.times, wheel[k], gravity=obs)
            assert res.status in ("init", "icp"), res.reason
            est.append(res.pose_base_map)
            tilts.append(res.tilt_error_rad)
        return est, tilts

    raw, raw_tilts = run(SlamConfig(), with_imu=False)
    off, _ = run(SlamConfig(gravity_gain=0.0), with_imu=True)
    levelled, tilts = run(SlamConfig(), with_imu=True)

    # Without an IMU (or with levelling off) the odometry is plain KISS-ICP
    assert all(t is None for t in raw_tilts)
    np.testing.assert_allclose(np.array(off), np.array(raw), atol=1e-9)
    assert sum(t is not None for t in tilts) >= n - 2

    def errors(est: list[np.ndarray]) -> tuple[float, float]:
        """RMS tilt error (deg) and largest height error (m)."""
        tilt = [tilt_deg(e, g) for e, g in zip(est, truth, strict=True)]
        dz = [abs(e[2, 3] - g[2, 3]) for e, g in zip(est, truth, strict=True)]
        return float(np.sqrt(np.mean(np.square(tilt)))), max(dz)

    raw_tilt, raw_dz = errors(raw)
    tilt, dz = errors(levelled)
    print(f"rms tilt {raw_tilt:.2f} -> {tilt:.2f} deg, max |dz| {raw_dz:.3f} -> {dz:.3f} m")
    assert raw_tilt > 3.0 and raw_dz > 0.3, "the scene must challenge raw ICP"
    assert tilt < 0.3 * raw_tilt and tilt < 1.5
    assert dz < 0.3 * raw_dz and dz < 0.25
    lev_ate, raw_ate = ate(list(truth), levelled), ate(list(truth), raw)
    assert lev_ate.rmse_m < raw_ate.rmse_m


def test_level_toward_turns_only_roll_and_pitch_by_the_gain() -> None:
    from robot_agent.slam.gravity import level_toward, tilt_error

    truth = pose_matrix(1.0, 2.0, 0.5, 0.1, -0.2, 2.5)
    up_base = truth[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # what a still IMU reads
    est = truth.copy()
    est[:3, :3] = se3_exp(np.array([0, 0, 0, 0.03, -0.02, 0.0]))[:3, :3] @ truth[:3, :3]
    before = tilt_error(est, up_base)
    after = level_toward(est, up_base, gain=0.25, max_step_rad=1.0)
    assert tilt_error(after, up_base) == pytest.approx(0.75 * before, rel=1e-6)
    np.testing.assert_allclose(after[:3, 3], est[:3, 3])
    turn = se3_log(after @ se3_inv(est))[3:]  # about a horizontal axis: no yaw added
    assert abs(turn[2]) < 1e-12 and np.linalg.norm(turn) > 0.0
    capped = level_toward(est, up_base, gain=1.0, max_step_rad=0.01)
    assert tilt_error(capped, up_base) == pytest.approx(before - 0.01, abs=1e-9)
    full = level_toward(est, up_base, gain=1.0, max_step_rad=1.0)
    assert tilt_error(full, up_base) < 1e-9


def test_gravity_estimator_removes_wheel_acceleration_and_flags_bumps() -> None:
    from robot_agent.slam.gravity import GravityEstimator

    tilt = pose_matrix(0, 0, 0, 0.05, 0.2, 0.0)[:3, :3]
    up = tilt.T @ np.array([0.0, 0.0, 9.81])
    est = GravityEstimator()
    for k in range(21):  # accelerating at 1 m/s^2 while turning at 0.5 rad/s
        t = k * 0.01
        v = 0.5 + 1.0 * t
        est.add_wheel(t, v, 0.5)
        est.add_imu(t, up + np.array([1.0, v * 0.5, 0.0]))
    obs = est.up_between(0.0, 0.2)
    assert obs is not None and obs.samples == 21
    np.testing.assert_allclose(obs.up_base, up / 9.81, atol=2e-3)
    assert obs.dynamic_mps2 < 0.05
    est.add_imu(0.21, up + np.array([0.0, 0.0, 30.0]))  # a bump the wheels did not see
    assert est.up_between(0.15, 0.21).dynamic_mps2 > 0.5
    assert est.up_between(0.3, 0.4) is None
