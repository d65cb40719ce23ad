"""Shortcuts in perception and the exchange give the results of the plain computation, bit for bit.

Each test holds the plain computation (what the code did before the shortcut) as the
reference, runs the real code on the same input and compares with ``np.array_equal``: a
shortcut that changed any result by one bit fails here.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
from kiss_icp.preprocess import Preprocessor
from scipy.spatial import cKDTree

from robot_agent.comm_node import ExchangeNode
from robot_agent.exchange import GridSpec, MapExchange
from robot_agent.exchange.team_map import TeamMap, TileUpdate, fuse_sum
from robot_agent.exchange.tiles import encode_tile
from robot_agent.mapping.gapfill import _bucket_sort, gap_beams
from robot_agent.mapping.ground import PointClass
from robot_agent.mapping.occupancy import OccupancyGrid
from robot_agent.mapping.synthetic import scan
from robot_agent.perception import scan_points
from robot_agent.slam import LidarOdometry, SlamConfig
from robot_agent.slam.degeneracy import neighbourhood_covariances
from robot_agent.slam.deskew import deskew
from robot_agent.slam.se3 import is_rigid, se3_exp, se3_log, se3_scale, so3_log
from tests.unit.test_gapfill import _cluttered
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config.mapping import MappingConfig
from usar_swarm.base.geometry import planar_pose_matrix, pose_matrix, scan_to_points
from usar_swarm.base.messages import Scan

MOUNT = pose_matrix(0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
COLUMNS = 450


def _sweeps(n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(points in the sensor frame, stamps, wheel delta) of ``n`` sweeps along a gentle arc."""
    scene, rng = _cluttered(), np.random.default_rng(7)
    out, prev = [], planar_pose_matrix(-4.0, -1.0, 0.1)
    for k in range(n):
        base = planar_pose_matrix(-4.0 + 0.15 * k, -1.0 + 0.02 * k, 0.1 + 0.03 * k)
        sensor = base @ MOUNT
        yaw = math.atan2(sensor[1, 0], sensor[0, 0])
        pts, no_return = scan(
            scene, tuple(sensor[:3, 3]), yaw=yaw, columns=COLUMNS, noise_std=0.02, rng=rng
        )
        keep = ~no_return
        local = (pts[keep] - sensor[:3, 3]) @ sensor[:3, :3]
        stamps = np.tile(np.arange(COLUMNS) * (0.2 / COLUMNS), 16)[keep]
        out.append((local, stamps, np.linalg.inv(prev) @ base if k else np.eye(4)))
        prev = base
    return out


