"""Incremental derived layers: recomputing only the tiles a write touched must give exactly what a
full recompute gives, scan after scan, across a grid growth and a merge of another grid."""

from __future__ import annotations

import copy
import math

import cv2
import numpy as np
import pytest

import robot_agent.mapping.occupancy as occupancy
from robot_agent.mapping.grid import GridGeometry
from robot_agent.mapping.occupancy import OccupancyGrid, influence_radius
from robot_agent.mapping.synthetic import Box, GroundProfile, Scene, room, scan
from robot_agent.mapping.traversability import (
    centre_heights,
    edge_gradient,
    step_onto,
    traversability,
)
from tests.unit.test_traversability import _numpy_edge_mask
from usar_swarm.base.config.mapping import MappingConfig

SENSOR_Z = 0.3
LAYERS = ("ground", "edges", "raw_step", "gx", "gy", "slope", "height", "step", "traversability")

# A 16 x 8 m room: a 15-degree ramp up to a plateau, crates, one low step on the floor
SCENE = Scene(
    boxes=room((16.0, 8.0))
    + (
        Box((-5.0, 1.5, 0.0), (-4.2, 2.3, 0.8)),
        Box((-2.0, -3.0, 0.0), (-1.2, -2.2, 0.5)),
        Box((-6.5, -2.0, 0.0), (-5.5, -1.0, 0.06)),
    ),
    ground=GroundProfile.ramp(0.0, 3.0, 15.0),
)


def _derived(grid: OccupancyGrid) -> dict[str, np.ndarray]:
    grid.traversability()  # brings every layer up to date
    return {"state": grid.state(), **{k: grid._derived[k].copy() for k in LAYERS}}


def _full(grid: OccupancyGrid) -> dict[str, np.ndarray]:
    """The same map with every derived layer recomputed from scratch."""
    fresh = copy.deepcopy(grid)
    fresh.invalidate()
    return _derived(fresh)


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str) -> None:
    for key in a:
        assert a[key].dtype == b[key].dtype, f"{what}: {key} dtype"
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), (
            f"{what}: {key} differs in {int((a[key] != b[key]).sum())} cells"
        )


