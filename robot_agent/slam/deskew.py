"""KISS-ICP's motion compensation and range filter, computed once per firing time.

KISS-ICP's preprocessor (``kiss_icp.preprocess.Preprocessor`` with deskew) moves every point
of a sweep by ``exp((s - 1) log(motion))``, ``s`` its stamp normalised to [0, 1], and keeps
the points whose range lies strictly inside (min_range, max_range). It evaluates the SE(3)
exponential (two sines, two cosines, a square root, two 3x3 products) for each *point*; a
lidar fires a whole column of rings at one instant, so a sweep has as many distinct stamps as
columns, 16 times fewer. ``deskew`` does the same arithmetic once per distinct stamp.

The results are KISS-ICP's to the bit: this is Sophus 1.24's ``SE3d(T)``, ``log``, ``exp``
and ``SE3d * point`` as KISS-ICP 1.3 is built (Eigen 3.4, SSE2, no FMA), each sum in the
order Eigen evaluates it:

- a 3-vector's squared norm is ``(x^2 + y^2) + z^2`` (a packet of two, then the third);
- a 3x3 matrix times a 3-vector takes rows 0 and 1 as a packet, summing the columns in turn,
  and row 2 alone as ``a0 + (a1 + a2)`` (Eigen's halving reduction);
- ``c * (Omega * Omega)`` is evaluated as ``(c * Omega) * Omega`` (Eigen's rewrite of a
  scalar times a product);
- a rotation matrix becomes a quaternion by Eigen's trace-branch formula, trace
  ``m00 + (m11 + m22)``;
- sines, cosines, arc tangents and square roots are libm's, as in the C++ code.

``tests/unit/test_perception_equivalence.py`` compares it with KISS-ICP's own preprocessor
on recorded sweeps and on motions from none to several radians, so a KISS-ICP built another
way fails there rather than moving a trajectory.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_EPS2 = 1e-10 * 1e-10  # Sophus' epsilon for double, squared
_CACHE = 4096  # stamps remembered (a hash table; a collision only recomputes)
_HASH = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True)
def _sq_norm(x: float, y: float, z: float) -> float:
    return (x * x + y * y) + z * z


@njit(cache=True)
def _mat_vec(m: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """``m @ v`` for 3x3 ``m``, in Eigen's order (rows 0, 1 as a packet; row 2 halved)."""
    for i in range(2):
        out[i] = (m[i, 0] * v[0] + m[i, 1] * v[1]) + m[i, 2] * v[2]
    out[2] = m[2, 0] * v[0] + (m[2, 1] * v[1] + m[2, 2] * v[2])


@njit(cache=True)
def _hat(ox: float, oy: float, oz: float, out: np.ndarray) -> None:
    out[0, 0], out[0, 1], out[0, 2] = 0.0, -oz, oy
    out[1, 0], out[1, 1], out[1, 2] = oz, 0.0, -ox
    out[2, 0], out[2, 1], out[2, 2] = -oy, ox, 0.0


