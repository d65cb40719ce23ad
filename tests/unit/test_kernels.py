"""Compiled kernels on degenerate inputs: a numba kernel raises on a float division by zero
where numpy would not, so every kernel is driven over random and degenerate inputs here."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from world_server.sensors.lidar_batch import _turned

RINGS = 4
angles = st.one_of(
    st.just(0.0),
    st.floats(1e-12, 1e-6),
    st.floats(1e-6, 0.5),
)


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    angle=angles,
    dt=st.one_of(st.just(0.0), st.floats(1e-6, 0.1)),
    cols=st.integers(1, 6),
)
def test_turned_never_divides_by_zero_and_keeps_ray_lengths(seed, angle, dt, cols):
    rng = np.random.default_rng(seed)
    rot0 = Rotation.random(random_state=seed).as_matrix()
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rot1 = rot0 @ Rotation.from_rotvec(angle * axis).as_matrix()
    local = rng.normal(size=(cols * RINGS, 3))
    out = np.full_like(local, np.nan)
    interval = dt / cols if dt > 0 else 0.0

    turned = _turned(out, local, RINGS, rot0, rot1, 0.0, interval, 0.0, dt)

    if turned:
        assert np.allclose(np.linalg.norm(out, axis=1), np.linalg.norm(local, axis=1))
        if dt == 0.0:  # every column fired at the end of the step: the whole turn
            assert np.allclose(out, local @ rot1.T, atol=1e-9)
    else:
        assert np.isnan(out).all()  # nothing written: the caller turns by rot1 alone
        assert angle < 1e-6


def test_turned_with_the_same_pose_twice_is_no_turn():
    rot = Rotation.from_euler("xyz", [0.1, -0.2, 2.0]).as_matrix()
    out = np.zeros((RINGS, 3))
    assert not _turned(out, np.ones((RINGS, 3)), RINGS, rot, rot.copy(), 0.0, 0.01, 0.0, 0.0)
