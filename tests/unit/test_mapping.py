"""Occupancy / traversability mapping on analytic VLP-16 scans of known geometry."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from robot_agent.mapping import FREE, OCCUPIED, UNKNOWN, MappingConfig, OccupancyGrid
from robot_agent.mapping.export import load_map_server, save_map_server
from robot_agent.mapping.grid import GridGeometry
from robot_agent.mapping.ground import PointClass
from robot_agent.mapping.synthetic import (
    Box,
    GroundProfile,
    Scene,
    beam_directions,
    cast,
    room,
    scan,
)
from usar_swarm.base.geometry import rpy_matrix

SENSOR = (-1.0, 0.5, 0.3)
HALF = (4.95, 3.95)  # inner faces mid-cell, so a noise-free hit has one right cell


def centres(grid: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    xy = grid.cell_to_world(np.stack(np.indices(grid.shape), axis=-1))
    return xy[..., 0], xy[..., 1]


def room_grid(*, noise: float, scans: int = 1, **cfg: object) -> OccupancyGrid:
    scene = Scene(boxes=room((2 * HALF[0], 2 * HALF[1])))
    grid = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0), **cfg))
    rng = np.random.default_rng(7)
    for _ in range(scans):
        pts, no_ret = scan(scene, SENSOR, noise_std=noise, rng=rng)
        grid.integrate(pts, np.array(SENSOR), no_return=no_ret)
    return grid


def wall_distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance of a point inside the room to the nearest inner face."""
    return np.minimum(HALF[0] - np.abs(x), HALF[1] - np.abs(y))


@pytest.fixture(scope="module")
def clean_room() -> OccupancyGrid:
    return room_grid(noise=0.0)


@pytest.fixture(scope="module")
def noisy_room() -> OccupancyGrid:
    return room_grid(noise=0.03, scans=3)


# --------------------------------------------------------------------------- config


def test_config_rejects_unknown_key() -> None:
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        MappingConfig(resolutoin_m=0.1)


def test_config_rejects_crossed_thresholds() -> None:
    with pytest.raises(ValidationError, match=r"free_prob \(0.7\) must not exceed occupied_prob"):
        MappingConfig(free_prob=0.7, occupied_prob=0.6)


def test_integrate_rejects_mismatched_origins() -> None:
    grid = OccupancyGrid()
    with pytest.raises(ValueError, match=r"origin_map must be \(3,\) or \(4, 3\)"):
        grid.integrate(np.zeros((4, 3)), np.zeros((2, 3)))


# --------------------------------------------------------------------------- room


def test_wall_points_land_on_the_face_cells(clean_room: OccupancyGrid) -> None:
    state = clean_room.state()
    x, y = centres(clean_room)
    occupied = state == OCCUPIED
    # Every occupied cell is a cell that holds an inner face
    face_x = (np.abs(np.abs(x) - HALF[0]) < 0.05) & (np.abs(y) <= HALF[1] + 0.05)
    face_y = (np.abs(np.abs(y) - HALF[1]) < 0.05) & (np.abs(x) <= HALF[0] + 0.05)
    face = face_x | face_y
    assert occupied.any()
    assert not (occupied & ~face).any()
    # ... and nearly every face cell is occupied (corners may be missed at the ring gaps)
    assert occupied[face].mean() > 0.97


def test_noisy_walls_stay_within_noise_of_the_faces(noisy_room: OccupancyGrid) -> None:
    state = noisy_room.state()
    x, y = centres(noisy_room)
    inside = (np.abs(x) < HALF[0] + 0.2) & (np.abs(y) < HALF[1] + 0.2)
    occupied = (state == OCCUPIED) & inside
    assert np.all(wall_distance(x[occupied], y[occupied]) < 0.16)
    face = (np.abs(wall_distance(x, y)) < 0.05) & inside
    assert occupied[face].mean() > 0.95


def test_space_between_sensor_and_walls_is_free(
    clean_room: OccupancyGrid, noisy_room: OccupancyGrid
) -> None:
    for grid in (clean_room, noisy_room):
        x, y = centres(grid)
        interior = wall_distance(x, y) > 0.2
        assert np.all(grid.state()[interior] == FREE)


