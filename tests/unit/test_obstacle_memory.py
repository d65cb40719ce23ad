"""The local obstacle memory: marking, ray clearing, the blind disc, the own-body mask."""

from __future__ import annotations

import numpy as np

from robot_agent.nav.obstacle_memory import ObstacleMemory

EYE = np.eye(4)


def _memory(**kw: float) -> ObstacleMemory:
    args = dict(
        max_age_s=30.0,
        voxel_m=0.05,
        blind_m=0.5,
        keep_radius_m=5.0,
        body_half_length_m=0.25,
        body_half_width_m=0.2,
    )
    args.update(kw)
    return ObstacleMemory(**args)


def _scan(mem, now, pose, points, mark, rays=None, map_from_odom=EYE, sensor_z=0.4):
    points = np.asarray(points, float).reshape(-1, 3)
    mark = np.asarray(mark, bool)
    rays = np.ones(len(points), bool) if rays is None else np.asarray(rays, bool)
    mem.update(
        now,
        map_from_odom=map_from_odom,
        robot_pose=pose,
        sensor=np.array([pose[0], pose[1], sensor_z]),
        points=points,
        mark=mark,
        rays=rays,
    )


def test_a_point_in_the_blind_disc_persists_until_a_ray_clears_it_outside():
    mem = _memory()
    # Seen 1 m ahead
    _scan(mem, 0.0, (0.0, 0.0, 0.0), [[1.0, 0.0, 0.2]], [True])
    assert len(mem) == 1
    # The robot drives up to 0.45 m: no return from it, rays elsewhere (and ones that
    # pass right through it, inside the blind disc) do not clear it
    _scan(mem, 1.0, (0.55, 0.0, 0.0), [[3.0, 0.0, 0.0], [0.55, 3.0, 0.2]], [False, False])
    np.testing.assert_allclose(mem.points_xy(EYE), [[1.0, 0.0]])
    # Backed off to 2 m away: a ray ending beyond it at its height clears it
    _scan(mem, 2.0, (-1.0, 0.0, 0.0), [[4.0, 0.0, 0.0]], [False])
    assert len(mem) == 0


def test_a_ray_above_the_point_or_short_of_it_does_not_clear_it():
    mem = _memory()
    _scan(mem, 0.0, (0.0, 0.0, 0.0), [[1.0, 0.0, 0.1]], [True])
    # Over it (rising ray), and one that ends before it, and a no-return end beyond it
    _scan(
        mem, 0.5, (0.0, 0.0, 0.0),
        [[3.0, 0.0, 1.0], [0.95, 0.0, 0.1], [3.0, 0.0, 0.0]], [False, False, False],
        rays=[True, True, False],
    )  # fmt: skip
    assert len(mem) == 1
    # In another bearing: no effect either
    _scan(mem, 0.6, (0.0, 0.0, 0.0), [[0.0, 3.0, 0.0]], [False])
    assert len(mem) == 1


def test_points_in_the_own_footprint_old_or_far_are_dropped():
    mem = _memory(max_age_s=5.0, keep_radius_m=3.0)
    _scan(mem, 0.0, (0.0, 0.0, 0.0), [[1.0, 0.0, 0.2], [0.0, 1.0, 0.2], [2.0, 2.0, 0.2]], [1, 1, 1])
    assert len(mem) == 3
    # The robot now stands on the first point (it was wrong, or the robot pushed through)
    _scan(mem, 1.0, (1.0, 0.1, 0.0), np.zeros((0, 3)), [])
    np.testing.assert_allclose(mem.points_xy(EYE), [[0.0, 1.0], [2.0, 2.0]])
    # Far away (beyond keep radius from (-1.5, -1.5)), and later too old
    _scan(mem, 2.0, (-1.5, -1.5, 0.0), np.zeros((0, 3)), [])
    np.testing.assert_allclose(mem.points_xy(EYE), [[0.0, 1.0]])
    _scan(mem, 6.0, (-1.5, -1.5, 0.0), np.zeros((0, 3)), [])
    assert len(mem) == 0


def test_points_live_in_the_odometry_frame_and_one_per_voxel():
    mem = _memory()
    pts = [[1.0, 0.0, 0.1], [1.01, 0.01, 0.3], [1.0, 0.5, 0.2]]
    _scan(mem, 0.0, (0.0, 0.0, 0.0), pts, [True] * 3)
    assert len(mem) == 2  # the first two share a voxel; its column keeps the top height
    assert np.isclose(mem.z.max(), 0.3)
    # A SLAM correction moves the map frame against odom: the points move with it
    shift = np.eye(4)
    shift[:2, 3] = [0.2, -0.1]
    got = mem.points_xy(shift)
    np.testing.assert_allclose(np.sort(got[:, 1]), np.sort(mem.points_xy(EYE)[:, 1] - 0.1))
    np.testing.assert_allclose(got[:, 0], mem.points_xy(EYE)[:, 0] + 0.2)


