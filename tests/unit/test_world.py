"""World generation, world files, start layouts, truth grid and the PyBullet scene."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from scipy import ndimage

from usar_swarm.base.config.models import ObstaclesConfig, TeamConfig, TerrainConfig, WorldConfig
from world_server.world import (
    CATALOG,
    Obstacle,
    Part,
    WorldSpec,
    gap_m,
    generate_world,
    height_at,
    layout_centres,
    slope_deg_at,
    start_poses,
    truth_grid,
    world_from_config,
)
from world_server.world.catalog import CORE_RADIUS_M
from world_server.world.scene import build_scene

ROBOT_R = 0.5 * math.hypot(0.508, 0.430)  # Jackal footprint circle
REPO = Path(__file__).resolve().parents[2]


def _cfg(size=(20.0, 20.0), *, density=0.06, slope=0.0, **kw) -> WorldConfig:
    return WorldConfig(
        size_m=size,
        obstacles=ObstaclesConfig(density=density),
        terrain=TerrainConfig(max_slope_deg=slope, **kw),
    )


@pytest.fixture(scope="module")
def hilly() -> WorldSpec:
    return generate_world(
        _cfg((30.0, 20.0), density=0.045, slope=30.0, steep_share=0.4),
        seed=11,
        robot_radius_m=ROBOT_R,
    )


@pytest.fixture(scope="module")
def dense() -> WorldSpec:
    # Asks for more than spaced placement holds, so obstacles gather into piles
    return generate_world(_cfg((24.0, 24.0), density=0.15), seed=4, robot_radius_m=ROBOT_R)


@pytest.fixture(scope="module")
def spaced() -> WorldSpec:
    # Below spaced placement's saturation: every obstacle keeps the gap
    return generate_world(_cfg((24.0, 24.0), density=0.05), seed=4, robot_radius_m=ROBOT_R)


# ----------------------------------------------------------------------------- helpers


def _boundary(part: Part, o: Obstacle, step: float = 0.02) -> np.ndarray:
    """Points [n, 2] on the outline of a part seen from above, in world coordinates."""
    hx, hy = part.half_extents[0], part.half_extents[1]
    if part.shape == "cylinder":
        a = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * hx / step), 16), endpoint=False)
        local = np.stack([hx * np.cos(a), hx * np.sin(a)], 1)
    else:
        ts = [np.linspace(-1, 1, max(int(2 * h / step), 2) + 1) for h in (hx, hy)]
        local = np.concatenate(
            [
                np.stack([ts[0] * hx, np.full_like(ts[0], -hy)], 1),
                np.stack([ts[0] * hx, np.full_like(ts[0], hy)], 1),
                np.stack([np.full_like(ts[1], -hx), ts[1] * hy], 1),
                np.stack([np.full_like(ts[1], hx), ts[1] * hy], 1),
            ]
        )
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    local = local @ np.array([[c, s], [-s, c]]) + part.offset[:2]
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    return local @ np.array([[c, s], [-s, c]]) + (o.x, o.y)


def _distance_to_part(pts: np.ndarray, part: Part, o: Obstacle) -> np.ndarray:
    """Exact signed distance from world points to a part's footprint."""
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    d = pts - (o.x, o.y)
    local = d @ np.array([[c, -s], [s, c]]) - part.offset[:2]
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    local = local @ np.array([[c, -s], [s, c]])
    if part.shape == "cylinder":
        return np.hypot(local[:, 0], local[:, 1]) - part.radius
    q = np.abs(local) - part.half_extents[:2]
    return np.hypot(*np.maximum(q, 0).T) + np.minimum(q.max(axis=1), 0)


def _reach(o: Obstacle) -> float:
    return max(math.hypot(*pt.offset[:2]) + math.hypot(*pt.half_extents[:2]) for pt in o.parts)


# ----------------------------------------------------------------------------- files