def test_behind_walls_and_outside_stays_unknown(
    clean_room: OccupancyGrid, noisy_room: OccupancyGrid
) -> None:
    for grid in (clean_room, noisy_room):
        x, y = centres(grid)
        behind = (np.abs(x) > HALF[0] + 0.3) | (np.abs(y) > HALF[1] + 0.3)
        assert np.all(grid.state()[behind] == UNKNOWN)
        assert np.all(grid.log_odds[behind] == 0.0)


def test_corridor_two_metres_wide() -> None:
    walls = (
        Box((-12.0, 0.95, 0.0), (12.0, 1.15, 1.5)),
        Box((-12.0, -1.15, 0.0), (12.0, -0.95, 1.5)),
    )
    grid = OccupancyGrid(MappingConfig(bounds=(-15.0, -5.0, 15.0, 5.0)))
    pts, no_ret = scan(Scene(boxes=walls), (0.0, 0.0, 0.3), noise_std=0.03)
    grid.integrate(pts, np.array([0.0, 0.0, 0.3]), no_return=no_ret)
    state = grid.state()
    x, y = centres(grid)
    near = np.abs(x) < 5.5
    assert np.all(state[near & (np.abs(y) < 0.75)] == FREE)
    wall_cells = near & (np.abs(np.abs(y) - 0.95) < 0.01)  # the cells that hold the faces
    assert (state[wall_cells] == OCCUPIED).mean() > 0.95
    assert np.all(state[np.abs(y) > 1.3] == UNKNOWN)


# --------------------------------------------------------------------------- counting


def test_a_cell_counts_once_per_scan_however_many_beams_cross_it() -> None:
    cfg = MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0))
    grid = OccupancyGrid(cfg)
    scene = Scene(boxes=room((2 * HALF[0], 2 * HALF[1])))
    origin = np.array([0.05, 0.05, 0.3])
    pts, no_ret = scan(scene, origin, noise_std=0.0)
    # The cell 1 m ahead: beams whose azimuth falls inside its angular span and which reach
    # past it certainly cross it
    rc = grid.world_to_cell((1.05, 0.05))
    lo = grid.cell_to_world(rc) - 0.05 - origin[:2]
    hi = lo + 0.1
    az = np.arctan2(pts[:, 1] - origin[1], pts[:, 0] - origin[0])
    span = (az > math.atan2(lo[1], hi[0])) & (az < math.atan2(hi[1], hi[0]))
    reach = np.hypot(*(pts[:, :2] - origin[:2]).T) > 1.2
    assert np.count_nonzero(span & reach & ~no_ret) > 100

    grid.integrate(pts, origin, no_return=no_ret)
    assert grid.log_odds[tuple(rc)] == np.float32(cfg.l_miss)
    # The sensor's own cell is crossed by every beam
    sensor_rc = tuple(grid.world_to_cell(origin[:2]))
    assert grid.log_odds[sensor_rc] == np.float32(cfg.l_miss)
    # A wall cell with many points gets one hit
    hits = grid.world_to_cell(pts[~no_ret & (pts[:, 2] < 0.5) & (pts[:, 0] > 4.9), :2])
    cells, counts = np.unique(hits, axis=0, return_counts=True)
    busy = tuple(cells[np.argmax(counts)])
    assert counts.max() >= 5
    assert grid.log_odds[busy] == np.float32(cfg.l_hit)
    # Later scans add one step each, up to the clamp
    grid.integrate(pts, origin, no_return=no_ret)
    assert grid.log_odds[tuple(rc)] == pytest.approx(2 * cfg.l_miss)
    for _ in range(10):
        grid.integrate(pts, origin, no_return=no_ret)
    assert grid.log_odds[tuple(rc)] == pytest.approx(cfg.l_min)
    assert grid.log_odds[busy] == pytest.approx(cfg.l_max)


def test_a_hit_beats_misses_in_the_same_scan() -> None:
    # A low crate: rings above it cross its cells towards the far wall
    cfg = MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0))
    crate = Box((2.05, -0.3, 0.0), (2.6, 0.3, 0.25))
    scene = Scene(boxes=(*room((2 * HALF[0], 2 * HALF[1])), crate))
    grid = OccupancyGrid(cfg)
    pts, no_ret = scan(scene, (0.0, 0.0, 0.3))
    grid.integrate(pts, np.zeros(3) + (0, 0, 0.3), no_return=no_ret)
    front = tuple(grid.world_to_cell((2.1, 0.0)))
    assert grid.log_odds[front] == np.float32(cfg.l_hit)


