"""Compiled navigation kernels against the numpy they replace: the same values to the bit."""

from __future__ import annotations

import math

import numpy as np

from robot_agent.nav.dwa import LocalField


def _clearance_numpy(field: LocalField, xy: np.ndarray, after_s: float = 0.0) -> np.ndarray:
    """``LocalField.clearance`` as numpy arrays compute it."""
    h, w = field.dist.shape
    col = np.clip(np.floor((xy[..., 0] - field.origin[0]) / field.resolution), -1, w - 2)
    row = np.clip(np.floor((xy[..., 1] - field.origin[1]) / field.resolution), -1, h - 2)
    out = field.dist[row.astype(np.intp) + 1, col.astype(np.intp) + 1]
    out = out - np.float32(math.sqrt(2.0) * field.resolution)
    mates = field.teammates
    if after_s and field.teammate_velocity is not None:
        mates = mates + after_s * field.teammate_velocity
    for mx, my in mates:
        out = np.minimum(out, np.hypot(xy[..., 0] - mx, xy[..., 1] - my) - field.teammate_radius)
    return out.astype(np.float64)


def test_local_field_clearance_matches_numpy_to_the_bit() -> None:
    rng = np.random.default_rng(3)
    dist = np.full((62, 62), np.inf, dtype=np.float32)
    dist[1:-1, 1:-1] = rng.uniform(0.0, 1.5, (60, 60)).astype(np.float32)
    for k in (0, 1, 3):
        field = LocalField(
            origin=np.array([-0.731, 2.113]),
            resolution=0.025,
            dist=dist,
            teammates=rng.uniform(-1.5, 3.5, (k, 2)),
            teammate_radius=0.45,
            teammate_velocity=rng.normal(0.0, 0.5, (k, 2)),
        )
        # Arcs inside and beyond the window, as rollouts give them: [S, T, 2] views of [S, T, 3]
        poses = rng.uniform(-1.5, 1.5, (40, 25, 3)) + [0.0, 2.8, 0.0]
        for after in (0.0, 1.5):
            got = field.clearance(poses[..., :2], after_s=after)
            want = _clearance_numpy(field, poses[..., :2], after)
            assert got.dtype == want.dtype and got.shape == want.shape
            assert np.array_equal(got.view(np.int64), want.view(np.int64))
        assert np.isinf(field.clearance(np.array([[50.0, 50.0]]))).all() == (k == 0)


def _cleared_numpy(mem_xy: np.ndarray, z: np.ndarray, sensor: np.ndarray, ends: np.ndarray):
    """Which remembered points the rays to ``ends`` clear, the rays prepared by numpy."""
    from robot_agent.nav.obstacle_memory import _BEARING_BINS, _cleared_by_rays

    rel = mem_xy - sensor[:2]
    d = np.hypot(rel[:, 0], rel[:, 1])
    c = np.nonzero(d > 0.5)[0]
    ray = ends - sensor
    rh = np.hypot(ray[:, 0], ray[:, 1])
    ok = rh > 1e-6
    ray, rh = ray[ok], rh[ok]
    scale = _BEARING_BINS / (2.0 * math.pi)
    rbin = (np.floor((np.arctan2(ray[:, 1], ray[:, 0]) + math.pi) * scale)).astype(np.intp)
    rbin %= _BEARING_BINS
    mbin = np.floor((np.arctan2(rel[c, 1], rel[c, 0]) + math.pi) * scale).astype(np.intp)
    mbin %= _BEARING_BINS
    cleared = np.zeros(len(mem_xy), dtype=bool)
    ray_z = np.ascontiguousarray(ray[:, 2])
    cleared[c] = _cleared_by_rays(mbin, d[c], z[c], rbin, rh, ray_z, float(sensor[2]))
    return cleared


def test_obstacle_memory_ray_clearing_matches_numpy_to_the_bit() -> None:
    from robot_agent.nav.obstacle_memory import ObstacleMemory

    rng = np.random.default_rng(5)
    for trial in range(20):
        mem = ObstacleMemory(
            max_age_s=5.0, voxel_m=0.05, blind_m=0.5, keep_radius_m=3.0,
            body_half_length_m=0.25, body_half_width_m=0.2,
        )  # fmt: skip
        n_mem = 300
        mem.xy = rng.uniform(-3.0, 3.0, (n_mem, 2))
        mem.z = rng.uniform(0.0, 0.6, n_mem)
        mem.t = np.zeros(n_mem)
        sensor = np.array([0.13, -0.07, 0.4])
        points = rng.uniform(-6.0, 6.0, (2000, 3))
        points[:20, :2] = sensor[:2]  # rays straight up or down: no horizontal length
        rays = rng.random(2000) < (0.0 if trial == 0 else 0.8)
        want = mem.xy[~_cleared_numpy(mem.xy, mem.z, sensor, points[rays])]
        mem._clear_by_rays(mem.xy, sensor, points, rays)
        assert np.array_equal(mem.xy, want)
        assert 0 < len(want) < n_mem or trial == 0