def test_same_seed_gives_identical_file_and_other_seed_differs(tmp_path: Path) -> None:
    cfg = _cfg(slope=20.0)
    a = generate_world(cfg, seed=7, robot_radius_m=ROBOT_R).save(tmp_path / "a.json")
    b = generate_world(cfg, seed=7, robot_radius_m=ROBOT_R).save(tmp_path / "b.json")
    c = generate_world(cfg, seed=8, robot_radius_m=ROBOT_R).save(tmp_path / "c.json")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    # Another interpreter (other hash seed) writes the same bytes
    code = (
        "import sys, math; from usar_swarm.base.config.models import *; "
        "from world_server.world import generate_world; "
        "cfg = WorldConfig(terrain=TerrainConfig(max_slope_deg=20.0)); "
        f"generate_world(cfg, seed=7, robot_radius_m={ROBOT_R!r}).save(sys.argv[1])"
    )
    subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "d.json")],
        check=True,
        cwd=REPO,
        env={"PYTHONHASHSEED": "123", "PATH": ""},
    )
    assert (tmp_path / "d.json").read_bytes() == a.read_bytes()


def test_save_load_round_trip_is_exact(tmp_path: Path, hilly: WorldSpec) -> None:
    loaded = WorldSpec.load(hilly.save(tmp_path / "w.json"))
    assert loaded == hilly
    assert np.array_equal(loaded.terrain.heights, hilly.terrain.heights)
    assert loaded.terrain.heights.dtype == np.float32
    assert loaded.to_json() == hilly.to_json()
    flat = WorldSpec.empty((9.0, 5.5))
    flat.obstacles.append(Obstacle("crate", 1.0, -0.3, 0.7, (Part.box(0.4, 0.3, 0.35),)))
    assert WorldSpec.load(flat.save(tmp_path / "f.json")) == flat


def test_world_from_config_loads_a_saved_file(tmp_path: Path) -> None:
    cfg = _cfg(density=0.03)
    made = world_from_config(cfg, seed=4, robot_radius_m=ROBOT_R)
    assert made == generate_world(cfg, seed=4, robot_radius_m=ROBOT_R)
    cfg.seed = 9  # the world's own seed wins over the run seed
    assert world_from_config(cfg, seed=4, robot_radius_m=ROBOT_R).seed == 9
    cfg.file = made.save(tmp_path / "w.json")
    assert world_from_config(cfg, seed=123, robot_radius_m=ROBOT_R) == made


def test_load_rejects_other_versions(tmp_path: Path) -> None:
    d = WorldSpec.empty((10.0, 10.0)).to_dict()
    d["version"] = 99
    with pytest.raises(ValueError, match="world file version 99, this code reads version 1"):
        WorldSpec.from_dict(d)


# ----------------------------------------------------------------------------- geometry


def test_walls_at_half_size_in_a_non_square_world(client: int) -> None:
    spec = generate_world(_cfg((30.0, 20.0)), seed=3, robot_radius_m=ROBOT_R)
    t = spec.wall_thickness_m
    boxes = [
        (
            w.offset[0] - w.half_extents[0],
            w.offset[1] - w.half_extents[1],
            w.offset[0] + w.half_extents[0],
            w.offset[1] + w.half_extents[1],
        )
        for w in spec.walls
    ]
    assert min(b[0] for b in boxes) == pytest.approx(-15.0)
    assert max(b[2] for b in boxes) == pytest.approx(15.0)
    assert min(b[1] for b in boxes) == pytest.approx(-10.0)
    assert max(b[3] for b in boxes) == pytest.approx(10.0)
    # In PyBullet, rays from the middle along the axes stop at the inner wall faces
    spec.obstacles.clear()
    scene = build_scene(client, spec)
    z = 0.5
    ends = [(20, 0, z), (-20, 0, z), (0, 14, z), (0, -14, z)]
    starts = [(0.0, 0.0, z)] * 4
    hits = p.rayTestBatch(starts, ends, physicsClientId=client)
    for (body, _, _, pos, _), want in zip(
        hits, [(15 - t, 0), (-15 + t, 0), (0, 10 - t), (0, -10 + t)], strict=True
    ):
        assert scene.classify(body) == ("wall", "wall")
        assert pos[0] == pytest.approx(want[0], abs=1e-3)
        assert pos[1] == pytest.approx(want[1], abs=1e-3)