@njit(cache=True)
def se3_log_sophus(m: np.ndarray) -> np.ndarray:
    """``Sophus::SE3d(m).log()``: [upsilon, omega] of a rigid 4x4 ``m``."""
    # Quaternion (x, y, z, w) of the rotation (Eigen's conversion)
    q = np.empty(4)
    t = m[0, 0] + (m[1, 1] + m[2, 2])
    if t > 0.0:
        t = math.sqrt(t + 1.0)
        q[3] = 0.5 * t
        t = 0.5 / t
        q[0] = (m[2, 1] - m[1, 2]) * t
        q[1] = (m[0, 2] - m[2, 0]) * t
        q[2] = (m[1, 0] - m[0, 1]) * t
    else:
        i = 0
        if m[1, 1] > m[0, 0]:
            i = 1
        if m[2, 2] > m[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        t = math.sqrt(m[i, i] - m[j, j] - m[k, k] + 1.0)
        q[i] = 0.5 * t
        t = 0.5 / t
        q[3] = (m[k, j] - m[j, k]) * t
        q[j] = (m[j, i] + m[i, j]) * t
        q[k] = (m[k, i] + m[i, k]) * t
    # SO3::logAndTheta
    sq_n = _sq_norm(q[0], q[1], q[2])
    w = q[3]
    if sq_n < _EPS2:
        sq_w = w * w
        two_atan_by_n = 2.0 / w - (2.0 / 3.0) * sq_n / (w * sq_w)
        theta = 2.0 * sq_n / w
    else:
        n = math.sqrt(sq_n)
        atan_nbyw = math.atan2(-n, -w) if w < 0.0 else math.atan2(n, w)
        two_atan_by_n = 2.0 * atan_nbyw / n
        theta = two_atan_by_n * n
    xi = np.empty(6)
    for d in range(3):
        xi[3 + d] = two_atan_by_n * q[d]
    # SO3::leftJacobianInverse, then upsilon = V_inv * translation
    omega = np.empty((3, 3))
    _hat(xi[3], xi[4], xi[5], omega)
    if theta * theta < _EPS2:
        c = 1.0 / 12.0
    else:
        half = 0.5 * theta
        c = (1.0 - 0.5 * theta * math.cos(half) / math.sin(half)) / (theta * theta)
    v_inv = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            sq = (c * omega[i, 0]) * omega[0, j] + (
                (c * omega[i, 1]) * omega[1, j] + (c * omega[i, 2]) * omega[2, j]
            )
            v_inv[i, j] = ((1.0 if i == j else 0.0) - 0.5 * omega[i, j]) + sq
    trans = np.empty(3)
    for d in range(3):
        trans[d] = m[d, 3]
    ups = np.empty(3)
    _mat_vec(v_inv, trans, ups)
    xi[:3] = ups
    return xi


@njit(cache=True)
def _se3_exp_sophus(a: np.ndarray, omega: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """``Sophus::SE3d::exp(a)`` as quaternion and translation: ``out`` = [x, y, z, w, tx, ty,
    tz]; ``omega`` and ``v`` are 3x3 scratch."""
    ox, oy, oz = a[3], a[4], a[5]
    theta_sq = _sq_norm(ox, oy, oz)
    if theta_sq < _EPS2:
        theta = 0.0
        theta_po4 = theta_sq * theta_sq
        imag = (0.5 - (1.0 / 48.0) * theta_sq) + (1.0 / 3840.0) * theta_po4
        real = (1.0 - (1.0 / 8.0) * theta_sq) + (1.0 / 384.0) * theta_po4
    else:
        theta = math.sqrt(theta_sq)
        half = 0.5 * theta
        imag = math.sin(half) / theta
        real = math.cos(half)
    out[0], out[1], out[2], out[3] = imag * ox, imag * oy, imag * oz, real
    # SO3::leftJacobian(omega, theta), then the translation V * upsilon
    _hat(ox, oy, oz, omega)
    th2 = theta * theta
    if th2 < _EPS2:
        for i in range(3):
            for j in range(3):
                v[i, j] = (1.0 if i == j else 0.0) + 0.5 * omega[i, j]
    else:
        c1 = (1.0 - math.cos(theta)) / th2
        c2 = (theta - math.sin(theta)) / (th2 * theta)
        for i in range(3):
            for j in range(3):
                sq = omega[i, 0] * omega[0, j] + (
                    omega[i, 1] * omega[1, j] + omega[i, 2] * omega[2, j]
                )
                v[i, j] = ((1.0 if i == j else 0.0) + c1 * omega[i, j]) + c2 * sq
    _mat_vec(v, a[:3], out[4:])


@njit(cache=True)
def deskew(
    points: np.ndarray, times: np.ndarray, motion: np.ndarray, min_range: float, max_range: float
) -> np.ndarray:
    """KISS-ICP's ``Preprocessor.preprocess(points, times, motion)`` with deskew on: (M, 3)
    points moved to the sweep's latest stamp, those within (min_range, max_range) kept.

    ``points`` (N, 3) finite, ``times`` (N,) finite with a positive span, ``motion`` the 4x4
    rigid motion over that span.
    """
    n = points.shape[0]
    t_min = times[0]
    t_max = times[0]
    for i in range(n):  # std::minmax_element's values
        t_min = min(t_min, times[i])
        t_max = max(t_max, times[i])
    xi = se3_log_sophus(motion)
    out = np.empty((n, 3))
    omega = np.empty((3, 3))
    v = np.empty((3, 3))
    a = np.empty(6)
    cached = np.full(_CACHE, np.nan)  # the stamp each slot holds (NaN equals none)
    poses = np.empty((_CACHE, 7))
    bits = times.view(np.uint64)
    m = 0
    for i in range(n):
        slot = int((bits[i] * _HASH) >> np.uint64(52)) % _CACHE
        if cached[slot] != times[i]:
            s = (times[i] - t_min) / (t_max - t_min)
            for d in range(6):
                a[d] = (s - 1.0) * xi[d]
            _se3_exp_sophus(a, omega, v, poses[slot])
            cached[slot] = times[i]
        pose = poses[slot]
        qx, qy, qz, qw = pose[0], pose[1], pose[2], pose[3]
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        # SO3 * p: uv = 2 (q.vec x p); p + w uv + q.vec x uv; then + translation
        ux = qy * pz - qz * py
        uy = qz * px - qx * pz
        uz = qx * py - qy * px
        ux += ux
        uy += uy
        uz += uz
        x = ((px + qw * ux) + (qy * uz - qz * uy)) + pose[4]
        y = ((py + qw * uy) + (qz * ux - qx * uz)) + pose[5]
        z = ((pz + qw * uz) + (qx * uy - qy * ux)) + pose[6]
        r = math.sqrt(_sq_norm(x, y, z))
        if r < max_range and r > min_range:
            out[m, 0] = x
            out[m, 1] = y
            out[m, 2] = z
            m += 1
    return out[:m]
