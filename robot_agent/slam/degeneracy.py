"""Can this scan constrain a planar pose? Point-to-plane information of the ICP points.

Point-to-point ICP (KISS-ICP) cannot tell: its translation Hessian is ``N * I`` whatever the
scene, so a robot in a corridor slides along it without any warning. The point-to-plane
Hessian can (Zhang, Kaess and Singh, "On degeneracy of optimization-based state estimation
problems", ICRA 2016): a point on a surface with normal ``n`` constrains motion only along
``n``. We sum ``J^T J`` with ``J = [n_x, n_y, (p x n)_z]`` over the ICP points in the base
frame, i.e. the information about (x, y, yaw) of a ground robot; its smallest eigenvalue is
about 0 in a straight corridor (x free) or on an empty plane (x, y and yaw free).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class PlanarInformation:
    """Mean point-to-plane information about (x, y, yaw), rotation lever in metres."""

    matrix: np.ndarray
    min_eigenvalue: float
    weakest_direction: np.ndarray
    n_planar: int


def estimate_normals(
    queries: np.ndarray, cloud: np.ndarray, *, k: int, max_planarity: float
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals at ``queries`` from their ``k`` nearest ``cloud`` points.

    Returns (normals [M, 3], planar mask [M]); a point is planar when the smallest covariance
    eigenvalue of its neighbourhood is below ``max_planarity`` of their sum.
    """
    m = queries.shape[0]
    if m == 0 or cloud.shape[0] < k:
        return np.zeros((m, 3)), np.zeros(m, dtype=bool)
    _, idx = cKDTree(cloud).query(queries, k=k)
    cov = neighbourhood_covariances(np.ascontiguousarray(cloud, dtype=np.float64), idx)
    evals, evecs = np.linalg.eigh(cov)  # ascending
    total = evals.sum(axis=1)
    planar = evals[:, 0] < max_planarity * np.maximum(total, 1e-12)
    return evecs[:, :, 0], planar & (total > 0.0)


@njit(cache=True)
def neighbourhood_covariances(cloud: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """[M, 3, 3] covariances of the ``cloud`` points ``idx`` [M, k] lists for each query.

    The numpy chain ``c = cloud[idx]; c -= c.mean(axis=1); einsum("mki,mkj->mij", c, c) / k``
    in one pass and without its temporaries, in its order of operations (sums taken over the
    k neighbours in turn from zero, the mean and the covariance divided by k), so the results
    are the same to the bit.
    """
    m, k = idx.shape
    out = np.empty((m, 3, 3))
    centred = np.empty((k, 3))
    mean = np.empty(3)
    for a in range(m):
        mean[:] = 0.0
        for j in range(k):
            for d in range(3):
                v = cloud[idx[a, j], d]
                centred[j, d] = v
                mean[d] += v
        for d in range(3):
            mean[d] = mean[d] / k
        for j in range(k):
            for d in range(3):
                centred[j, d] = centred[j, d] - mean[d]
        for i in range(3):
            for jj in range(3):
                s = 0.0
                for j in range(k):
                    s += centred[j, i] * centred[j, jj]
                out[a, i, jj] = s / k
    return out


def planar_information(
    points_base: np.ndarray, normals_base: np.ndarray, planar: np.ndarray
) -> PlanarInformation:
    """Mean (over all ICP points, so sparse structure counts for little) 3x3 information."""
    n = max(points_base.shape[0], 1)
    p, nrm = points_base[planar], normals_base[planar]
    jac = np.stack([nrm[:, 0], nrm[:, 1], p[:, 0] * nrm[:, 1] - p[:, 1] * nrm[:, 0]], axis=1)
    info = jac.T @ jac / n
    evals, evecs = np.linalg.eigh(info)
    return PlanarInformation(
        matrix=info,
        min_eigenvalue=float(evals[0]),
        weakest_direction=evecs[:, 0],
        n_planar=int(planar.sum()),
    )


def describe_direction(direction: np.ndarray) -> str:
    """'x', 'y', 'yaw' or a mix, for a readable fallback reason."""
    names = np.array(["x", "y", "yaw"])
    share = np.abs(direction) ** 2
    return "+".join(names[share > 0.2][np.argsort(-share[share > 0.2])])


def weak_directions(info: PlanarInformation, min_eigenvalue: float) -> np.ndarray:
    """[3, K] unit eigenvectors of the (x, y, yaw) information below ``min_eigenvalue``."""
    evals, evecs = np.linalg.eigh(info.matrix)
    return evecs[:, evals < min_eigenvalue]


def hold_weak(delta_base: np.ndarray, weak: np.ndarray) -> np.ndarray:
    """The 4x4 correction ``delta_base`` without its planar part along ``weak`` [3, K].

    Solution remapping (Zhang, Kaess and Singh 2016): ICP's correction of the prediction is
    kept in the directions the scan constrains and dropped in the others, where the
    prediction (wheel odometry) stands. The planar part is (x, y, yaw) of the correction in
    the base frame, the space the information matrix is in; height, roll and pitch stay ICP's.
    """
    if weak.shape[1] == 0:
        return delta_base
    yaw = float(np.arctan2(delta_base[1, 0], delta_base[0, 0]))
    planar = np.array([delta_base[0, 3], delta_base[1, 3], yaw])
    kept = planar - weak @ (weak.T @ planar)
    turn = kept[2] - yaw
    c, s = np.cos(turn), np.sin(turn)
    out = delta_base.copy()
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ delta_base[:3, :3]
    out[0, 3], out[1, 3] = kept[0], kept[1]
    return out