def test_gap_rule_holds_between_all_obstacles_and_walls(spaced: WorldSpec) -> None:
    gap = gap_m(_cfg(), ROBOT_R)
    obs = spaced.obstacles
    assert len(obs) > 20
    x0, y0, x1, y1 = spaced.interior
    outlines = [np.concatenate([_boundary(pt, o) for pt in o.parts]) for o in obs]
    for pts in outlines:
        assert pts[:, 0].min() >= x0 + gap - 1e-6 and pts[:, 0].max() <= x1 - gap + 1e-6
        assert pts[:, 1].min() >= y0 + gap - 1e-6 and pts[:, 1].max() <= y1 - gap + 1e-6
    checked = 0
    for i, oi in enumerate(obs):
        for j in range(i + 1, len(obs)):
            oj = obs[j]
            if math.hypot(oi.x - oj.x, oi.y - oj.y) > _reach(oi) + _reach(oj) + gap:
                continue
            d = min(_distance_to_part(outlines[j], pt, oi).min() for pt in oi.parts)
            assert d >= gap - 0.01, f"obstacles {i} and {j} are {d:.3f} m apart"
            checked += 1
    assert checked > 10


def test_achieved_density_close_to_requested() -> None:
    spec = generate_world(_cfg((30.0, 30.0), density=0.05), seed=2, robot_radius_m=ROBOT_R)
    grid = truth_grid(spec, resolution=0.05)
    x0, y0, x1, y1 = spec.interior
    xs, ys = grid.cell_centres()
    inside = ((xs > x0) & (xs < x1))[None, :] & ((ys > y0) & (ys < y1))[:, None]
    achieved = grid.occupied[inside].mean()
    assert achieved == pytest.approx(0.05, rel=0.1)
    assert spec.info["density_achieved"] == pytest.approx(0.05, rel=0.05)


def test_free_space_is_one_connected_region(dense: WorldSpec, hilly: WorldSpec) -> None:
    for spec in (dense, hilly):
        grid = truth_grid(spec, resolution=0.05)
        free = ndimage.distance_transform_edt(~grid.occupied) * 0.05 > ROBOT_R
        _, n = ndimage.label(free, structure=np.ones((3, 3)))
        assert n == 1


def _ring(rng: np.random.Generator) -> tuple[Part, ...]:
    """A closed square ring of walls: the space inside is a pocket no robot can reach."""
    a, t = 1.2, 0.1
    return (
        Part.box(a, t, 0.3, y=a - t),
        Part.box(a, t, 0.3, y=-a + t),
        Part.box(t, a - 2 * t, 0.3, x=a - t),
        Part.box(t, a - 2 * t, 0.3, x=-a + t),
    )


def test_obstacles_enclosing_a_pocket_are_dropped(monkeypatch: pytest.MonkeyPatch) -> None:
    ring = CATALOG["rubble"].__class__("rubble", "test ring", _ring, (0.5, 0.5, 0.5, 1.0))
    monkeypatch.setitem(CATALOG, "rubble", ring)
    cfg = _cfg((20.0, 20.0), density=0.08)
    cfg.obstacles.kinds = {"rubble": 1.0, "crate": 1.0}
    spec = generate_world(cfg, seed=5, robot_radius_m=ROBOT_R)
    assert spec.info["obstacles_dropped_for_connectivity"] > 0
    assert all(o.kind == "crate" for o in spec.obstacles)
    grid = truth_grid(spec, resolution=0.05)
    free = ndimage.distance_transform_edt(~grid.occupied) * 0.05 > ROBOT_R
    assert ndimage.label(free, structure=np.ones((3, 3)))[1] == 1