# --------------------------------------------------------------------------- height band


def test_obstacles_come_from_the_height_band_only() -> None:
    lip = Box((2.0, -2.0, 0.0), (2.6, -1.0, 0.05))  # under max_step: climbable
    crate = Box((2.0, 1.0, 0.0), (2.6, 2.0, 0.4))
    shelf = Box((-3.0, -1.0, 0.7), (-2.0, 1.0, 1.2))  # above robot height + margin
    scene = Scene(boxes=(lip, crate, shelf))
    grid = OccupancyGrid(MappingConfig(bounds=(-8.0, -8.0, 8.0, 8.0)))
    rng = np.random.default_rng(3)
    for x in (0.0, 0.3):
        pts, no_ret = scan(scene, (x, 0.0, 0.3), noise_std=0.03, rng=rng)
        grid.integrate(pts, np.array([x, 0.0, 0.3]), no_return=no_ret)
    state = grid.state()
    x, y = centres(grid)

    def cells(box: Box, shrink: float = 0.1) -> np.ndarray:
        return (
            (x > box.lo[0] + shrink) & (x < box.hi[0] - shrink)
            & (y > box.lo[1] + shrink) & (y < box.hi[1] - shrink)
        )  # fmt: skip

    crate_front = (np.abs(x - 2.05) < 0.05) & (np.abs(y - 1.5) < 0.4)
    assert (state[crate_front] == OCCUPIED).mean() > 0.9
    assert not (state[cells(lip, 0.0)] == OCCUPIED).any()
    assert not (state[cells(shelf, 0.0)] == OCCUPIED).any()
    # The floor under the shelf is seen and free
    assert (state[cells(shelf)] == FREE).mean() > 0.9
    assert (grid.traversability()[cells(lip)] == 1).mean() > 0.9


def test_no_return_beams_clear_a_limited_stretch_of_the_band() -> None:
    # Only the upward rings, into an empty world: nothing but no-returns
    dirs = beam_directions()
    up = dirs[:, 2] > 0
    origin = np.array([0.0, 0.0, 0.3])
    pts = origin + 100.0 * dirs[up]
    no_ret = np.ones(len(pts), dtype=bool)
    grid = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0), no_return_range_m=4.0))
    grid.integrate(pts, origin, no_return=no_ret)
    x, y = centres(grid)
    d = np.hypot(x, y)
    state = grid.state()
    assert np.all(state[d < 3.8] == FREE)
    assert np.all(state[d > 4.2] == UNKNOWN)
    # Disabled, and downward no-returns (dropouts), clear nothing
    grid = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0), no_return_range_m=0.0))
    grid.integrate(pts, origin, no_return=no_ret)
    down = origin + 100.0 * dirs[dirs[:, 2] < 0]
    grid.integrate(down, origin, no_return=np.ones(len(down), dtype=bool))
    assert np.all(grid.state() == UNKNOWN)


# --------------------------------------------------------------------------- traversability


def ramp_grid(angle_deg: float) -> OccupancyGrid:
    scene = Scene(ground=GroundProfile.ramp(1.5, 1.5, angle_deg))
    grid = OccupancyGrid(MappingConfig(bounds=(-6.0, -6.0, 6.0, 6.0)))
    rng = np.random.default_rng(11)
    # The robot drives towards the ramp, a scan every 0.5 m
    for x in (-2.0, -1.5, -1.0, -0.5, 0.0):
        pts, no_ret = scan(scene, (x, 0.0, 0.3), noise_std=0.03, rng=rng)
        grid.integrate(pts, np.array([x, 0.0, 0.3]), no_return=no_ret)
    return grid


@pytest.mark.parametrize(("angle", "passable"), [(10.0, True), (30.0, False)])
def test_ramp_traversability(angle: float, passable: bool) -> None:
    grid = ramp_grid(angle)
    x, y = centres(grid)
    on_ramp = (x > 1.8) & (x < 2.7) & (np.abs(y) < 1.0)
    floor = (x > -1.0) & (x < 1.1) & (np.abs(y) < 1.0)
    trav = grid.traversability()
    assert np.nanmedian(grid.slope_deg()[on_ramp]) == pytest.approx(angle, abs=2.0)
    # The ramp is ground, not an obstacle, and judged by its slope
    assert (grid.state()[on_ramp] == OCCUPIED).mean() < 0.02
    assert (trav[on_ramp] != UNKNOWN).mean() > 0.95
    expected = 1 if passable else 0
    assert (trav[on_ramp] == expected).mean() > 0.9
    assert grid.traversable()[floor].mean() > 0.95


