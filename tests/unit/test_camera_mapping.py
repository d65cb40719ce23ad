"""Depth images into the occupancy grid: free space only inside the frustum, within range."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from robot_agent.mapping import FREE, OCCUPIED, MappingConfig, OccupancyGrid
from robot_agent.mapping.camera import camera_points, depth_points, voxel_thin
from robot_agent.mapping.occupancy import ScanStats
from usar_swarm.base.config.models import DepthCameraConfig
from usar_swarm.base.geometry import pose_matrix
from world_server.sensors.casters import make_caster
from world_server.sensors.depth_camera import DepthCamera, fire_depth_cameras


def add_box(cid: int, half: tuple[float, float, float], pos: tuple[float, float, float]) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    return p.createMultiBody(0, shape, basePosition=pos, physicsClientId=cid)


def map_image(
    grid: OccupancyGrid, depth: np.ndarray, camera: DepthCamera, cam_pose: np.ndarray
) -> ScanStats:
    """One depth image into ``grid`` as the agent's perception maps it, the camera 0.3 m up."""
    pts, no_return, limits = camera_points(
        grid.config, depth, fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy,
        camera_map=cam_pose, sensor_height_m=0.3,
    )  # fmt: skip
    return grid.integrate(pts, cam_pose[:3, 3], no_return=no_return, source=limits)


def cell_angles(grid: OccupancyGrid, origin: np.ndarray, yaw: float) -> tuple[np.ndarray, ...]:
    """Bearing of each cell centre from ``origin`` relative to ``yaw``, and its distance."""
    rows, cols = grid.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    xy = grid.cell_to_world(np.stack((rr, cc), axis=-1))
    dx, dy = xy[..., 0] - origin[0], xy[..., 1] - origin[1]
    bearing = np.abs(np.vectorize(math.remainder)(np.arctan2(dy, dx) - yaw, 2 * math.pi))
    return bearing, np.hypot(dx, dy)


@pytest.mark.parametrize(("yaw_deg", "voxel_m"), [(0.0, 0.0), (130.0, 0.0), (130.0, 0.05)])
def test_camera_clears_only_inside_its_frustum_and_range(
    client: int, yaw_deg: float, voxel_m: float
) -> None:
    # A floor, and a wall 3 m ahead of the camera that covers half its view
    yaw = math.radians(yaw_deg)
    add_box(client, (15.0, 15.0, 0.05), (0.0, 0.0, -0.05))
    ahead = np.array([math.cos(yaw), math.sin(yaw)])
    side = np.array([-ahead[1], ahead[0]])
    wall_xy = 3.1 * ahead + 1.5 * side
    wall = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.1, 1.5, 0.6), physicsClientId=client)
    p.createMultiBody(
        0, wall, basePosition=(*wall_xy, 0.6),
        baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=client,
    )  # fmt: skip
    cfg = DepthCameraConfig(enabled=True, width=160, height=90)
    camera = DepthCamera(cfg, rng=np.random.default_rng(3))
    cam_pose = pose_matrix(0.0, 0.0, 0.3, 0.0, 0.0, yaw)
    caster = make_caster("embree", client)
    depth = fire_depth_cameras(
        [camera], [(cam_pose[:3, 3], cam_pose[:3, :3])], caster, exclude_robots=[None]
    )[0]

    mapping = MappingConfig(
        bounds=(-8.0, -8.0, 8.0, 8.0), camera_max_range_m=5.0, camera_voxel_m=voxel_m
    )
    grid = OccupancyGrid(mapping)
    stats = map_image(grid, depth, camera, cam_pose)
    touched = grid.log_odds != 0
    state = grid.state()
    bearing, dist = cell_angles(grid, cam_pose[:3, 3], yaw)
    half_fov = math.radians(cfg.hfov_deg / 2)
    # Whatever the image changed lies in the frustum's footprint (a cell's half diagonal of
    # slack at its sides; the cells the camera stands in) and within the camera's range limit
    slack = 0.5 * math.sqrt(2) * grid.resolution
    inside = (bearing <= half_fov + slack / np.maximum(dist, 1e-6)) & (dist <= 5.0 + slack)
    inside |= dist <= grid.resolution
    assert touched.sum() > 300 and stats.hit_cells > 10
    assert not (touched & ~inside).any(), f"{(touched & ~inside).sum()} cells outside"
    # Inside it: the floor in front is free, the wall occupied, the space behind it unknown
    near = (bearing < half_fov - 0.2) & (dist > 1.0) & (dist < 2.5)
    assert (state[near] == FREE).mean() > 0.9
    rows, cols = grid.shape
    xy = grid.cell_to_world(np.stack(np.mgrid[0:rows, 0:cols], axis=-1))
    along, across = xy @ ahead, xy @ side
    face = (np.abs(along - 3.0) < 0.15) & (across > 0.2) & (across < 2.5)
    assert (state[face] == OCCUPIED).sum() >= 0.8 * 2.3 / grid.resolution  # one a cell row
    shadow = (along > 3.3) & (along < 4.8) & (across > 0.6) & (across < 2.5)
    assert not touched[shadow].any()  # behind the wall: never seen