def test_catalog_sizes_are_real_sizes() -> None:
    rng = np.random.default_rng(0)
    expect = {  # (min, max) of footprint extent and height, metres
        "crate": ((0.6, 1.2 * math.sqrt(2)), (0.6, 1.2)),
        "garbage_bin": ((0.54, 0.66), (0.9, 1.1)),
        "traffic_cone": ((0.34, 0.38 * math.sqrt(2)), (0.66, 0.74)),
        "bookshelf": ((0.81, 1.05), (1.65, 1.95)),
        "dumpster": ((1.65, 2.3), (1.19, 1.41)),
        "rubble": ((0.6, 1.5), (0.2, 0.5)),
    }
    for name, ((lo, hi), (hlo, hhi)) in expect.items():
        for _ in range(30):
            parts = CATALOG[name].sample(rng)
            o = Obstacle(name, 0.0, 0.0, 0.0, parts)
            pts = np.concatenate([_boundary(pt, o) for pt in parts])
            extent = np.ptp(pts, axis=0).max()
            top = max(pt.offset[2] + pt.half_extents[2] for pt in parts)
            assert lo - 1e-6 <= extent <= hi + 1e-6, (name, extent)
            # The solid core around the origin that generation relies on
            core = max(-_distance_to_part(np.zeros((1, 2)), pt, o)[0] for pt in parts)
            assert core >= CORE_RADIUS_M, (name, core)
            assert hlo - 1e-6 <= top <= hhi + 1e-6, (name, top)


# ----------------------------------------------------------------------------- layouts


@pytest.mark.parametrize("start", ["bottom_left", "top_right", "middle"])
def test_start_poses_are_collision_free(dense: WorldSpec, start: str) -> None:
    grid = truth_grid(dense, resolution=0.05)
    xs, ys = grid.cell_centres()
    gx, gy = np.meshgrid(xs, ys)
    centre = layout_centres(dense.size)[start]
    for count in [*range(1, 9), 10]:
        team = TeamConfig(count=count, start=start)
        poses = start_poses(team, dense, robot_radius_m=ROBOT_R)
        assert len(poses) == count
        for k, (x, y, yaw) in enumerate(poses):
            near = np.hypot(gx - x, gy - y) <= ROBOT_R
            assert near.any() and not grid.occupied[near].any(), (start, count, k)
            assert math.hypot(x - centre[0], y - centre[1]) < 1.2 * (math.sqrt(count) + 2)
            if start != "middle":  # corners face into the world
                assert math.cos(yaw) * -x + math.sin(yaw) * -y > 0
        xy = np.array([pp[:2] for pp in poses])
        d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
        assert (d[np.triu_indices(count, 1)] >= 2 * ROBOT_R).all()


def test_explicit_poses_that_collide_name_the_robot() -> None:
    spec = WorldSpec.empty((10.0, 10.0))
    spec.obstacles.append(Obstacle("crate", 2.0, 2.0, 0.0, (Part.box(0.5, 0.5, 0.5),)))
    ok = TeamConfig(count=2, start="explicit", poses=[(0, 0, 0), (-2, 0, 1.0)])
    assert start_poses(ok, spec, robot_radius_m=ROBOT_R) == [(0, 0, 0), (-2, 0, 1.0)]
    bump = TeamConfig(count=2, start="explicit", poses=[(0, 0, 0), (0.4, 0, 0)])
    with pytest.raises(
        ValueError,
        match=r"robot 'r2' at \(0\.40, 0\.00\) collides with robot "
        r"'r1'",
    ):
        start_poses(bump, spec, robot_radius_m=ROBOT_R)
    inside = TeamConfig(count=1, start="explicit", poses=[(2.5, 2.2, 0)], names=["alpha"])
    with pytest.raises(
        ValueError,
        match=r"robot 'alpha' at \(2\.50, 2\.20\) collides with "
        r"obstacle 0 \(crate\)",
    ):
        start_poses(inside, spec, robot_radius_m=ROBOT_R)
    wall = TeamConfig(count=1, start="explicit", poses=[(4.7, 0, 0)])
    with pytest.raises(ValueError, match="robot 'r1' at .* collides with a wall"):
        start_poses(wall, spec, robot_radius_m=ROBOT_R)