def test_step_is_not_traversable() -> None:
    # A 0.15 m platform edge: a step above max_step, on flat ground
    scene = Scene(ground=GroundProfile(xs=(2.0, 2.001), zs=(0.0, 0.15)))
    grid = OccupancyGrid(MappingConfig(bounds=(-6.0, -6.0, 6.0, 6.0)))
    for x in (0.0, 0.5, 1.0):
        pts, no_ret = scan(scene, (x, 0.0, 0.3), noise_std=0.03)
        grid.integrate(pts, np.array([x, 0.0, 0.3]), no_return=no_ret)
    x, y = centres(grid)
    edge = (np.abs(x - 2.0) < 0.1) & (np.abs(y) < 0.8)
    assert (grid.traversability()[edge] == 0).all()


JACKAL_LIDAR_Z = 0.15  # the Jackal's VLP-16 above the ground


def drive_flat_floor(
    *, scans: int, drift: bool, boxes: tuple[Box, ...] = (), **cfg: object
) -> OccupancyGrid:
    """A Jackal-height lidar driving 8 m over a flat floor with 3 cm noise, turning as it goes.

    With ``drift`` the pose estimate creeps up 0.15 m and pitches 1.2 degrees over the run, as
    the agent's lidar odometry drifts in clutter (x, y stay right).
    """
    scene = Scene(boxes=boxes)
    grid = OccupancyGrid(
        MappingConfig(bounds=(-8.0, -8.0, 8.0, 8.0), sensor_height_m=0.15, **cfg)  # type: ignore[arg-type]
    )
    rng = np.random.default_rng(3)
    for k in range(scans):
        true_o = np.array([-4.0 + 8.0 * k / scans, 0.0, JACKAL_LIDAR_Z])
        pts, no_ret = scan(scene, tuple(true_o), yaw=0.3 * k, noise_std=0.03, rng=rng)
        a = k / (scans - 1) if drift else 0.0
        rot = rpy_matrix(0.0, math.radians(-1.2 * a), 0.0)
        est_o = true_o + np.array([0.0, 0.0, 0.15 * a])
        grid.integrate((pts - true_o) @ rot.T + est_o, est_o, no_return=no_ret)
    return grid


@pytest.mark.parametrize("drift", [False, True])
def test_noisy_flat_floor_is_traversable_everywhere(drift: bool) -> None:
    # 100 scans, 3 cm range noise: no single noisy cell, and no drift between scans, may flag a
    # step or a slope anywhere on the floor. The far ground is used too (the -1 degree ring at
    # 8.6 m, where the drifting tilt is 18 cm): heights fused across scans would show phantom
    # steps here
    grid = drive_flat_floor(scans=100, drift=drift, elevation_max_range_m=10.0)
    free = grid.state() == FREE
    assert free.sum() > 20000
    assert (grid.traversability()[free] == 1).all()
    known = np.isfinite(grid.slope_deg())
    assert known.sum() > 2000 and np.nanmax(grid.slope_deg()) < 10.0


def test_a_stray_low_vote_does_not_freeze_a_cell() -> None:
    # One scan reads one floor cell 0.12 m low (more than a step); the later, right ones
    # must win it back instead of being dropped as "too high"
    grid = OccupancyGrid(MappingConfig(bounds=(-6.0, -6.0, 6.0, 6.0)))
    origin = np.array([0.0, 0.0, 0.3])
    rng = np.random.default_rng(5)
    cell = grid.world_to_cell((1.25, 0.05))
    for k in range(12):
        pts, no_ret = scan(Scene(), tuple(origin), noise_std=0.01, rng=rng)
        if k == 1:
            inside = np.all(grid.world_to_cell(pts[:, :2]) == cell, axis=1)
            pts[inside, 2] -= 0.12
        grid.integrate(pts, origin, no_return=no_ret)
    assert abs(grid.elevation[tuple(cell)]) < 0.02
    assert grid.traversability()[tuple(cell)] == 1
    assert (grid.step_m()[np.isfinite(grid.step_m())] < 0.03).all()


