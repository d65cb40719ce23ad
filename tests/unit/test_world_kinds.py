"""World kinds: building, rubble, plan and dense scatter worlds, checked on their rasters.

Every kind must give one free region a robot can drive (the truth grid inflated by the robot
radius has one component, holding every start), the same world for the same seed, walls that
PyBullet and the embree caster both see and that cut the radio's line of sight, and doors and
corridors at least the configured width. A plan made from a run's own map reproduces its walls.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from scipy import ndimage

from usar_swarm.base.config import ConfigError, config_from_yaml_text
from usar_swarm.base.config.models import (
    BuildingConfig,
    ObstaclesConfig,
    PlanConfig,
    RubbleConfig,
    TeamConfig,
    WorldConfig,
)
from usar_swarm.base.config.profiles import load_config_with_profile
from world_server.comm_service import count_obstacles
from world_server.world import (
    WorldRequestError,
    WorldSpec,
    feature_masks,
    generate_world,
    spec_centres,
    start_poses,
    truth_grid,
)
from world_server.world.kinds import merge_boxes
from world_server.world.scene import build_scene

ROBOT_R = 0.5 * math.hypot(0.508, 0.430)  # Jackal footprint circle
RES = 0.05
DATA = Path(__file__).resolve().parent / "data"
REPO = Path(__file__).resolve().parents[2]
RUN_MAP = DATA / "building30_r1.yaml"  # maps/r1.yaml of a building_30x30 run


def _building(size=(24.0, 18.0), **kw) -> WorldConfig:
    return WorldConfig(
        kind="building", size_m=size, wall_height_m=2.5, building=BuildingConfig(**kw)
    )


def _free_labels(spec: WorldSpec) -> tuple[np.ndarray, int, object]:
    grid = truth_grid(spec, resolution=RES)
    clearance = ndimage.distance_transform_edt(~grid.occupied) * RES
    labels, n = ndimage.label(clearance > ROBOT_R, structure=np.ones((3, 3)))
    return labels, n, grid


def _assert_one_region_with_starts(spec: WorldSpec) -> None:
    labels, n, grid = _free_labels(spec)
    assert n == 1, f"{n} free regions for the robot"
    for start in ("bottom_left", "top_right", "middle"):
        for x, y, _ in start_poses(TeamConfig(count=3, start=start), spec, robot_radius_m=ROBOT_R):
            row, col = grid.cell_of(x, y)
            assert labels[row, col] == 1, (start, x, y)


# ----------------------------------------------------------------------------- building


@pytest.mark.parametrize(
    ("size", "seed"), [((24.0, 18.0), s) for s in range(8)] + [((30.0, 30.0), s) for s in range(3)]
)
def test_a_building_is_one_reachable_region_for_many_seeds(size, seed: int) -> None:
    spec = generate_world(_building(size), seed=seed, robot_radius_m=ROBOT_R)
    rep = spec.info["building"]
    assert rep["rooms"] >= 4 and rep["doors"] >= rep["rooms"] - 1
    assert rep["regions_unreached"] == 0
    _assert_one_region_with_starts(spec)


@pytest.mark.parametrize("seed", range(3))
def test_open_doors_and_corridors_are_at_least_their_configured_width(seed: int) -> None:
    cfg = _building((30.0, 24.0), door_width_m=1.2, corridor_width_m=2.0)
    spec = generate_world(cfg, seed=seed, robot_radius_m=ROBOT_R)
    labels, _, grid = _free_labels(spec)
    clearance = ndimage.distance_transform_edt(~grid.occupied) * RES
    rep = spec.info["building"]
    t = rep["interior_wall_thickness_m"]
    half_diag = RES * math.sqrt(0.5)

    # A door: its centre clears half its width, and the robot passes from side to side
    doors = [d for d in rep["door_list"] if d["state"] == "open"]
    assert doors
    for d in doors:
        row, col = grid.cell_of(d["x"], d["y"])
        assert clearance[row, col] >= 1.2 / 2 - half_diag - 1e-9, d
        ax = np.array([1.0, 0.0]) if d["vertical"] else np.array([0.0, 1.0])
        for side in (-1, 1):
            x, y = np.array([d["x"], d["y"]]) + side * (t / 2 + ROBOT_R + 0.1) * ax
            r2, c2 = grid.cell_of(x, y)
            assert labels[r2, c2] == 1, (d, side)

    # A closed door blocks its doorway
    closed = [d for d in rep["door_list"] if d["state"] == "closed"]
    assert closed
    for d in closed:
        row, col = grid.cell_of(d["x"], d["y"])
        assert grid.occupied[row, col]

    # A corridor: clear width along its middle line, away from its ends
    corridors = [r for r in rep["regions"] if r["kind"] == "corridor"]
    assert corridors
    for r in corridors:
        x0, y0, x1, y1 = r["rect"]
        along_x = (x1 - x0) > (y1 - y0)
        if along_x:
            xs, ys = np.linspace(x0 + 1.0, x1 - 1.0, 50), np.full(50, 0.5 * (y0 + y1))
        else:
            xs, ys = np.full(50, 0.5 * (x0 + x1)), np.linspace(y0 + 1.0, y1 - 1.0, 50)
        rows, cols = grid.cell_of(xs, ys)
        assert (clearance[rows, cols] >= 2.0 / 2 - half_diag - 1e-9).all(), r


# The navigator's inscribed radius on its 0.1 m grid: the Jackal's circle, the footprint
# padding (0.05 m) and the margin a lethal cell's extent adds (see DWAPlanner.lethal_margin)
NAV_R = ROBOT_R + 0.05 + math.sqrt(2.0) * 0.075


def _e2e_world() -> tuple[WorldConfig, int]:
    """The floor of the victims' e2e run: ``building_30x30.yaml``'s at 20 x 20 m (the victims,
    placed after the floor is made, left out)."""
    cfg = load_config_with_profile(
        REPO / "configs" / "building_30x30.yaml",
        profile="training",
        overrides={"world.size_m": [20, 20]},
    )
    return cfg.world, cfg.world_seed


@pytest.mark.parametrize(("size", "seed"), [(None, None), ((24.0, 18.0), 0)])
def test_every_open_doorway_leads_a_planned_robot_into_both_its_rooms(size, seed) -> None:
    """Loose bodies beside a doorway's approach leave the way along the wall into it wide
    enough for the navigation's padded footprint: a disc of its inscribed radius gets from the
    doorway to more than 1.5 m into each room it joins. (The victims' e2e world at seed 1 once
    had a debris heap 0.73 and 0.82 m from the wall on either side of a door's approach: the
    planners never got into the two rooms behind it.)"""
    if size is None:
        cfg, seed = _e2e_world()
    else:
        cfg = _building(size, door_closed_share=0.2, collapse_share=0.15, clutter=0.06)
    spec = generate_world(cfg, seed=seed, robot_radius_m=ROBOT_R)
    grid = truth_grid(spec, resolution=RES)
    clearance = ndimage.distance_transform_edt(~grid.occupied) * RES
    labels, _ = ndimage.label(clearance > NAV_R, structure=np.ones((3, 3)))
    rep = spec.info["building"]
    rows, cols = np.mgrid[0 : labels.shape[0], 0 : labels.shape[1]]
    xs, ys = grid.origin[0] + (cols + 0.5) * RES, grid.origin[1] + (rows + 0.5) * RES
    doors = [d for d in rep["door_list"] if d["state"] == "open"]
    assert len(doors) >= 5
    for d in doors:
        mine = labels == labels[grid.cell_of(d["x"], d["y"])]
        assert labels[grid.cell_of(d["x"], d["y"])] > 0, d
        far = np.hypot(xs - d["x"], ys - d["y"]) > 1.5
        for k in d["rooms"]:
            x0, y0, x1, y1 = rep["regions"][k]["rect"]
            inside = (xs > x0) & (xs < x1) & (ys > y0) & (ys < y1)
            assert (mine & far & inside).any(), (d, k)


def test_a_building_on_a_non_square_floor_has_corridors_and_halls() -> None:
    spec = generate_world(_building((60.0, 40.0)), seed=1, robot_radius_m=ROBOT_R)
    rep = spec.info["building"]
    assert rep["corridors"] >= 3 and rep["halls"] >= 1 and rep["rooms"] >= 30
    assert rep["collapses"] >= 1 and rep["doors_closed"] >= 1
    assert 0.15 <= rep["door_closed_share"] <= 0.3
    assert spec.info["floor_covered_share"] > 0.05
    _assert_one_region_with_starts(spec)


def test_settings_a_robot_cannot_pass_are_errors_naming_the_key() -> None:
    with pytest.raises(WorldRequestError, match=r"world\.building\.door_width_m: requested 0\.5"):
        generate_world(_building(door_width_m=0.5), seed=0, robot_radius_m=ROBOT_R)
    with pytest.raises(WorldRequestError, match=r"world\.building\.corridor_width_m"):
        generate_world(_building(corridor_width_m=0.6), seed=0, robot_radius_m=ROBOT_R)
    with pytest.raises(WorldRequestError, match=r"world\.rubble\.passage_width_m"):
        cfg = WorldConfig(kind="rubble", rubble=RubbleConfig(passage_width_m=0.5))
        generate_world(cfg, seed=0, robot_radius_m=ROBOT_R)


def test_unknown_building_keys_are_errors_with_a_suggestion() -> None:
    with pytest.raises(ConfigError, match="corridor_width_m"):
        config_from_yaml_text("world:\n  kind: building\n  building:\n    corridor_widht_m: 2\n")
    with pytest.raises(ConfigError, match="kind"):
        config_from_yaml_text("world:\n  kind: castle\n")


# ----------------------------------------------------------------------------- every kind


def _kinds() -> dict[str, WorldConfig]:
    return {
        "scatter": WorldConfig(size_m=(20.0, 20.0), obstacles=ObstaclesConfig(density=0.15)),
        "building": _building((20.0, 16.0), clutter=0.04),
        "rubble": WorldConfig(kind="rubble", size_m=(20.0, 20.0)),
        "plan": WorldConfig(kind="plan", plan=PlanConfig(image=RUN_MAP)),
    }


@pytest.mark.parametrize("kind", ["scatter", "building", "rubble", "plan"])
def test_the_same_seed_gives_the_same_world(kind: str, tmp_path: Path) -> None:
    cfg = _kinds()[kind]
    a = generate_world(cfg, seed=3, robot_radius_m=ROBOT_R).save(tmp_path / "a.json")
    b = generate_world(cfg, seed=3, robot_radius_m=ROBOT_R).save(tmp_path / "b.json")
    assert a.read_bytes() == b.read_bytes()
    again = WorldSpec.load(a)
    assert again == generate_world(cfg, seed=3, robot_radius_m=ROBOT_R)
    if kind != "plan":  # a plan is the image, whatever the seed
        c = generate_world(cfg, seed=4, robot_radius_m=ROBOT_R).save(tmp_path / "c.json")
        assert a.read_bytes() != c.read_bytes()


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("kind", ["scatter", "rubble"])
def test_dense_fields_are_one_reachable_region(kind: str, seed: int) -> None:
    spec = generate_world(_kinds()[kind], seed=seed, robot_radius_m=ROBOT_R)
    want = 0.15 if kind == "scatter" else 0.25
    assert spec.info["density_achieved"] >= want * 0.95
    assert spec.info["floor_covered_share"] >= want * 0.95
    _assert_one_region_with_starts(spec)


def test_rubble_keeps_the_passage_between_separate_heaps() -> None:
    from world_server.world.footprint import hull_of, obstacle_footprints, polygon_distance

    spec = generate_world(_kinds()["rubble"], seed=2, robot_radius_m=ROBOT_R)
    hulls = [hull_of(obstacle_footprints(o)) for o in spec.obstacles]
    kinds = {o.kind for o in spec.obstacles}
    assert {"slab", "beam", "block", "rubble"} <= kinds
    close = 0
    for i in range(len(hulls)):
        for j in range(i):
            d = polygon_distance(hulls[i], hulls[j])
            assert d == 0.0 or d >= 0.85 - 1e-6, (i, j, d)
            close += d == 0.0
    assert close > 20  # heaps, not a spaced field


def test_a_density_that_cannot_be_met_names_the_key_and_what_can() -> None:
    cfg = WorldConfig(size_m=(12.0, 12.0), obstacles=ObstaclesConfig(density=0.35))
    with pytest.raises(WorldRequestError) as err:
        generate_world(cfg, seed=1, robot_radius_m=ROBOT_R)
    assert err.value.key == "obstacles.density"
    assert err.value.requested == pytest.approx(0.35)
    assert 0.05 < err.value.achievable < 0.35
    assert str(err.value).startswith("world.obstacles.density: requested 0.35, achievable 0.")


# ----------------------------------------------------------------------------- plan


def test_a_plan_from_a_runs_map_reproduces_its_walls() -> None:
    from usar_swarm.base.images import read_pgm

    spec = generate_world(_kinds()["plan"], seed=0, robot_radius_m=ROBOT_R)
    image = read_pgm(RUN_MAP.with_suffix(".pgm"))[::-1]  # row 0 at the smallest y
    res = spec.info["plan"]["resolution_m"]
    grid = truth_grid(spec, resolution=res)
    assert grid.shape == image.shape
    walls, free = image == 0, image == 254
    # Every wall and unknown pixel is solid; free pixels stay free unless sealed off
    assert grid.occupied[walls].all() and grid.occupied[image == 205].all()
    freed = ~grid.occupied
    assert not (freed & ~free).any()
    sealed = free & grid.occupied
    assert sealed.sum() * res * res == pytest.approx(spec.info["plan"]["sealed_free_m2"])
    assert sealed.sum() < 0.1 * free.sum()  # specks behind furniture a robot cannot reach
    _assert_one_region_with_starts(spec)


def test_a_bare_png_plan_needs_its_resolution(tmp_path: Path) -> None:
    import cv2

    img = np.full((120, 160), 255, np.uint8)
    img[:, :3] = img[:, -3:] = img[:3] = img[-3:] = 0
    img[:, 80:83] = 0
    img[50:70, 80:83] = 255  # a doorway 1 m wide at 0.05 m per pixel
    png = tmp_path / "plan.png"
    cv2.imwrite(str(png), img)
    with pytest.raises(ValueError, match="world.plan.resolution_m"):
        generate_world(
            WorldConfig(kind="plan", plan=PlanConfig(image=png)), seed=0, robot_radius_m=ROBOT_R
        )
    cfg = WorldConfig(kind="plan", plan=PlanConfig(image=png, resolution_m=0.05))
    spec = generate_world(cfg, seed=0, robot_radius_m=ROBOT_R)
    assert spec.size == pytest.approx((8.0, 6.0))
    _assert_one_region_with_starts(spec)


def test_merged_boxes_cover_the_solid_cells_exactly() -> None:
    rng = np.random.default_rng(0)
    solid = rng.random((40, 50)) < 0.3
    solid[10:30, 5:25] = True
    cover = np.zeros_like(solid, dtype=int)
    boxes = merge_boxes(solid)
    for r0, r1, c0, c1 in boxes:
        cover[r0:r1, c0:c1] += 1
    assert (cover == solid).all()
    assert len(boxes) < solid.sum() / 2


def test_a_plan_config_resolves_its_image_beside_the_config(tmp_path: Path) -> None:
    for suffix in (".yaml", ".pgm"):
        shutil.copy(RUN_MAP.with_suffix(suffix), tmp_path / f"map{suffix}")
    path = tmp_path / "run.yaml"
    path.write_text("world:\n  kind: plan\n  plan:\n    image: map.yaml\n")
    from usar_swarm.base.config import load_config

    assert load_config(path).world.plan.image == (tmp_path / "map.yaml").resolve()
    path.write_text("world:\n  kind: plan\n  plan:\n    image: nothing.yaml\n")
    with pytest.raises(ConfigError, match="world.plan.image"):
        load_config(path)


# ----------------------------------------------------------------------------- scene


def test_walls_are_bodies_the_radio_and_the_lidar_see(tmp_path: Path) -> None:
    from world_server.sensors.casters import make_caster

    spec = generate_world(_building((20.0, 16.0)), seed=2, robot_radius_m=ROBOT_R)
    rep = spec.info["building"]
    room = next(r for r in rep["regions"] if r["kind"] == "room")
    x0, y0, x1, y1 = room["rect"]
    t = rep["interior_wall_thickness_m"]
    inside = ((x0 + x1) / 2, (y0 + y1) / 2)
    # A point just past the room's right or top face, through a solid stretch of wall
    cid = p.connect(p.DIRECT)
    try:
        scene = build_scene(cid, spec)
        assert len(scene.wall_ids) == len(spec.walls) > 4
        starts, ends = [], []
        for k in range(40):
            yk = y0 + (k + 0.5) * (y1 - y0) / 40
            starts.append((inside[0], yk, 0.5))
            ends.append((x1 + t + 0.3, yk, 0.5))
        counts = count_obstacles(
            cid, np.array(starts), np.array(ends), blocking=lambda b: scene.classify(b) is not None
        )
        assert (counts >= 1).mean() > 0.5  # walls (and closed doors) cut the line of sight
        caster = make_caster("embree", cid)
        dirs = np.tile([1.0, 0.0, 0.0], (len(starts), 1))
        dist = caster.cast(np.array(starts), dirs, 30.0)
        hits = np.isfinite(dist) & (np.array(starts)[:, 0] + dist <= x1 + t + 1e-3)
        assert (hits == (counts >= 1)).mean() > 0.9
    finally:
        p.disconnect(cid)


def test_feature_masks_tell_walls_doors_and_debris_apart() -> None:
    spec = generate_world(_building((24.0, 18.0)), seed=1, robot_radius_m=ROBOT_R)
    grid = truth_grid(spec, resolution=0.1)
    masks = feature_masks(spec, shape=grid.shape, origin=grid.origin, resolution=grid.resolution)
    assert set(masks) == {"wall", "door", "debris", "furniture", "victim"}
    assert not masks["victim"].any()  # none asked for
    union = masks["wall"] | masks["door"] | masks["debris"] | masks["furniture"]
    union |= masks["victim"]
    assert (union == grid.occupied).mean() > 0.999
    assert masks["door"].any() and masks["debris"].any() and masks["furniture"].any()
    for d in spec.info["building"]["door_list"]:
        if d["state"] == "closed":
            row, col = grid.cell_of(d["x"], d["y"])
            assert masks["door"][row, col]


def test_plan_worlds_move_their_start_centres_into_free_space() -> None:
    spec = generate_world(_kinds()["plan"], seed=0, robot_radius_m=ROBOT_R)
    grid = truth_grid(spec, resolution=0.05)
    for x, y in spec_centres(spec).values():
        row, col = grid.cell_of(x, y)
        assert not grid.occupied[row, col]
