"""Compiled kernels on degenerate inputs: a numba kernel raises on a float division by zero
where numpy would not, so every kernel is driven over random and degenerate inputs here
(identical poses and points, zero intervals and steps, zero-length axes and rays), directly or
through the one function that calls it: the lidar's fire times and turn, the mapper (ground
classification, ray tracing, elevation, log-odds, gap filling), A*, the frontiers' Dijkstra,
and the embree caster's culling and Embree calls."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from robot_agent.mapping.ground import _band_exit, _sector
from robot_agent.mapping.raytrace import _pseudo_angle
from world_server.sensors.casters.embree import (
    _active_bodies,
    _bounding_spheres,
    _cones,
    _cull,
    _quat_matrices,
    _to_local,
)
from world_server.sensors.lidar_batch import _step_fans, _turned

RINGS = 4
angles = st.one_of(
    st.just(0.0),
    st.floats(1e-12, 1e-6),
    st.floats(1e-6, 0.5),
)


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    angle=angles,
    dt=st.one_of(st.just(0.0), st.floats(1e-6, 0.1)),
    cols=st.integers(1, 6),
)
def test_turned_never_divides_by_zero_and_keeps_ray_lengths(seed, angle, dt, cols):
    rng = np.random.default_rng(seed)
    rot0 = Rotation.random(random_state=seed).as_matrix()
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rot1 = rot0 @ Rotation.from_rotvec(angle * axis).as_matrix()
    local = rng.normal(size=(cols * RINGS, 3))
    out = np.full_like(local, np.nan)
    interval = dt / cols if dt > 0 else 0.0

    turned = _turned(out, local, RINGS, rot0, rot1, 0.0, interval, 0.0, dt)

    if turned:
        assert np.allclose(np.linalg.norm(out, axis=1), np.linalg.norm(local, axis=1))
        if dt == 0.0:  # every column fired at the end of the step: the whole turn
            assert np.allclose(out, local @ rot1.T, atol=1e-9)
    else:
        assert np.isnan(out).all()  # nothing written: the caller turns by rot1 alone
        assert angle < 1e-6


def test_turned_with_the_same_pose_twice_is_no_turn():
    rot = Rotation.from_euler("xyz", [0.1, -0.2, 2.0]).as_matrix()
    out = np.zeros((RINGS, 3))
    assert not _turned(out, np.ones((RINGS, 3)), RINGS, rot, rot.copy(), 0.0, 0.01, 0.0, 0.0)


# --------------------------------------------------------------------------- fire times


@settings(max_examples=150, deadline=None)
@given(
    n_cols=st.integers(0, 40),
    first=st.one_of(st.just(0.0), st.floats(-0.01, 0.02)),
    interval=st.one_of(st.just(0.0), st.floats(1e-9, 0.01)),
    dt=st.one_of(st.just(0.0), st.floats(1e-6, 0.02)),
    substeps=st.integers(0, 8),
)
def test_step_fans_split_every_due_column_once_whatever_the_times(
    n_cols, first, interval, dt, substeps
):
    pos0, pos1 = np.zeros(3), np.array([1.0, 0.0, 0.0])
    fans = _step_fans(n_cols, first, interval, pos0, pos1, 0.0, dt, substeps)
    assert sum(m for _, m in fans) == n_cols
    assert all(m > 0 and np.all(np.isfinite(o)) for o, m in fans)


# --------------------------------------------------------------------------- mapping

finite = st.floats(-50.0, 50.0, allow_nan=False)
tiny = st.one_of(st.just(0.0), st.just(-0.0), st.floats(-1e-300, 1e-300), finite)


@settings(max_examples=200, deadline=None)
@given(dx=tiny, dy=tiny, sectors=st.integers(1, 2048))
def test_sector_is_the_atan2_formula_even_for_a_zero_vector(dx, dy, sectors):
    s = _sector(dx, dy, sectors)
    want = min(int((np.arctan2(dy, dx) + np.pi) / (2.0 * np.pi) * sectors), sectors - 1)
    assert 0 <= s < sectors
    assert abs(s - want) <= 1 or {s, want} == {0, sectors - 1}  # a border or the seam


@settings(max_examples=300, deadline=None)
@given(oz=finite, pz=finite, z_top=finite)
def test_band_exit_is_a_share_of_the_beam(oz, pz, z_top):
    assert 0.0 <= _band_exit(oz, pz, z_top) <= 1.0
    assert _band_exit(oz, oz, z_top) in (0.0, 1.0)  # a flat beam: all in the band or none


@settings(max_examples=150, deadline=None)
@given(dx=tiny, dy=tiny)
def test_pseudo_angle_lies_in_zero_to_four(dx, dy):
    assert 0.0 <= _pseudo_angle(dx, dy) <= 4.0


def _scan(rng: np.random.Generator, origin: np.ndarray, n: int) -> np.ndarray:
    """Random points around ``origin`` with degenerate ones: on the origin, repeated, on cell
    borders, straight along an axis, at the same height as the sensor."""
    pts = origin + rng.normal(scale=3.0, size=(n, 3))
    pts[: n // 8] = origin  # zero-length beams
    if n:
        pts[n // 8 : n // 4] = pts[n // 4]  # one point many times
    pts[n // 4 : n // 3, :2] = np.round(pts[n // 4 : n // 3, :2] / 0.1) * 0.1  # cell borders
    pts[n // 3 : n // 2, 1] = origin[1]  # along the x axis
    pts[n // 2 : 2 * n // 3, 2] = origin[2]  # flat beams
    return pts


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 300), per_point=st.booleans())
def test_a_scan_with_degenerate_beams_maps_without_a_division_by_zero(seed, n, per_point):
    from robot_agent.mapping import OccupancyGrid
    from usar_swarm.base.config.mapping import MappingConfig

    rng = np.random.default_rng(seed)
    origin = np.array([rng.choice([0.0, 0.05, 1.23]), 0.0, 0.4])
    grid = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0)))
    pts = _scan(rng, origin, n)
    origins = np.repeat(origin[None], n, axis=0) if per_point and n else origin
    no_return = rng.random(n) < 0.1
    for _ in range(2):  # the second scan meets the first one's layers
        grid.integrate(pts, origins, no_return=no_return)
    assert np.all(np.isfinite(grid.log_odds))
    assert set(np.unique(grid.state())) <= {-1, 0, 1}


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 60),
    step=st.one_of(st.just(0.0), st.floats(1e-3, 0.5)),
    max_gap=st.one_of(st.just(0.0), st.floats(0.0, 7.0)),
)
def test_gap_beams_take_any_scan_and_any_step(seed, n, step, max_gap):
    from robot_agent.mapping.gapfill import gap_beams

    rng = np.random.default_rng(seed)
    origin = np.array([0.5, -0.5, 0.4])
    pts = _scan(rng, origin, n)
    cls = rng.integers(0, 8, n).astype(np.uint8)
    t_free = rng.choice([0.0, 0.5, 1.0], n)
    out = gap_beams(pts, origin, cls, t_free, step, max_gap, 0.1)
    assert out.ndim == 2 and out.shape[1] == 2 and np.all(np.isfinite(out))


# --------------------------------------------------------------------------- planning


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rows=st.integers(1, 12),
    cols=st.integers(1, 12),
    cost_weight=st.one_of(st.just(0.0), st.floats(0.0, 10.0)),
    h_weight=st.one_of(st.just(0.0), st.floats(0.0, 3.0)),
)
def test_astar_on_any_small_grid_returns_a_path_or_none(seed, rows, cols, cost_weight, h_weight):
    from robot_agent.nav.astar import astar_cells

    rng = np.random.default_rng(seed)
    cost = rng.choice([0, 0, 0, 100, 254], size=(rows, cols)).astype(np.uint8)
    start = (int(rng.integers(rows)), int(rng.integers(cols)))
    goal = start if rng.random() < 0.3 else (int(rng.integers(rows)), int(rng.integers(cols)))
    found = astar_cells(cost, start, goal, cost_weight=cost_weight, heuristic_weight=h_weight)
    if found is not None:
        path, total, _ = found
        assert tuple(path[0]) == start and tuple(path[-1]) == goal
        assert np.isfinite(total) and total >= 0.0


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rows=st.integers(1, 10),
    cols=st.integers(1, 10),
    max_cost=st.one_of(st.just(0.0), st.just(np.inf), st.floats(0.0, 20.0)),
)
def test_dijkstra_from_repeated_or_blocked_sources_gives_finite_or_inf(seed, rows, cols, max_cost):
    from robot_agent.frontiers.costfield import multi_source_dijkstra

    rng = np.random.default_rng(seed)
    open_ = rng.random((rows, cols)) < rng.choice([0.0, 0.5, 1.0])
    src = np.column_stack([rng.integers(rows, size=3), rng.integers(cols, size=3)])
    src[1] = src[0]  # a source twice
    weight = rng.choice([0.0, 1.0], size=(rows, cols))
    dist, anchor = multi_source_dijkstra(open_, src, step_weight=weight, max_cost=max_cost)
    assert np.all((dist >= 0) | np.isinf(dist)) and not np.isnan(dist).any()
    assert np.all(dist[src[:, 0], src[:, 1]] == 0.0)
    assert np.all((anchor >= -1) & (anchor < rows * cols))


# --------------------------------------------------------------------------- the caster


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 6))
def test_quaternions_of_any_norm_give_finite_rotations(seed, n):
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(n, 4)) * rng.choice([0.0, 1e-200, 1.0, 1e3], size=(n, 1))
    rot = _quat_matrices(quat)
    assert np.all(np.isfinite(rot))
    ok = np.linalg.norm(quat, axis=1) > 1e-100
    assert np.allclose(rot[ok] @ rot[ok].transpose(0, 2, 1), np.eye(3), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 12), bodies=st.integers(0, 3))
def test_culling_takes_degenerate_rays_spheres_and_bodies(seed, n, bodies):
    rng = np.random.default_rng(seed)
    links = rng.integers(0, 3, size=bodies)  # bodies without links too
    body_start = np.concatenate([[0], np.cumsum(links)]).astype(np.int64)
    nl = int(body_start[-1])
    rot = np.repeat(np.eye(3)[None], nl, axis=0)
    pos = rng.normal(size=(nl, 3))
    local_c = np.zeros((nl, 3))
    link_r = rng.choice([0.0, 0.3], size=nl)
    link_c, body_c, body_r = _bounding_spheres(rot, pos, local_c, link_r, body_start)
    assert np.all(np.isfinite(body_c)) and np.all(body_r >= 0)

    origin = pos[0] if nl and rng.random() < 0.5 else np.zeros(3)  # inside a sphere
    o = np.repeat(origin[None], n, axis=0).astype(np.float32)
    d = _unit(rng, n)
    d[: n // 3] = 0.0  # zero-length directions
    d[n // 3 : n // 2] = np.eye(3)[rng.integers(3, size=n // 2 - n // 3)]  # along an axis
    d = d.astype(np.float32)
    tmax = rng.choice([0.0, 30.0], size=n).astype(np.float32)
    offsets, rays = _cull(o, d, tmax, body_c, body_r, body_start, link_c, link_r, -1)
    assert offsets[-1] == rays.size
    u, cos, near = _cones(origin, body_c, body_r)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(cos))
    active = _active_bodies(origin, d.astype(np.float64), tmax, u, cos, near, -1)
    assert active.shape == (bodies,)
    box_lo, box_hi = -np.ones((nl, 3)), np.ones((nl, 3))
    kept_at, kept, lo, ld = _to_local(o, d, tmax, rays, offsets, rot, pos, box_lo, box_hi)
    assert kept_at[-1] == kept.size and np.all(np.isfinite(lo)) and np.all(np.isfinite(ld))


def test_the_caster_takes_zero_length_rays_zero_ranges_and_rays_from_inside(client: int):
    from tests.unit.test_lidar import build_clutter
    from world_server.sensors.casters import make_caster

    hf, r1, r2 = build_clutter(client)
    caster = make_caster("embree", client, robots=[r1, r2], heightfields=[hf])
    caster.update_dynamic()
    rng = np.random.default_rng(3)
    n = 64
    origins = np.zeros((n, 3))
    origins[n // 2 :] = rng.normal(size=(n // 2, 3))
    dirs = _unit(rng, n)
    dirs[: n // 4] = 0.0
    for max_range in (0.0, 1e-9, 30.0):
        dist = caster.cast(origins, dirs, max_range, exclude_robot=r1)
        assert dist.shape == (n,) and not np.isnan(dist).any()
        assert np.all((dist >= 0.0) | np.isinf(dist))
    fans = caster.cast_fans(
        origins[:2], dirs[: n // 2], [n // 4, n // 4], 0.0, exclude_robots=[r1, r2]
    )
    assert fans.shape == (n // 2,)