def test_points_in_the_blind_disc_grow_by_the_margin():
    mem = _memory()
    _scan(mem, 0.0, (0.0, 0.0, 0.0), [[1.0, 0.0, 0.2], [0.0, 2.0, 0.2]], [True, True])
    # From (0.6, 0): the first point is 0.4 away (blind), the second is not
    out = mem.obstacle_xy(EYE, np.array([0.6, 0.0]), margin_m=0.1, step_m=0.025)
    d_first = np.hypot(out[:, 0] - 1.0, out[:, 1])
    assert np.isclose(d_first.max(where=d_first < 1.0, initial=0.0), 0.1)
    assert np.isclose(np.hypot(out[:, 0] - 0.6, out[:, 1]).min(), 0.3)
    assert (np.hypot(out[:, 0], out[:, 1] - 2.0) < 1e-9).sum() == 1
    assert len(out) > 40
    # Off: the points as they are
    np.testing.assert_allclose(
        mem.obstacle_xy(EYE, np.array([0.6, 0.0]), margin_m=0.0, step_m=0.025),
        mem.points_xy(EYE),
    )


def test_static_points_in_the_blind_disc_keep_no_margin():
    mem = _memory()
    _scan(mem, 0.0, (0.0, 0.0, 0.0), [[1.0, 0.0, 0.2], [1.0, 0.2, 0.2]], [True, True])
    wall = mem.obstacle_xy(
        EYE, np.array([0.7, 0.1]), margin_m=0.1, step_m=0.025, static=lambda p: p[:, 1] > 0.1
    )
    assert len(wall) > 40  # the first point grew, the second (a wall) did not
    assert (np.hypot(wall[:, 0] - 1.0, wall[:, 1] - 0.2) < 1e-9).sum() == 1
    assert np.hypot(wall[:, 0] - 1.0, wall[:, 1] - 0.2).min() < 1e-9


def test_row_keys_unique_as_rows() -> None:
    """np.unique over the packed keys: the rows' order, first indices and inverse of
    np.unique(axis=0), negative cells and repeats included."""
    from robot_agent.nav.obstacle_memory import _row_keys

    rng = np.random.default_rng(0)
    for n in (1, 2, 50, 3000):
        key = rng.integers(-60, 60, (n, 2)).astype(np.int64)
        order = np.argsort(-rng.random(n).round(1), kind="stable")
        rows, first, inverse = np.unique(key[order], axis=0, return_index=True, return_inverse=True)
        _, first_k, inverse_k = np.unique(
            _row_keys(key)[order], return_index=True, return_inverse=True
        )
        assert np.array_equal(first, first_k)
        assert np.array_equal(inverse.ravel(), inverse_k)
        assert np.array_equal(rows, key[order][first_k])


def _padded_clear(
    mbin: np.ndarray, dist: np.ndarray, top: np.ndarray, rbin: np.ndarray, ray_len: np.ndarray,
    ray_dz: np.ndarray, sensor_z: float,
) -> np.ndarray:  # fmt: skip
    """The clearing test as [points, rays of a bin] numpy matrices, for the compiled one."""
    from robot_agent.nav.obstacle_memory import _BEARING_BINS, _HEIGHT_TOL_M, _RANGE_TOL_M

    order = np.argsort(rbin, kind="stable")
    rbin, rh, dz = rbin[order], ray_len[order], ray_dz[order]
    counts = np.bincount(rbin, minlength=_BEARING_BINS)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    pad_rh = np.zeros((_BEARING_BINS, int(counts.max())))
    pad_dz = np.zeros_like(pad_rh)
    rank = np.arange(len(rbin)) - starts[rbin]
    pad_rh[rbin, rank], pad_dz[rbin, rank] = rh, dz
    r_end, z_end, dm = pad_rh[mbin], pad_dz[mbin], dist[:, None]
    beyond = r_end > dm + _RANGE_TOL_M
    with np.errstate(divide="ignore", invalid="ignore"):
        z_at = sensor_z + z_end * np.where(beyond, dm / np.maximum(r_end, 1e-9), 0.0)
    return (beyond & (z_at <= top[:, None] + _HEIGHT_TOL_M)).any(axis=1)


def test_ray_clearing_matches_the_padded_matrices() -> None:
    """Rays grouped by bin in a compiled loop clear exactly the points the [points, rays]
    matrices clear, on ties at the range and height tolerances too."""
    from robot_agent.nav.obstacle_memory import _BEARING_BINS, _cleared_by_rays

    rng = np.random.default_rng(5)
    cleared = kept = 0
    for case in range(30):
        n_pts, n_rays = int(rng.integers(1, 400)), int(rng.integers(1, 3000))
        mbin = rng.integers(0, _BEARING_BINS, n_pts)
        rbin = rng.integers(0, _BEARING_BINS, n_rays)
        dist, top = rng.uniform(0.4, 6.0, n_pts).round(1), rng.uniform(-0.2, 1.0, n_pts).round(2)
        ray_len = rng.uniform(0.0, 8.0, n_rays).round(1 if case % 2 else 6)
        ray_dz = rng.uniform(-0.6, 0.6, n_rays).round(2)
        want = _padded_clear(mbin, dist, top, rbin, ray_len, ray_dz, 0.4)
        got = _cleared_by_rays(mbin, dist, top, rbin, ray_len, ray_dz, 0.4)
        assert np.array_equal(got, want), f"case {case}"
        cleared, kept = cleared + int(want.sum()), kept + int((~want).sum())
    assert cleared > 100 and kept > 100, (cleared, kept)