# ----------------------------------------------------------------------------- truth grid


@pytest.mark.parametrize("res", [0.1, 0.05, 0.3])
def test_truth_grid_matches_hand_made_geometry(res: float) -> None:
    # Edges chosen off every cell centre, so float rounding cannot decide a cell
    spec = WorldSpec.empty((10.0, 8.0), wall_thickness_m=0.23)
    box_c, box_h = (1.033, 2.013), (0.52, 0.27)
    cyl_c, cyl_r = (-2.04, -1.47), 0.61
    spec.obstacles.append(Obstacle("crate", *box_c, 0.0, (Part.box(*box_h, 0.5),)))
    spec.obstacles.append(Obstacle("garbage_bin", *cyl_c, 1.1, (Part.cylinder(cyl_r, 1.0),)))
    grid = truth_grid(spec, resolution=res)
    rows, cols = math.ceil(8.0 / res - 1e-9), math.ceil(10.0 / res - 1e-9)
    assert grid.occupied.shape == (rows, cols) and grid.origin == (-5.0, -4.0)

    # Independent brute force over cell centres
    want = np.zeros((rows, cols), dtype=bool)
    for r in range(rows):
        y = -4.0 + (r + 0.5) * res
        for c in range(cols):
            x = -5.0 + (c + 0.5) * res
            wall = abs(x) >= 5.0 - 0.23 or abs(y) >= 4.0 - 0.23
            box = abs(x - box_c[0]) <= box_h[0] and abs(y - box_c[1]) <= box_h[1]
            cyl = (x - cyl_c[0]) ** 2 + (y - cyl_c[1]) ** 2 <= cyl_r**2
            want[r, c] = wall or box or cyl
    assert np.array_equal(grid.occupied, want)
    assert np.array_equal(grid.traversable, ~want)
    # Areas agree with the shapes, within a cell along the outline
    for centre, area, rim in (
        (box_c, 4 * box_h[0] * box_h[1], 4 * sum(box_h)),
        (cyl_c, math.pi * cyl_r**2, 2 * math.pi * cyl_r),
    ):
        r0, c0 = grid.cell_of(*centre)
        k = math.ceil(1.0 / res)  # a 2 m window holds the shape and nothing else
        window = grid.occupied[r0 - k : r0 + k + 1, c0 - k : c0 + k + 1]
        assert abs(window.sum() * res**2 - area) <= rim * res


def test_rotated_box_in_truth_grid() -> None:
    spec = WorldSpec.empty((8.0, 8.0))
    spec.obstacles.append(
        Obstacle("bookshelf", 0.3, -0.2, math.radians(30), (Part.box(0.45, 0.175, 0.9),))
    )
    grid = truth_grid(spec, resolution=0.02)
    xs, ys = grid.cell_centres()
    inner = (np.abs(xs) < 3.5)[None, :] & (np.abs(ys) < 3.5)[:, None]
    assert grid.occupied[inner].sum() * 0.02**2 == pytest.approx(0.9 * 0.35, rel=0.05)
    along = (math.cos(math.radians(30)), math.sin(math.radians(30)))
    tip_in = (0.3 + 0.43 * along[0], -0.2 + 0.43 * along[1])
    tip_out = (0.3 + 0.47 * along[0], -0.2 + 0.47 * along[1])
    assert grid.occupied[grid.cell_of(*tip_in)] and not grid.occupied[grid.cell_of(*tip_out)]