def _validate_reference(points: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The odometry's input check as a row mask, always copying."""
    points = np.asarray(points, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64).ravel()
    keep = np.isfinite(points).all(axis=1) & np.isfinite(times)
    return np.ascontiguousarray(points[keep]), times[keep]


def test_the_odometry_input_check_keeps_exactly_the_finite_points() -> None:
    odo = LidarOdometry(SlamConfig(), start_pose=np.eye(4), mount=MOUNT)
    points, stamps, _ = _sweeps(1)[0]
    bad_points, bad_stamps = points.copy(), stamps.copy()
    bad_points[5, 1], bad_points[9, 2], bad_stamps[11] = np.nan, np.inf, np.nan
    for p, t in ((points, stamps), (bad_points, bad_stamps), (points.astype(np.float32), stamps)):
        got, want = odo._validate(p, t, np.eye(4)), _validate_reference(p, t)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
        assert got[0].flags.c_contiguous and got[0].dtype == np.float64
    assert len(odo._validate(bad_points, bad_stamps, np.eye(4))[0]) == len(points) - 3


def test_a_sweep_with_bad_points_registers_as_the_same_sweep_without_them() -> None:
    """The no-copy path (every point finite) and the dropping path give identical poses."""
    clean = LidarOdometry(SlamConfig(voxel_size_m=0.75), start_pose=np.eye(4), mount=MOUNT)
    dirty = LidarOdometry(SlamConfig(voxel_size_m=0.75), start_pose=np.eye(4), mount=MOUNT)
    statuses = []
    for points, stamps, wheel in _sweeps(6):
        a = clean.update(points, stamps, wheel, dt=0.2)
        bad = np.insert(points, [3, 40], np.nan, axis=0)
        b = dirty.update(bad, np.insert(stamps, [3, 40], 0.1), wheel, dt=0.2)
        statuses.append(a.status)
        assert a.status == b.status and a.reason == b.reason
        assert np.array_equal(a.pose_base_map, b.pose_base_map)
        assert np.array_equal(a.points_base, b.points_base)
        assert a.planar_information == b.planar_information
    assert statuses[0] == "init" and statuses.count("icp") >= 4, statuses


def test_the_rotation_check_takes_the_rotation_part_of_the_full_log() -> None:
    rng = np.random.default_rng(11)
    for scale in (1e-9, 1e-4, 0.3, 3.1):
        for _ in range(20):
            xi = np.concatenate([rng.normal(size=3), scale * rng.normal(size=3)])
            t = se3_exp(xi)
            assert np.linalg.norm(so3_log(t[:3, :3])) == np.linalg.norm(se3_log(t)[3:])


def test_gap_beams_do_not_depend_on_the_order_of_the_points() -> None:
    """The beams are sorted by azimuth: any permutation of the input gives the same ends."""
    origin = np.array([-5.5, -3.5, 0.3])
    pts, no_return = scan(_cluttered(), tuple(origin), columns=COLUMNS)
    pts = pts[~no_return]
    grid = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0)))
    cls, t_free = grid._classify(pts, origin[None], np.zeros(len(pts), dtype=np.bool_))
    assert (cls == PointClass.OBSTACLE).sum() > 100
    step, max_gap = math.radians(0.2), math.radians(2.0)
    want = gap_beams(pts, origin, cls, t_free, step, max_gap, 0.05)
    assert len(want) > 500
    rng = np.random.default_rng(5)
    for _ in range(3):
        p = rng.permutation(len(pts))
        got = gap_beams(
            np.ascontiguousarray(pts[p]), origin, cls[p], t_free[p], step, max_gap, 0.05
        )
        assert np.array_equal(got, want)


