"""ZED2 stereo camera: left/right RGB (and optionally depth) rendered by PyBullet.

DIRECT mode has no OpenGL context, so this uses PyBullet's software TinyRenderer; that is
slow (tens of ms per image), which is why the camera is off by default and runs at a low rate.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from usar_swarm.base.config.models import CameraConfig


class StereoCamera:
    def __init__(self, cfg: CameraConfig, *, client_id: int) -> None:
        self.cfg = cfg
        self.client_id = client_id
        aspect = cfg.width / cfg.height
        vfov = math.degrees(2 * math.atan(math.tan(math.radians(cfg.hfov_deg) / 2) / aspect))
        self.near = 0.05
        self.projection = p.computeProjectionMatrixFOV(vfov, aspect, self.near, cfg.far_m)

    def _render(self, eye: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        forward, up = rot[:, 0], rot[:, 2]
        view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist())
        _, _, rgba, zbuf, _ = p.getCameraImage(
            self.cfg.width,
            self.cfg.height,
            view,
            self.projection,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self.client_id,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.cfg.height, self.cfg.width, 4)[..., :3]
        return np.ascontiguousarray(rgb), np.asarray(zbuf, dtype=np.float32).reshape(rgb.shape[:2])

    def capture(self, position: np.ndarray, rotation: np.ndarray):
        """Render the pair from the left camera pose; the right camera sits ``baseline`` to -y."""
        left, zbuf = self._render(position, rotation)
        right, _ = self._render(position - rotation[:, 1] * self.cfg.baseline_m, rotation)
        depth = None
        if self.cfg.depth:
            far, near = self.cfg.far_m, self.near
            depth = (far * near / (far - (far - near) * zbuf)).astype(np.float32)
        return left, right, depth