def _obstacles_numpy(lethal, r0, c0, ncell, k, scan_xy, local_origin, res):  # noqa: ANN001, ANN202
    """The local field's obstacle pixels as numpy arrays build them."""
    cells = np.zeros((ncell, k, ncell, k), dtype=bool)
    obst = cells.reshape(ncell * k, ncell * k)
    rows, cols = lethal.shape
    gr0, gr1 = max(r0, 0), min(r0 + ncell, rows)
    gc0, gc1 = max(c0, 0), min(c0 + ncell, cols)
    if gr0 < gr1 and gc0 < gc1:
        sub = lethal[gr0:gr1, gc0:gc1]
        cells[gr0 - r0 : gr1 - r0, :, gc0 - c0 : gc1 - c0, :] = sub[:, None, :, None]
    ij = np.floor((scan_xy[:, :2] - local_origin) / res).astype(np.int64)
    n = obst.shape[0]
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < n) & (ij[:, 1] >= 0) & (ij[:, 1] < n)
    obst[ij[ok, 1], ij[ok, 0]] = True
    return obst


def test_local_field_obstacles_match_numpy_to_the_bit() -> None:
    import cv2

    from robot_agent.nav import DWAPlanner, NavConfig, RobotLimits
    from robot_agent.nav.dwa import _obstacle_pixels

    planner = DWAPlanner(
        NavConfig(),
        RobotLimits(
            radius_m=0.3,
            max_speed_mps=1.0,
            max_yaw_rate_rps=2.0,
            max_accel_mps2=1.0,
            max_yaw_accel_rps2=3.0,
        ),
    )
    rng = np.random.default_rng(11)
    res, origin = 0.1, (-3.05, -2.95)
    lethal = rng.random((60, 60)) < 0.05
    for position in ([0.3, 0.2], [-2.9, -2.8], [2.7, 2.9], [10.0, 10.0]):
        k = max(1, round(res / planner.cfg.local_resolution_m))
        r = planner.window_radius
        c0 = int(math.floor((position[0] - r - origin[0]) / res))
        r0 = int(math.floor((position[1] - r - origin[1]) / res))
        ncell = int(math.ceil(2 * r / res)) + 1
        local = np.array([origin[0] + c0 * res, origin[1] + r0 * res])
        # Points all over, and on both sides of the window's edges
        size = ncell * res
        edges = local + np.array([[1e-3, 1e-3], [-1e-3, 0.5], [size - 1e-3, size - 1e-3]])
        edges = np.r_[edges, local + np.array([[size + 1e-3, 0.5], [0.5, -1e-3], [1.0, 1e-3]])]
        scan_xy = np.r_[rng.uniform(-4.0, 4.0, (500, 2)), edges]
        field = planner.local_field(
            np.asarray(position), scan_xy=scan_xy, teammates_xy=None, lethal=lethal,
            origin=origin, resolution=res,
        )  # fmt: skip
        obst = _obstacles_numpy(lethal, r0, c0, ncell, k, scan_xy, local, res / k)
        want = np.full((obst.shape[0] + 2,) * 2, np.inf, dtype=np.float32)
        if obst.any():
            src = np.ascontiguousarray(~obst, dtype=np.uint8)
            dt = cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            want[1:-1, 1:-1] = dt * np.float32(res / k)
        assert np.array_equal(field.origin, local)
        assert np.array_equal(field.dist, want)
        assert obst[0].any() and obst[:, -1].any() and obst[-1, -1] and not obst[-1, 0]
    free = np.ones((8, 8), dtype=np.uint8)
    assert _obstacle_pixels(np.ones((1, 1), bool), 1, 0, 4, np.zeros((0, 2)), 0, 0, 1, free) == 16
    assert free[4:8, 0:4].sum() == 0 and free.sum() == 48


def test_dwa_path_distance_matches_numpy_to_the_bit() -> None:
    from robot_agent.nav.dwa import _nearest_distance

    rng = np.random.default_rng(13)
    for n_path in (1, 2, 40):
        ends = rng.uniform(-3.0, 3.0, (300, 2))
        path = rng.uniform(-3.0, 3.0, (n_path, 2))
        want = np.linalg.norm(ends[:, None, :2] - path[None], axis=-1).min(axis=1)
        assert np.array_equal(_nearest_distance(ends, path), want)
    path[3] = np.nan
    assert np.isnan(_nearest_distance(ends, path)).all()
