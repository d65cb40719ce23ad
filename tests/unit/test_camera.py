"""The ZED2 stereo camera renders a known box at the right depth and disparity."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from usar_swarm.base.config.models import CameraConfig
from world_server.sensors.camera import StereoCamera


def test_box_ahead_depth_and_disparity(client: int) -> None:
    # A 2 m wide, 2 m tall wall whose near face is 3 m in front of the camera
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 1.0, 1.0], physicsClientId=client)
    vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=[0.1, 1.0, 1.0], rgbaColor=[1, 0, 0, 1], physicsClientId=client
    )
    p.createMultiBody(0, col, vis, basePosition=[3.1, 0.0, 0.5], physicsClientId=client)
    cfg = CameraConfig(enabled=True, width=160, height=90, hfov_deg=90, depth=True)
    cam = StereoCamera(cfg, client_id=client)
    left, right, depth = cam.capture(np.array([0.0, 0.0, 0.5]), np.eye(3))
    assert left.shape == right.shape == (90, 160, 3) and left.dtype == np.uint8
    assert depth is not None and depth.shape == (90, 160)
    # The centre pixel sees the red face at 3 m (z-buffer depth along the optical axis)
    assert depth[45, 80] == pytest.approx(3.0, abs=0.05)
    assert left[45, 80, 0] > 150 and left[45, 80, 1] < 80
    # The right camera sits baseline to -y: the wall's left edge shifts left by f*b/z pixels
    f = 80 / np.tan(np.radians(45))
    expected = f * cfg.baseline_m / 3.0

    def left_edge(img: np.ndarray) -> int:
        red = (img[45, :, 0] > 150) & (img[45, :, 1] < 80)
        return int(np.argmax(red))

    assert left_edge(left) - left_edge(right) == pytest.approx(expected, abs=1.5)
