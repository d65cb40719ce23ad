"""Compiled navigation kernels against the numpy they replace: the same values to the bit."""

from __future__ import annotations

import math

import numpy as np

from robot_agent.nav.dwa import LocalField


def _clearance_numpy(field: LocalField, xy: np.ndarray, after_s: float = 0.0) -> np.ndarray:
    """``LocalField.clearance`` as numpy arrays compute it."""
    h, w = field.dist.shape
    col = np.clip(np.floor((xy[..., 0] - field.origin[0]) / field.resolution), -1, w - 2)
    row = np.clip(np.floor((xy[..., 1] - field.origin[1]) / field.resolution), -1, h - 2)
    out = field.dist[row.astype(np.intp) + 1, col.astype(np.intp) + 1]
    out = out - np.float32(math.sqrt(2.0) * field.resolution)
    mates = field.teammates
    if after_s and field.teammate_velocity is not None:
        mates = mates + after_s * field.teammate_velocity
    for mx, my in mates:
        out = np.minimum(out, np.hypot(xy[..., 0] - mx, xy[..., 1] - my) - field.teammate_radius)
    return out.astype(np.float64)


def test_local_field_clearance_matches_numpy_to_the_bit() -> None:
    rng = np.random.default_rng(3)
    dist = np.full((62, 62), np.inf, dtype=np.float32)
    dist[1:-1, 1:-1] = rng.uniform(0.0, 1.5, (60, 60)).astype(np.float32)
    for k in (0, 1, 3):
        field = LocalField(
            origin=np.array([-0.731, 2.113]),
            resolution=0.025,
            dist=dist,
            teammates=rng.uniform(-1.5, 3.5, (k, 2)),
            teammate_radius=0.45,
            teammate_velocity=rng.normal(0.0, 0.5, (k, 2)),
        )
        # Arcs inside and beyond the window, as rollouts give them: [S, T, 2] views of [S, T, 3]
        poses = rng.uniform(-1.5, 1.5, (40, 25, 3)) + [0.0, 2.8, 0.0]
        for after in (0.0, 1.5):
            got = field.clearance(poses[..., :2], after_s=after)
            want = _clearance_numpy(field, poses[..., :2], after)
            assert got.dtype == want.dtype and got.shape == want.shape
            assert np.array_equal(got.view(np.int64), want.view(np.int64))
        assert np.isinf(field.clearance(np.array([[50.0, 50.0]]))).all() == (k == 0)