# ----------------------------------------------------------------------------- terrain


def test_heightfield_in_pybullet_matches_height_at(client: int, hilly: WorldSpec) -> None:
    scene = build_scene(client, hilly)
    rng = np.random.default_rng(1)
    xs, ys = rng.uniform(-14.5, 14.5, 300), rng.uniform(-9.5, 9.5, 300)
    hits = p.rayTestBatch(
        [(x, y, 20.0) for x, y in zip(xs, ys, strict=True)],
        [(x, y, -20.0) for x, y in zip(xs, ys, strict=True)],
        physicsClientId=client,
    )
    on_ground = [
        (h[3][2], x, y) for h, x, y in zip(hits, xs, ys, strict=True) if h[0] == scene.ground_id
    ]
    assert len(on_ground) > 100
    z, gx, gy = np.array(on_ground).T
    assert np.abs(z - height_at(hilly, gx, gy)).max() < 0.02
    assert np.ptp(z) > 0.5  # the test is not on flat ground
    # Obstacles stand on the ground with their parts where the spec says
    tops = [
        (o, max(pt.offset[2] + pt.half_extents[2] for pt in o.parts))
        for o in hilly.obstacles
        if len(o.parts) == 1
    ]
    hits = p.rayTestBatch(
        [(o.x, o.y, 20.0) for o, _ in tops],
        [(o.x, o.y, -20.0) for o, _ in tops],
        physicsClientId=client,
    )
    for (o, top), h in zip(tops, hits, strict=True):
        assert scene.classify(h[0]) == ("obstacle", o.kind)
        assert h[3][2] == pytest.approx(o.z + top, abs=1e-3)
        assert o.z <= float(height_at(hilly, o.x, o.y)) + 1e-6


def test_max_slope_is_as_configured_and_starts_are_flat(hilly: WorldSpec) -> None:
    step = 0.05
    xs, ys = np.arange(-15, 15, step), np.arange(-10, 10, step)
    gx, gy = np.meshgrid(xs, ys)
    z = height_at(hilly, gx, gy)
    sy, sx = np.gradient(z, step, step)
    steepest = np.degrees(np.arctan(np.hypot(sx, sy))).max()
    assert steepest == pytest.approx(30.0, abs=2.5)
    for cx, cy in layout_centres(hilly.size).values():
        assert float(height_at(hilly, cx, cy)) == 0.0
        assert float(slope_deg_at(hilly, cx, cy)) == 0.0
    # Steep hills make some free cells not traversable; a gentle world has none
    grid = truth_grid(hilly, resolution=0.2)
    assert (~grid.traversable & ~grid.occupied).any()
    gentle = generate_world(_cfg((20.0, 20.0), slope=15.0), seed=11, robot_radius_m=ROBOT_R)
    g = truth_grid(gentle, resolution=0.2)
    assert np.array_equal(g.traversable, ~g.occupied)
    assert gentle.terrain is not None and g.slope_deg.max() == pytest.approx(15.0, abs=1.0)


def test_scene_in_two_clients_is_independent(dense: WorldSpec) -> None:
    a, b = p.connect(p.DIRECT), p.connect(p.DIRECT)
    try:
        sa = build_scene(a, dense)
        sb = build_scene(b, WorldSpec.empty((10.0, 10.0)))
        assert p.getNumBodies(physicsClientId=a) == 1 + 4 + len(dense.obstacles)
        assert p.getNumBodies(physicsClientId=b) == 1 + 4
        assert sorted(sa.body_info) == sorted([sa.ground_id, *sa.wall_ids, *sa.obstacle_ids])
        assert sb.classify(sb.ground_id) == ("ground", "flat")
    finally:
        p.disconnect(physicsClientId=a)
        p.disconnect(physicsClientId=b)