def test_ground_beside_an_obstacle_does_not_thicken_it() -> None:
    # Crates seen by a Jackal-height lidar: the lowest ring meets their faces about 0.1 m above
    # the floor and passes the ground chain; as a face's foot it must stay out of the heights
    crates = tuple(
        Box((x, y, 0.0), (x + 0.6, y + 0.6, 0.6)) for x, y in ((-2.0, 1.5), (1.0, -2.3), (3.0, 1.0))
    )
    grid = drive_flat_floor(scans=40, drift=False, boxes=crates)
    state = grid.state()
    occupied = state == OCCUPIED
    assert occupied.sum() > 30
    x, y = centres(grid)
    beside = np.zeros_like(occupied)
    for b in crates:
        beside |= (
            (x > b.lo[0] - 0.3) & (x < b.hi[0] + 0.3) & (y > b.lo[1] - 0.3) & (y < b.hi[1] + 0.3)
        )
    assert (grid.traversability()[(state == FREE) & beside] == 1).all()
    pts, _ = scan(Scene(boxes=crates), (0.0, 0.0, JACKAL_LIDAR_Z), noise_std=0.0)
    stats = grid.integrate(pts, np.array([0.0, 0.0, JACKAL_LIDAR_Z]))
    assert stats.classes[PointClass.FOOT.name.lower()] > 0


def test_step_blocks_a_jackal_height_lidar() -> None:
    # A 0.15 m platform seen from 0.15 m: no row can be crossed at its edge
    scene = Scene(ground=GroundProfile(xs=(2.0, 2.001), zs=(0.0, 0.15)))
    grid = OccupancyGrid(MappingConfig(bounds=(-6.0, -6.0, 6.0, 6.0), sensor_height_m=0.15))
    rng = np.random.default_rng(2)
    for x in (0.0, 0.3, 0.6, 0.9, 1.2):
        o = (x, 0.0, JACKAL_LIDAR_Z)
        pts, no_ret = scan(scene, o, noise_std=0.03, rng=rng)
        grid.integrate(pts, np.array(o), no_return=no_ret)
    x, y = centres(grid)
    blocked = grid.traversability() == 0
    rows = np.abs(y[:, 0]) < 0.8
    near_edge = np.abs(x[0] - 2.0) < 0.15
    assert blocked[np.ix_(rows, near_edge)].any(axis=1).all()
    assert grid.traversable()[np.ix_(rows, (x[0] > 0.8) & (x[0] < 1.7))].all()


# --------------------------------------------------------------------------- geometry


def test_growing_grid_matches_the_fixed_grid_cell_for_cell() -> None:
    scene = Scene(boxes=room((2 * HALF[0], 2 * HALF[1])))
    pts, no_ret = scan(scene, SENSOR, noise_std=0.03)
    fixed = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0)))
    growing = OccupancyGrid(MappingConfig(initial_size_m=4.0, chunk_m=2.0))
    fixed.integrate(pts, np.array(SENSOR), no_return=no_ret)
    stats = growing.integrate(pts, np.array(SENSOR), no_return=no_ret)
    assert stats.grew
    assert growing.shape[0] % 20 == 0 and growing.shape[1] % 20 == 0
    x0, y0, x1, y1 = growing.bounds
    assert x0 <= -HALF[0] and x1 >= HALF[0] and y0 <= -HALF[1] and y1 >= HALF[1]
    r, c = fixed.geometry.offset_of(growing.geometry)
    rows, cols = growing.shape
    np.testing.assert_array_equal(fixed.log_odds[r : r + rows, c : c + cols], growing.log_odds)
    # World <-> cell agree after growing
    p = np.array([3.21, -2.04])
    assert np.allclose(growing.cell_to_world(growing.world_to_cell(p)), [3.25, -2.05])


