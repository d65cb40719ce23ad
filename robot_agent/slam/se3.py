"""SE(3) exponential and logarithm in numpy, matching Sophus (KISS-ICP's Lie library).

KISS-ICP deskews a sweep by scaling the tangent of the relative motion, ``exp(s * log(D))``;
we need the same operation to cut a wheel-odometry delta down to the time a sweep spans.
Tangent vectors are ``[rho (translation part), phi (rotation vector)]``, Sophus' order.
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-10
_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def _hat(phi: np.ndarray) -> np.ndarray:
    x, y, z = phi
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula."""
    theta = float(np.linalg.norm(phi))
    k = _hat(phi)
    if theta < _SMALL:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + np.sin(theta) / theta * k + (1.0 - np.cos(theta)) / theta**2 * (k @ k)


def so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix; stable near 0 and near pi."""
    cos_t = np.clip((np.trace(r) - 1.0) * 0.5, -1.0, 1.0)
    theta = float(np.arccos(cos_t))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-4:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        axis = np.sqrt(np.clip((np.diag(r) + 1.0) * 0.5, 0.0, None))
        i = int(np.argmax(axis))
        axis = (r[:, i] + r[i, :]) * 0.5
        axis[i] = np.sqrt(max((r[i, i] + 1.0) * 0.5, 0.0))
        axis = axis / np.linalg.norm(axis)
        if w @ axis < 0.0:
            axis = -axis
        return theta * axis
    return theta / (2.0 * np.sin(theta)) * w


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(phi))
    k = _hat(phi)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * k + (k @ k) / 6.0
    return (
        np.eye(3)
        + (1.0 - np.cos(theta)) / theta**2 * k
        + (theta - np.sin(theta)) / theta**3 * (k @ k)
    )


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """4x4 transform of a tangent vector ``[rho, phi]``."""
    xi = np.asarray(xi, dtype=np.float64)
    t = np.eye(4)
    t[:3, :3] = so3_exp(xi[3:])
    t[:3, 3] = _left_jacobian(xi[3:]) @ xi[:3]
    return t


def se3_log(t: np.ndarray) -> np.ndarray:
    """Tangent vector ``[rho, phi]`` of a 4x4 transform."""
    phi = so3_log(t[:3, :3])
    rho = np.linalg.solve(_left_jacobian(phi), t[:3, 3])
    return np.concatenate([rho, phi])


def se3_scale(t: np.ndarray, fraction: float) -> np.ndarray:
    """``exp(fraction * log(t))``: the part of a constant-twist motion done in ``fraction``."""
    return se3_exp(fraction * se3_log(t))


def se3_inv(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform without a general matrix inverse."""
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def is_rigid(t: np.ndarray, *, atol: float = 1e-6) -> bool:
    """A finite 4x4 with an orthonormal, right-handed rotation and a [0 0 0 1] last row."""
    t = np.asarray(t)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        return False
    r = t[:3, :3]
    # np.allclose's test (rtol 1e-5) written out: the values are finite, and this runs per scan
    return bool(
        (np.abs(r.T @ r - _EYE3) <= atol + 1e-5 * _EYE3).all()
        and _det3(r.tolist()) > 0.0  # orthonormal: the determinant is +-1, its sign is clear
        and (np.abs(t[3] - _LAST_ROW) <= atol + 1e-5 * _LAST_ROW).all()
    )


def _det3(r: list[list[float]]) -> float:
    (a, b, c), (d, e, f), (g, h, i) = r
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def se3_orthonormalize(t: np.ndarray) -> np.ndarray:
    """``t`` with its rotation replaced by the nearest rotation matrix (SVD).

    Products of rotations drift off orthogonality by rounding; Sophus (inside KISS-ICP)
    aborts the process on a pose whose rotation is off by more than about 1e-10.
    """
    u, _, vt = np.linalg.svd(t[:3, :3])
    r = u @ vt
    if np.linalg.det(r) < 0.0:
        u[:, -1] = -u[:, -1]
        r = u @ vt
    out = np.array(t, dtype=np.float64, copy=True)
    out[:3, :3] = r
    return out
