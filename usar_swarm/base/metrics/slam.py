"""SLAM accuracy against ground truth: ATE, RPE and KITTI-style drift, in numpy only.

KISS-ICP ships ``kiss_icp.metrics`` but it does not fit a simulator: its ATE always aligns
the trajectories (here the map frame is anchored at the known start pose, so the unaligned
error is what a teammate merging our map sees) and its sequence error uses KITTI's fixed
100-800 m segments (NaN on a 40 m run). These take lists or stacks of 4x4 poses, the i-th
estimate and the i-th truth at the same instant. ``robot_agent.slam.metrics`` cross-checks
the aligned ATE against KISS-ICP's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Alignment = Literal["none", "se3"]


@dataclass(frozen=True)
class Ate:
    """Absolute trajectory error."""

    rmse_m: float
    max_m: float
    percent: float
    """``rmse_m`` as a percentage of the distance travelled."""
    rot_rmse_rad: float
    distance_m: float


@dataclass(frozen=True)
class Rpe:
    """Relative pose error over pose pairs ``step`` apart (Sturm et al., TUM RGB-D)."""

    trans_rmse_m: float
    rot_rmse_rad: float
    step: int


def _stack(poses: np.ndarray | list[np.ndarray]) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"poses must be [N, 4, 4], got {arr.shape}")
    return arr


def _pair(gt, est) -> tuple[np.ndarray, np.ndarray]:
    g, e = _stack(gt), _stack(est)
    if g.shape[0] != e.shape[0] or g.shape[0] == 0:
        raise ValueError(f"need as many estimates as truths (>0), got {e.shape[0]}, {g.shape[0]}")
    return g, e


def _angle(r: np.ndarray) -> np.ndarray:
    """Rotation angle of [N, 3, 3] matrices."""
    tr = np.trace(r, axis1=1, axis2=2)
    return np.arccos(np.clip((tr - 1.0) * 0.5, -1.0, 1.0))


def _inv(t: np.ndarray) -> np.ndarray:
    out = np.zeros_like(t)
    rt = np.transpose(t[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rt, t[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def path_length(poses: np.ndarray | list[np.ndarray]) -> float:
    """Distance travelled along the positions of a pose sequence (m)."""
    p = _stack(poses)[:, :3, 3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def align_se3(gt: np.ndarray, est: np.ndarray) -> np.ndarray:
    """Rigid transform ``T`` minimising ``sum |gt_i - T est_i|^2`` over positions (Umeyama)."""
    g, e = _pair(gt, est)
    pg, pe = g[:, :3, 3], e[:, :3, 3]
    mg, me = pg.mean(axis=0), pe.mean(axis=0)
    u, _, vt = np.linalg.svd((pg - mg).T @ (pe - me))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    t = np.eye(4)
    t[:3, :3] = u @ s @ vt
    t[:3, 3] = mg - t[:3, :3] @ me
    return t


def ate(gt, est, *, align: Alignment = "none") -> Ate:
    """ATE of the positions; ``align="none"`` for a map frame anchored at the true start."""
    g, e = _pair(gt, est)
    if align == "se3":
        e = align_se3(g, e)[None] @ e
    err = np.linalg.norm(g[:, :3, 3] - e[:, :3, 3], axis=1)
    rot = _angle(np.transpose(g[:, :3, :3], (0, 2, 1)) @ e[:, :3, :3])
    dist = path_length(g)
    rmse = float(np.sqrt(np.mean(err**2)))
    return Ate(
        rmse_m=rmse,
        max_m=float(err.max()),
        percent=100.0 * rmse / dist if dist > 0 else float("nan"),
        rot_rmse_rad=float(np.sqrt(np.mean(rot**2))),
        distance_m=dist,
    )


def rpe(gt, est, *, step: int = 1) -> Rpe:
    """RMSE of ``inv(inv(gt_i) gt_j) inv(est_i) est_j`` for ``j = i + step``."""
    g, e = _pair(gt, est)
    if not 1 <= step < g.shape[0]:
        raise ValueError(f"step must be in [1, {g.shape[0] - 1}], got {step}")
    dg = _inv(g[:-step]) @ g[step:]
    de = _inv(e[:-step]) @ e[step:]
    d = _inv(dg) @ de
    return Rpe(
        trans_rmse_m=float(np.sqrt(np.mean(np.sum(d[:, :3, 3] ** 2, axis=1)))),
        rot_rmse_rad=float(np.sqrt(np.mean(_angle(d[:, :3, :3]) ** 2))),
        step=step,
    )


def drift(gt, est, *, lengths: tuple[float, ...] = (5.0, 10.0, 20.0)) -> tuple[float, float]:
    """KITTI-style drift over segments of the given lengths: (translation %, rotation deg/m).

    KITTI uses 100..800 m segments; a robot in a 30 m world needs shorter ones. Segments start
    at every pose and end at the first pose at least ``length`` further along; errors are per
    metre actually travelled. Lengths no segment reaches are skipped; NaN if none fits.
    """
    g, e = _pair(gt, est)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(g[:, :3, 3], axis=0), axis=1))])
    t_err, r_err = [], []
    for length in lengths:
        ends = np.searchsorted(cum, cum + length)
        i = np.nonzero(ends < g.shape[0])[0]
        if i.size == 0:
            continue
        j = ends[i]
        d = _inv(_inv(g[i]) @ g[j]) @ (_inv(e[i]) @ e[j])
        travelled = cum[j] - cum[i]  # >= length; exact even on a coarse trajectory
        t_err.append(np.linalg.norm(d[:, :3, 3], axis=1) / travelled)
        r_err.append(_angle(d[:, :3, :3]) / travelled)
    if not t_err:
        return float("nan"), float("nan")
    return (
        float(100.0 * np.mean(np.concatenate(t_err))),
        float(np.degrees(np.mean(np.concatenate(r_err)))),
    )