def test_per_point_origins_of_a_deskewed_sweep() -> None:
    # The sensor moves 0.2 m along x during the sweep: 8 slices, each from its own origin
    scene = Scene(boxes=room((2 * HALF[0], 2 * HALF[1])))
    dirs = beam_directions().reshape(16, 1800, 3)
    pts, origins, no_ret = [], [], []
    for k in range(8):
        o = np.array([SENSOR[0] + 0.025 * k, SENSOR[1], SENSOR[2]])
        d = dirs[:, k * 225 : (k + 1) * 225].reshape(-1, 3)
        r = cast(scene, o, d)
        no_ret.append(~np.isfinite(r))
        pts.append(o + np.where(np.isfinite(r), r, 100.0)[:, None] * d)
        origins.append(np.broadcast_to(o, (len(d), 3)))
    grid = OccupancyGrid(MappingConfig(bounds=(-10.0, -10.0, 10.0, 10.0)))
    grid.integrate(np.concatenate(pts), np.concatenate(origins), no_return=np.concatenate(no_ret))
    x, y = centres(grid)
    occupied = grid.state() == OCCUPIED
    assert np.all(np.abs(wall_distance(x[occupied], y[occupied])) < 0.05)
    assert np.all(grid.state()[wall_distance(x, y) > 0.2] == FREE)


def test_add_log_odds_from_another_robot() -> None:
    a = room_grid(noise=0.03)
    scene = Scene(boxes=room((2 * HALF[0], 2 * HALF[1])))
    b = OccupancyGrid(MappingConfig(initial_size_m=12.0))
    pts, no_ret = scan(scene, (2.0, -1.0, 0.3), noise_std=0.03)
    b.integrate(pts, np.array([2.0, -1.0, 0.3]), no_return=no_ret)
    before = a.log_odds.copy()
    a.add_log_odds(b.log_odds, b.geometry)
    r, c = a.geometry.offset_of(b.geometry)
    rows, cols = b.shape
    expected = np.clip(before[r : r + rows, c : c + cols] + b.log_odds, -2.0, 3.5)
    np.testing.assert_allclose(a.log_odds[r : r + rows, c : c + cols], expected)
    shifted = GridGeometry(origin=(0.05, 0.0), resolution=0.1, shape=b.shape)
    with pytest.raises(ValueError, match="not a whole number of cells apart"):
        a.add_log_odds(b.log_odds, shifted)


# --------------------------------------------------------------------------- export


def test_occupancy_values_follow_nav_msgs(noisy_room: OccupancyGrid) -> None:
    msg = noisy_room.to_occupancy_values()
    rows, cols = noisy_room.shape
    assert (msg.width, msg.height) == (cols, rows)
    assert msg.origin == (*noisy_room.origin, 0.0)
    assert msg.data.dtype == np.int8 and msg.data.shape == (rows * cols,)
    state = noisy_room.state().reshape(-1)
    assert np.all((msg.data == -1) == (state == UNKNOWN))
    p = 1.0 / (1.0 + np.exp(-noisy_room.log_odds.reshape(-1).astype(np.float64)))
    known = state != UNKNOWN
    assert np.all(np.abs(msg.data[known] - 100 * p[known]) <= 0.5 + 1e-6)
    # Row-major from the origin cell, row = y: a wall cell at the top lies in a high row
    r, c = noisy_room.world_to_cell((0.0, HALF[1] + 0.01))
    assert msg.data[r * cols + c] > 50


def test_map_server_files_round_trip(noisy_room: OccupancyGrid, tmp_path) -> None:
    pgm, yml = save_map_server(noisy_room, tmp_path / "maps" / "room")
    meta = yaml.safe_load(yml.read_text())
    assert meta == {
        "image": "room.pgm",
        "resolution": pytest.approx(0.1),
        "origin": [-10.0, -10.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }
    # An independent reader sees the map_server pixel values, top row = largest y
    image = cv2.imread(str(pgm), cv2.IMREAD_UNCHANGED)
    state = noisy_room.state()
    assert image.shape == state.shape
    assert set(np.unique(image)) <= {0, 205, 254}
    np.testing.assert_array_equal(image[0], np.select(
        [state[-1] == FREE, state[-1] == OCCUPIED], [254, 0], 205
    ))  # fmt: skip
    loaded = load_map_server(yml)
    assert loaded.resolution == pytest.approx(noisy_room.resolution)
    assert loaded.origin == (-10.0, -10.0, 0.0)
    np.testing.assert_array_equal(loaded.state(), state)
    assert set(np.unique(loaded.data)) <= {-1, 0, 100}