@pytest.mark.parametrize("tile", [1, 64])
def test_incremental_layers_equal_a_full_recompute(
    tile: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # tile 1 gives the smallest tile the radius allows (2R + 1 cells): many tiles per grid
    monkeypatch.setattr(occupancy, "DERIVED_TILE_CELLS", tile)
    cfg = MappingConfig(initial_size_m=10.0, initial_center=(-5.0, 0.0), chunk_m=4.0)
    grid = OccupancyGrid(cfg)
    rng = np.random.default_rng(3)
    grew = partial = 0
    for k, x in enumerate(np.linspace(-6.0, 4.5, 10)):
        y = 0.6 * np.sin(k)
        origin = np.array([x, y, SENSOR_Z + GroundProfile.ramp(0.0, 3.0, 15.0).height(x)])
        pts, no_ret = scan(
            SCENE, tuple(origin), yaw=0.3 * k, columns=900, noise_std=0.02, max_range=6.0, rng=rng
        )
        stats = grid.integrate(pts, origin, no_return=no_ret)
        grew += stats.grew
        partial += not grid._dirty.all()
        _assert_same(_derived(grid), _full(grid), f"scan {k}")
    assert grew >= 1 and grid.shape[1] > 100, "the path should have grown the grid"
    if tile == 1:
        assert partial >= 5, "most scans should recompute part of the grid only"
    layers = _derived(grid)
    assert (layers["slope"] > 10).sum() > 100, "the ramp should have slopes"
    assert (layers["traversability"] == 1).sum() > 1000

    # Evidence from another robot's grid (same lattice), then one more scan
    other = OccupancyGrid(MappingConfig(bounds=(-8.0, -4.0, -2.0, 4.0)))
    pts, no_ret = scan(SCENE, (-3.0, 2.5, SENSOR_Z), columns=900, max_range=6.0)
    other.integrate(pts, np.array([-3.0, 2.5, SENSOR_Z]), no_return=no_ret)
    grid.add_log_odds(other.log_odds, other.geometry)
    _assert_same(_derived(grid), _full(grid), "after add_log_odds")
    pts, no_ret = scan(SCENE, (-1.0, -1.0, SENSOR_Z), columns=900, max_range=6.0)
    grid.integrate(pts, np.array([-1.0, -1.0, SENSOR_Z]), no_return=no_ret)
    _assert_same(_derived(grid), _full(grid), "scan after add_log_odds")

    # Single new obstacle cells on sloped ground: the change reaches as far as the chain does
    # (margin, long edges, widened slope fits), the hardest case for the dirty tiles
    slope = _derived(grid)["slope"]
    candidates = np.argwhere(np.isfinite(slope) & (grid.state() == 0))
    shape = grid.shape
    for r, c in candidates[rng.choice(len(candidates), 6, replace=False)]:
        # A one-cell grid (the whole grid's bounds would make a growing grid grow)
        x0, y0 = grid.origin
        cell = GridGeometry(
            (x0 + c * cfg.resolution_m, y0 + r * cfg.resolution_m), cfg.resolution_m, (1, 1)
        )
        grid.add_log_odds(np.full((1, 1), 2 * cfg.l_max, np.float32), cell)
        assert grid.shape == shape and grid.state()[r, c] == 1
        assert not grid._dirty.all()
        _assert_same(_derived(grid), _full(grid), f"obstacle at {(r, c)}")


def test_far_changes_update_only_their_own_cells(monkeypatch: pytest.MonkeyPatch) -> None:
    """Free space and walls revealed far beyond the ground the scan measured (elevation stops at
    4 m, free space at 15 m) change no tile, only the cells' own layers."""
    monkeypatch.setattr(occupancy, "DERIVED_TILE_CELLS", 1)
    hall = Scene(
        boxes=room((32.0, 6.0)) + (Box((4.0, -3.0, 0.0), (4.5, -1.0, 1.0)),),
        ground=GroundProfile.ramp(-12.0, 2.0, 12.0),
    )
    grid = OccupancyGrid(MappingConfig(bounds=(-16.5, -3.5, 16.5, 3.5)))
    local = 0
    for k, x in enumerate(np.linspace(-14.0, -9.0, 6)):
        origin = np.array([x, 0.5 * np.cos(k), SENSOR_Z + hall.ground.height(x)])
        pts, no_ret = scan(hall, tuple(origin), yaw=0.2 * k, columns=900, max_range=20.0)
        grid.integrate(pts, origin, no_return=no_ret)
        local += bool(grid._pending) and not grid._dirty[:, -4:].any()
        _assert_same(_derived(grid), _full(grid), f"scan {k}")
    assert local >= 3, "far cells should have been updated one by one"
    assert (_derived(grid)["traversability"][:, 200:] == 0).sum() > 20, "far walls are mapped"


def test_tiles_match_one_window_over_the_whole_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tiling changes nothing but the rounding of the slope fit's window sums: the tiles' margin
    (the influence radius) is wide enough for every layer."""
    monkeypatch.setattr(occupancy, "DERIVED_TILE_CELLS", 1)
    grid = OccupancyGrid(MappingConfig(bounds=(-8.5, -4.5, 8.5, 4.5)))
    for x in (-5.0, -2.0, 1.0):
        origin = np.array([x, 0.0, SENSOR_Z + GroundProfile.ramp(0.0, 3.0, 15.0).height(x)])
        pts, no_ret = scan(SCENE, tuple(origin), columns=900, max_range=8.0)
        grid.integrate(pts, origin, no_return=no_ret)
    tiled = _derived(grid)
    rows, cols = grid.shape
    whole = grid._derive((0, rows, 0, cols), (0, rows, 0, cols), grid.state())
    assert grid._dirty.size > 4
    for key in ("ground", "edges", "raw_step", "traversability"):
        assert np.array_equal(tiled[key], whole[key], equal_nan=key != "edges"), key
    for key in ("gx", "gy", "slope", "height", "step"):
        assert np.array_equal(np.isnan(tiled[key]), np.isnan(whole[key])), key
        np.testing.assert_allclose(tiled[key], whole[key], rtol=0, atol=1e-5, err_msg=key)


def test_held_layers_do_not_change_under_the_caller() -> None:
    grid = OccupancyGrid(MappingConfig(bounds=(-8.5, -4.5, 8.5, 4.5)))
    pts, no_ret = scan(SCENE, (-5.0, 0.0, SENSOR_Z), columns=900, max_range=8.0)
    grid.integrate(pts, np.array([-5.0, 0.0, SENSOR_Z]), no_return=no_ret)
    held = grid.traversability()
    before = held.copy()
    pts, no_ret = scan(SCENE, (-1.0, 0.0, SENSOR_Z), columns=900, max_range=8.0)
    grid.integrate(pts, np.array([-1.0, 0.0, SENSOR_Z]), no_return=no_ret)
    assert not np.array_equal(grid.traversability(), before)
    assert np.array_equal(held, before)


def test_a_read_as_last_updated_makes_no_update() -> None:
    """``current=False`` gives the layer of the last update and counts none; a grid never
    updated (or reset by a growth) is updated all the same."""
    grid = OccupancyGrid(MappingConfig(bounds=(-8.5, -4.5, 8.5, 4.5)))
    for x in (-5.0, -1.0):
        pts, no_ret = scan(SCENE, (x, 0.0, SENSOR_Z), columns=900, max_range=8.0)
        grid.integrate(pts, np.array([x, 0.0, SENSOR_Z]), no_return=no_ret)
        if x == -5.0:
            first = grid.traversability(current=False).copy()  # no update yet: one now
            assert grid.layer_updates == 1
    assert np.array_equal(grid.traversability(current=False), first)
    assert grid.layer_updates == 1
    assert not np.array_equal(grid.traversability(), first)
    assert grid.layer_updates == 2

    # A scan beyond a growing grid: the old layers no longer fit and are not handed out
    grid = OccupancyGrid(MappingConfig(initial_size_m=10.0, initial_center=(-5.0, 0.0)))
    for x, reach in ((-5.0, 4.0), (2.0, 6.0)):
        pts, no_ret = scan(SCENE, (x, 0.0, SENSOR_Z), columns=900, max_range=reach)
        grid.integrate(pts, np.array([x, 0.0, SENSOR_Z]), no_return=no_ret)
        if x == -5.0:
            shape = grid.traversability().shape
    assert grid.shape != shape
    assert grid.traversability(current=False).shape == grid.shape
    assert grid.layer_updates == 2


def test_influence_radius_follows_the_config() -> None:
    base = influence_radius(MappingConfig())
    assert influence_radius(MappingConfig(slope_k=6)) == base + 2
    assert influence_radius(MappingConfig(slope_obstacle_margin_m=0.5)) == base + 3
    assert influence_radius(MappingConfig(slope_window_m=0.4)) > base


def _window_chain(grid: OccupancyGrid, r0: int, r1: int, c0: int, c1: int) -> dict[str, np.ndarray]:
    """Every derived layer on the whole window rows r0:r1, cols c0:c1, each step of the chain
    over all of it: the straightforward form the grid's tiles must reproduce on their cells."""
    cfg = grid.config
    win, e_win = (slice(r0, r1), slice(c0, c1)), (slice(None), slice(r0, r1), slice(c0, c1))
    edge_n, edge_dz = grid._edge_n[e_win], grid._edge_dz[e_win]
    edge_sx, edge_sy = grid._edge_sx[e_win], grid._edge_sy[e_win]
    occupied = grid.log_odds[win] > cfg.occupied_log_odds
    out = {"ground": np.where(occupied, np.float32(np.nan), grid.elevation[win])}
    out["edges"] = _numpy_edge_mask(edge_n, occupied, 1, 1)
    step_edges = out["edges"] & (edge_n >= cfg.step_min_votes)
    flat = np.zeros(occupied.shape, dtype=np.float32)
    res = cfg.resolution_m
    out["raw_step"] = step_onto(step_edges, edge_dz, edge_sx, edge_sy, flat, flat, resolution=res)
    margin = int(round(cfg.slope_obstacle_margin_m / res))
    near = cv2.dilate(occupied.view(np.uint8), np.ones((2 * margin + 1,) * 2, np.uint8))
    near = near.view(bool) | (out["raw_step"] > cfg.max_step_m)
    use = _numpy_edge_mask(grid._long_n[e_win], near, 1, cfg.slope_k)
    long_dz = grid._long_dz[e_win]
    use &= np.abs(long_dz) <= math.tan(math.radians(cfg.ground_max_slope_deg)) * cfg.slope_k * res
    out["gx"], out["gy"] = edge_gradient(
        use, long_dz, grid._long_sx[e_win], grid._long_sy[e_win], resolution=res,
        half_window=max(1, int(round(cfg.slope_window_m / res))),
        min_edges=cfg.slope_min_edges, min_spread=cfg.slope_min_spread_cells,
    )  # fmt: skip
    out["slope"] = np.degrees(np.arctan(np.hypot(out["gx"], out["gy"]))).astype(np.float32)
    out["height"] = centre_heights(
        out["ground"], grid.elevation_offset_x[win], grid.elevation_offset_y[win], out["gx"],
        out["gy"],
    )  # fmt: skip
    out["step"] = step_onto(
        step_edges, edge_dz, edge_sx, edge_sy, out["gx"], out["gy"], resolution=res
    )
    out["traversability"] = traversability(
        grid.state()[win], out["slope"], out["step"], max_slope_deg=cfg.max_slope_deg,
        max_step_m=cfg.max_step_m,
    )  # fmt: skip
    return out


def test_tiles_are_the_whole_window_chain_on_their_cells(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tile's layers (the slope fits and steps computed for its own cells only) are, to the
    bit, those of the chain run over its whole window, scan after scan on a ramp with crates
    (small tiles: many tile borders, where the steps read their neighbours' slope fits)."""
    monkeypatch.setattr(occupancy, "DERIVED_TILE_CELLS", 1)
    grid = OccupancyGrid(MappingConfig(bounds=(-8.5, -4.5, 8.5, 4.5)))
    assert grid._dirty.size >= 2, "the grid should have more than one tile"
    s, reach = grid._tile, grid._radius
    rows, cols = grid.shape
    rng = np.random.default_rng(8)
    for k, x in enumerate(np.repeat((-6.0, -3.0, 0.0, 3.0), 3)):
        origin = np.array([x, 0.5 * np.sin(k), SENSOR_Z + SCENE.ground.height(x)])
        pts, no_ret = scan(
            SCENE, tuple(origin), yaw=0.4 * k, columns=900, noise_std=0.02, max_range=8.0, rng=rng
        )
        grid.integrate(pts, origin, no_return=no_ret)
        layers = _derived(grid)
        for ti, tj in np.ndindex(*grid._dirty.shape):
            r0, r1, c0, c1 = ti * s, min(ti * s + s, rows), tj * s, min(tj * s + s, cols)
            w0, w1 = max(r0 - reach, 0), min(r1 + reach, rows)
            v0, v1 = max(c0 - reach, 0), min(c1 + reach, cols)
            want = _window_chain(grid, w0, w1, v0, v1)
            inner = (slice(r0 - w0, r1 - w0), slice(c0 - v0, c1 - v0))
            for key in LAYERS:
                got = layers[key][..., r0:r1, c0:c1]
                ref = want[key][..., inner[0], inner[1]]
                assert np.array_equal(got, ref, equal_nan=key != "edges"), (k, ti, tj, key)
    assert (layers["slope"] > 10).sum() > 100, "the ramp should have slopes"
    assert np.isfinite(layers["step"]).sum() > 1000, "edges seen often enough should have steps"