def test_the_azimuth_bucket_sort_sorts() -> None:
    """Ties, both ends of the turn, one ulp inside them, sizes from none to a sweep."""
    rng = np.random.default_rng(23)
    for n in (0, 1, 2, 3, 7, 100, 7000):
        for _ in range(5):
            ang = rng.uniform(-math.pi, math.pi, n)
            if n >= 7:
                ang[: n // 3] = ang[0]  # a column's rings share an azimuth
                ang[1:5] = (
                    math.pi,
                    -math.pi,
                    np.nextafter(math.pi, 0.0),
                    -np.nextafter(math.pi, 0.0),
                )
            order = _bucket_sort(ang)
            assert np.array_equal(np.sort(order), np.arange(n))
            assert np.array_equal(ang[order], np.sort(ang))


def _tristate_reference(team: TeamMap) -> np.ndarray:
    q = team.fused_q()
    out = np.full(q.shape, -1, dtype=np.int8)
    out[q < team._free_q] = 0
    out[q > team._occ_q] = 1
    return out


def test_the_team_maps_views_follow_every_merge_and_are_the_callers_own() -> None:
    spec = GridSpec(shape=(70, 90), tile_cells=32)
    team, rng = TeamMap(spec), np.random.default_rng(2)
    for version in range(1, 6):
        updates = [
            TileUpdate(src, int(tile), version, encode_tile(rng.integers(-40, 40, (32, 32))))
            for src in ("r1", "r2")
            for tile in rng.choice(spec.n_tiles, 3, replace=False)
        ]
        team.apply(updates)
        want = _tristate_reference(team)
        h = hashlib.sha256(np.asarray(spec.shape, dtype=np.int64).tobytes())
        h.update(want.tobytes())
        got = team.tristate()
        assert np.array_equal(got, want) and team.digest() == h.hexdigest()
        got[:] = 1  # the caller's copy: the map's own stays as it was
        assert np.array_equal(team.tristate(), want) and team.digest() == h.hexdigest()


def test_the_sum_fusion_is_the_clipped_sum_of_the_sources() -> None:
    rng = np.random.default_rng(4)
    stack = rng.integers(-127, 128, (5, 32, 32)).astype(np.int8)
    stack[:, 0, :] = 127  # saturates upwards
    stack[:, 1, :] = -127  # and downwards
    want = np.clip(stack.astype(np.int32).sum(axis=0), -127, 127)
    fused = np.zeros((32, 32), dtype=np.int32)
    fused[...] = fuse_sum(stack)
    assert np.array_equal(fused, want)


def test_the_full_delta_size_follows_the_own_tiles() -> None:
    spec = GridSpec(shape=(70, 90), tile_cells=32)
    local = np.zeros(spec.shape, dtype=np.float32)
    node = ExchangeNode(
        radio=None,  # type: ignore[arg-type]  # the size needs no radio
        robot="r1",
        team=["r1", "r2"],
        grid=spec,
        local_map=lambda: local,
        pose=lambda: (0.0, 0.0, 0.0),
    )
    sizes = [node.full_delta_bytes()]
    for k in range(3):
        local[10 * k : 10 * k + 20, 30 * k : 30 * k + 25] += 1.5
        node.exchange.publish_local(local)
        sizes.append(node.full_delta_bytes())
        assert sizes[-1] == node._encoded_full_delta()
        other = MapExchange(robot="r2", grid=spec)  # a peer's tiles do not count
        other.publish_local(-local)
        delta = other.make_delta("r1", stamp=float(k))
        assert delta is not None and node.exchange.receive_delta(delta) > 0
        assert node.full_delta_bytes() == sizes[-1]
    assert sizes[0] == 0 and sizes[1] < sizes[2] < sizes[3]


def _is_rigid_reference(t: np.ndarray, atol: float) -> bool:
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        return False
    r = t[:3, :3]
    return bool(
        np.allclose(r.T @ r, np.eye(3), atol=atol)
        and np.linalg.det(r) > 0.0
        and np.allclose(t[3], [0.0, 0.0, 0.0, 1.0], atol=atol)
    )


def test_the_rigidity_check_agrees_with_allclose_and_the_determinant() -> None:
    rng = np.random.default_rng(9)
    verdicts = []
    for i in range(3000):
        t = se3_exp(rng.normal(size=6))
        if i % 3 == 0:  # rotations off by 1e-9 .. 1e-3
            t[:3, :3] += rng.normal(size=(3, 3)) * 10 ** rng.uniform(-9, -3)
        if i % 5 == 0:  # a last row off by 1e-8 .. 1e-4
            t[3, rng.integers(4)] += 10 ** rng.uniform(-8, -4)
        if i % 7 == 0:  # reflections
            t[:3, :3] = t[:3, :3][[1, 0, 2]]
        for atol in (1e-6, 1e-5):
            verdicts.append(_is_rigid_reference(t, atol))
            assert is_rigid(t, atol=atol) == verdicts[-1]
    assert 0.2 < np.mean(verdicts) < 0.8


def test_the_neighbourhood_covariances_are_numpys_to_the_bit() -> None:
    rng = np.random.default_rng(13)
    for _ in range(30):
        cloud = rng.normal(size=(int(rng.integers(20, 1500)), 3)) * 10 ** rng.uniform(-2, 2)
        queries = cloud[rng.choice(len(cloud), min(300, len(cloud)), replace=False)]
        _, idx = cKDTree(cloud).query(queries, k=10)
        nb = cloud[idx]
        centred = nb - nb.mean(axis=1, keepdims=True)
        want = np.einsum("mki,mkj->mij", centred, centred) / 10
        assert np.array_equal(neighbourhood_covariances(cloud, idx), want)


def _motions(rng: np.random.Generator) -> list[np.ndarray]:
    """Motions over a sweep: none, tiny (Sophus' series branches), a robot's, up to several
    radians; pure turns and pure shifts; half turns about each axis (the quaternion's
    non-trace branches)."""
    out = [np.eye(4)]
    for scale in (1e-13, 1e-9, 1e-6, 1e-3, 0.05, 0.3, 1.0, 2.0, 3.0):
        for kind in range(3):
            xi = rng.normal(size=6) * scale
            if kind == 1:
                xi[:3] = 0.0  # a pure turn
            elif kind == 2:
                xi[3:] *= 1e-12  # a shift with a rotation below Sophus' epsilon
            out.append(se3_exp(xi))
    for axis in range(3):
        for angle in (0.999 * math.pi, 0.75 * math.pi):
            xi = np.zeros(6)
            xi[:3], xi[3 + axis] = rng.normal(size=3), angle
            out.append(se3_exp(xi))
    return out


def test_the_deskew_is_kiss_icps_preprocessor_to_the_bit() -> None:
    """Sweeps deskewed by the odometry's motions and by motions up to 3 rad: the same points
    in the same order as KISS-ICP's C++ preprocessor (an order of a sum or a rounding changed
    anywhere in the exponential, the logarithm or the products moves some of them by an ulp
    at the larger motions)."""
    rng = np.random.default_rng(17)
    kiss = Preprocessor(max_range=100.0, min_range=0.0, deskew=True, max_num_threads=1)
    sweeps = _sweeps(3)
    cases = [(p, t, se3_scale(w, float(t.max() - t.min()) / 0.2)) for p, t, w in sweeps[1:]]
    points, stamps, _ = sweeps[0]
    cases += [(points, stamps, m) for m in _motions(rng)]
    moved = 0
    for p, t, motion in cases:
        want = kiss.preprocess(p, t, motion)
        got = deskew(p, t, motion, 0.0, 100.0)
        assert got.shape == want.shape
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        moved += not np.array_equal(got, p)
    assert moved == len(cases) - 1  # every motion but the identity moved the points


def test_the_deskew_keeps_kiss_icps_range_band() -> None:
    """Range limits set to points' own ranges, where summing the squares in another order
    would give another range: the points kept are KISS-ICP's (strictly inside the band)."""
    rng = np.random.default_rng(19)
    points, stamps, _ = _sweeps(1)[0]
    motion = se3_exp(rng.normal(size=6) * 0.3)
    moved = Preprocessor(max_range=1e9, min_range=0.0, deskew=True, max_num_threads=1).preprocess(
        points, stamps, motion
    )
    x, y, z = moved.T
    ours = np.sqrt((x * x + y * y) + z * z)
    other = np.sqrt(x * x + (y * y + z * z))
    differ = np.nonzero(ours != other)[0]
    assert len(differ) > 20
    for i in differ[:20]:
        for lo, hi in ((0.0, float(max(ours[i], other[i]))), (float(min(ours[i], other[i])), 1e9)):
            kiss = Preprocessor(max_range=hi, min_range=lo, deskew=True, max_num_threads=1)
            want = kiss.preprocess(points, stamps, motion)
            got = deskew(points, stamps, motion, lo, hi)
            assert got.shape == want.shape and np.array_equal(got, want)


def test_the_scans_points_are_scan_to_points_to_the_bit() -> None:
    """Received (read-only) float32 scans and float64 ones; no returns, and NaN, inf and
    negative ranges (which no valid message holds); the ring-major order and the firing times
    of the shared geometry helper."""
    rng = np.random.default_rng(29)
    for rings, cols, dtype in ((16, 450, np.float32), (16, 1800, np.float32), (4, 7, np.float64)):
        ranges = rng.uniform(0.3, 40.0, (rings, cols)).astype(dtype)
        ranges[rng.random((rings, cols)) < 0.2] = 0.0
        odd = ranges.copy()
        odd[0, :4] = (np.nan, np.inf, -1.0, 1e-30)
        sweeps = [
            Scan(
                robot="r1",
                stamp=3.0,
                seq=1,
                ranges=r,
                elevation=np.radians(np.linspace(-15.0, 15.0, rings)).astype(dtype),
                azimuth=np.linspace(-np.pi, np.pi, cols, endpoint=False).astype(dtype),
                col_time=(np.arange(cols) * (0.1 / cols)).astype(dtype),
                mount=[0.0] * 6,
                max_range=100.0,
            )  # fmt: skip
            for r in (ranges, odd)
        ]
        received = decode(encode(sweeps[0]), Scan)
        assert received is not None and not received.ranges.flags.writeable
        for msg in (*sweeps, received):
            want_pts, _, want_t = scan_to_points(
                msg.ranges, msg.elevation, msg.azimuth, msg.col_time
            )
            got_pts, got_t = scan_points(msg)
            assert got_pts.dtype == want_pts.dtype and got_t.dtype == want_t.dtype
            assert np.array_equal(got_pts.view(np.int64), want_pts.view(np.int64))
            assert np.array_equal(got_t.view(np.int64), want_t.view(np.int64))
            assert len(got_pts) > 0.7 * rings * cols