def test_invalid_pixels_become_no_return_beams() -> None:
    depth = np.array([[0.0, 2.0]], dtype=np.float32)
    pts, no_return = depth_points(
        depth, fx=1.0, fy=1.0, cx=1.0, cy=0.5, camera_map=np.eye(4), no_return_m=6.0
    )
    assert no_return.tolist() == [True, False]
    assert np.linalg.norm(pts[0]) == pytest.approx(6.0)
    np.testing.assert_allclose(pts[1], [2.0, -1.0, 0.0])  # depth along x, pixel right of centre


def test_voxel_thinning_keeps_the_first_point_of_each_voxel_returns_and_no_returns_apart() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1.0, 1.0, size=(5000, 3))
    no_return = rng.random(5000) < 0.3
    kept, marks = voxel_thin(pts, no_return, 0.25)
    keys = np.floor(pts / 0.25).astype(int)
    # One point per distinct (voxel, no-return) pair, the first of it in the input's order
    pairs = [(*k, bool(m)) for k, m in zip(keys.tolist(), no_return.tolist(), strict=True)]
    first: dict[tuple, int] = {}
    for i, pair in enumerate(pairs):
        first.setdefault(pair, i)
    order = sorted(first.values())
    np.testing.assert_array_equal(kept, pts[order])
    np.testing.assert_array_equal(marks, no_return[order])
    assert 0 < len(kept) < len(pts)
    empty, empty_marks = voxel_thin(pts[:0], no_return[:0], 0.25)
    assert empty.shape == (0, 3) and empty_marks.shape == (0,)


def test_a_thinned_depth_image_maps_nearly_what_the_whole_image_maps(client: int) -> None:
    """RTAB-Map's pre-voxel filtering at its 5 cm cell: a third of the points or fewer, and the
    grid's states agree on nearly every cell either image touched."""
    add_box(client, (15.0, 15.0, 0.05), (0.0, 0.0, -0.05))
    add_box(client, (0.1, 3.0, 0.6), (3.1, 1.5, 0.6))
    add_box(client, (0.3, 0.3, 0.3), (1.5, -0.5, 0.3))
    seed_image = DepthCameraConfig(enabled=True, width=320, height=180)  # the seed profile's
    camera = DepthCamera(seed_image, rng=np.random.default_rng(3))
    cam_pose = pose_matrix(0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
    depth = fire_depth_cameras(
        [camera], [(cam_pose[:3, 3], cam_pose[:3, :3])], make_caster("embree", client),
        exclude_robots=[None],
    )[0]  # fmt: skip
    pts, no_return = depth_points(
        depth, fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy, camera_map=cam_pose,
        no_return_m=6.0,
    )  # fmt: skip
    assert len(voxel_thin(pts, no_return, 0.05)[0]) < len(pts) / 2
    states = []
    for voxel_m in (0.0, 0.05):
        grid = OccupancyGrid(MappingConfig(bounds=(-8.0, -8.0, 8.0, 8.0), camera_voxel_m=voxel_m))
        map_image(grid, depth, camera, cam_pose)
        states.append((grid.state(), grid.log_odds != 0))
    (full, full_touched), (thin, thin_touched) = states
    touched = full_touched | thin_touched
    assert touched.sum() > 500
    agree = (full == thin)[touched].mean()
    print(f"thinned vs whole image: {agree:.2%} of {touched.sum()} touched cells agree")
    assert agree > 0.97
