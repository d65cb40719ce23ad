"""The cast depth camera: against PyBullet's own renderer, its stereo noise, its message."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config.models import DepthCameraConfig
from usar_swarm.base.messages import Depth
from world_server.sensors.casters import make_caster
from world_server.sensors.depth_camera import (
    DepthCamera,
    depth_from_ranges,
    depth_sigma,
    fire_depth_cameras,
    noise_focal_px,
)


def add_visible_box(cid: int, half: tuple[float, float, float], pos, *, yaw: float = 0.0) -> int:
    """A static box with a visual shape (the renderer draws visuals, the caster collisions)."""
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    quat = p.getQuaternionFromEuler((0, 0, yaw))
    return p.createMultiBody(
        0, col, vis, basePosition=pos, baseOrientation=quat, physicsClientId=cid
    )


def cluttered_scene(cid: int) -> None:
    """A floor and boxes of several sizes, turned and stacked, 1 to 9 m ahead of the camera."""
    add_visible_box(cid, (15.0, 15.0, 0.05), (0.0, 0.0, -0.05))  # floor, top at z = 0
    add_visible_box(cid, (0.3, 0.3, 0.3), (1.5, 0.4, 0.3), yaw=0.4)
    add_visible_box(cid, (0.2, 1.0, 0.5), (3.0, -1.2, 0.5), yaw=-0.2)
    add_visible_box(cid, (0.5, 0.5, 0.15), (4.5, 1.5, 0.15))
    add_visible_box(cid, (0.15, 0.15, 1.0), (2.2, -0.3, 1.0), yaw=0.7)
    add_visible_box(cid, (0.1, 12.0, 4.0), (8.0, 0.0, 4.0))  # back wall


def render_depth(cid: int, cfg: DepthCameraConfig, eye: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """PyBullet's TinyRenderer depth along the optical axis, with the pinhole of ``cfg``: the
    aspect argument makes the pixels as non-square as the two fields of view ask."""
    aspect = math.tan(math.radians(cfg.hfov_deg) / 2) / math.tan(math.radians(cfg.vfov_deg) / 2)
    near, far = 0.05, 50.0
    proj = p.computeProjectionMatrixFOV(cfg.vfov_deg, aspect, near, far)
    view = p.computeViewMatrix(eye.tolist(), (eye + rot[:, 0]).tolist(), rot[:, 2].tolist())
    _, _, _, zbuf, _ = p.getCameraImage(
        cfg.width, cfg.height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
    )
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(cfg.height, cfg.width)
    return far * near / (far - (far - near) * zbuf)


def test_cast_depth_agrees_with_pybullets_renderer(client: int) -> None:
    cluttered_scene(client)
    cfg = DepthCameraConfig(enabled=True, width=160, height=90, max_range_m=20.0)
    eye = np.array([0.0, 0.0, 0.35])
    pitch = math.radians(8.0)  # looking slightly down, so the floor fills the lower rows
    rot = np.array(
        [[math.cos(pitch), 0, -math.sin(pitch)], [0, 1, 0], [math.sin(pitch), 0, math.cos(pitch)]]
    )
    caster = make_caster("embree", client)
    rendered = render_depth(client, cfg, eye, rot)

    def agreement(camera: DepthCamera) -> tuple[float, np.ndarray]:
        cast = fire_depth_cameras([camera], [(eye, rot)], caster, exclude_robots=[None])[0]
        both = (cast > 0) & (rendered < cfg.max_range_m)
        assert both.sum() > 0.95 * cfg.width * cfg.height  # a scene seen almost everywhere
        return float((np.abs(cast - rendered) <= 0.02)[both].mean()), cast

    # TinyRenderer samples pixel (u, v) at the lattice point (u, v + 1) from the top-left
    # corner, half a pixel off the centres the camera casts through: the same pinhole with its
    # principal point moved by that half pixel casts the renderer's rays
    matched, cast = agreement(
        DepthCamera(cfg, rng=None, principal_point=(0.5 * cfg.width + 0.5, 0.5 * cfg.height - 0.5))
    )
    centres, _ = agreement(DepthCamera(cfg, rng=None))  # no noise: the geometry alone
    print(
        f"\ncast vs rendered, within 2 cm: {matched:.1%} of the pixels on the renderer's "
        f"sampling, {centres:.1%} through the pixel centres (half a pixel apart)"
    )
    assert matched > 0.98
    assert centres > 0.6
    # The two agree on which pixels see something at all
    assert ((cast > 0) == (rendered < cfg.max_range_m)).mean() > 0.98


@pytest.mark.parametrize("z", [1.0, 3.0, 5.0])
def test_noise_spread_follows_the_stereo_formula(z: float) -> None:
    cfg = DepthCameraConfig(enabled=True, width=64, height=64)
    n = cfg.width * cfg.height
    cosines = np.ones(n)
    rng = np.random.default_rng(7)
    samples = np.concatenate(
        [depth_from_ranges(cfg, np.full(n, z), cosines, rng).ravel() for _ in range(5)]
    )
    expected = z * z * cfg.disparity_noise_px / (noise_focal_px(cfg) * cfg.baseline_m)
    assert float(depth_sigma(cfg, z)) == pytest.approx(expected)
    print(f"\nz {z} m: spread {samples.std():.4f} m, formula {expected:.4f} m")
    # 20,480 samples: the standard deviation is within 2 % of sigma (5 standard errors)
    assert samples.std() == pytest.approx(expected, rel=0.025)
    assert samples.mean() == pytest.approx(z, abs=4 * expected / math.sqrt(len(samples)))


def test_depth_outside_its_range_and_without_a_return_is_invalid() -> None:
    cfg = DepthCameraConfig(enabled=True, width=2, height=2, min_range_m=0.3, max_range_m=20.0)
    ranges = np.array([0.2, 1.0, 25.0, np.inf])  # row by row
    depth = depth_from_ranges(cfg, ranges, np.ones(4), None)
    assert depth.tolist() == [[0.0, 1.0], [0.0, 0.0]]


def test_depth_is_along_the_optical_axis(client: int) -> None:
    # A wall 4 m ahead, square to the camera: every pixel reads 4 m, edge pixels too
    add_visible_box(client, (0.1, 20.0, 20.0), (4.1, 0.0, 0.0))
    cfg = DepthCameraConfig(enabled=True, width=32, height=18)
    camera = DepthCamera(cfg, rng=None)
    caster = make_caster("embree", client)
    image = fire_depth_cameras([camera], [(np.zeros(3), np.eye(3))], caster, exclude_robots=[None])
    assert image[0].shape == (18, 32)
    np.testing.assert_allclose(image[0], 4.0, atol=1e-3)


def test_depth_message_round_trips_and_rejects_bad_content() -> None:
    msg = Depth(
        robot="r1",
        stamp=1.5,
        seq=3,
        depth=np.full((9, 16), 2.0, dtype=np.float32),
        fx=5.6,
        fy=6.4,
        cx=8.0,
        cy=4.5,
        mount=[0.25, 0.0, 0.132, 0.0, 0.0, 0.0],
        min_range=0.3,
        max_range=20.0,
    )
    back = decode(encode(msg), Depth)
    assert back is not None and back.depth.shape == (9, 16) and back.fx == pytest.approx(5.6)
    bad = Depth(**{**msg.__dict__, "depth": np.full((9, 16), np.nan, dtype=np.float32)})
    assert decode(encode(bad), Depth) is None
    far = Depth(**{**msg.__dict__, "depth": np.full((9, 16), 1e6, dtype=np.float32)})
    assert decode(encode(far), Depth) is None
