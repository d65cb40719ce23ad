"""SLAM metrics of a run: agent pose estimates against the world's ground-truth trajectory."""

from __future__ import annotations

import numpy as np

from usar_swarm.base.geometry import pose_matrix, wrap_angle
from usar_swarm.base.metrics.slam import ate, path_length, rpe


def truth_at(truth: np.ndarray, stamps: np.ndarray) -> list[np.ndarray]:
    """Interpolate truth rows (t, x, y, yaw, z, roll, pitch) at ``stamps`` into 4x4 poses."""
    t = truth[:, 0]
    out = []
    yaw = np.unwrap(truth[:, 3])
    for s in stamps:
        x, y, z, r, p = (np.interp(s, t, truth[:, k]) for k in (1, 2, 4, 5, 6))
        out.append(pose_matrix(x, y, z, r, p, float(wrap_angle(np.interp(s, t, yaw)))))
    return out


def slam_metrics(truth: np.ndarray, estimates: list[tuple[float, np.ndarray, str]]) -> dict:
    """ATE (no alignment: maps are anchored at the known start) and RPE over 1 s."""
    est = sorted(estimates, key=lambda e: e[0])
    stamps = np.array([e[0] for e in est])
    inside = (stamps >= truth[0, 0]) & (stamps <= truth[-1, 0])
    stamps = stamps[inside]
    est_poses = [e[1] for e, keep in zip(est, inside, strict=True) if keep]
    if len(est_poses) < 2:
        return {}
    gt = truth_at(truth, stamps)
    a = ate(gt, est_poses)
    step = max(1, int(round(1.0 / max(np.median(np.diff(stamps)), 1e-3))))
    r = rpe(gt, est_poses, step=step) if len(gt) > step else None
    fallbacks = sum(
        1 for e, keep in zip(est, inside, strict=True) if keep and e[2] == "wheel_fallback"
    )
    return {
        "ate_rmse_m": round(a.rmse_m, 4),
        "ate_pct": round(a.percent, 4),
        "ate_max_m": round(a.max_m, 4),
        "distance_m": round(path_length(gt), 3),
        "rpe_1s_m": round(r.trans_rmse_m, 4) if r else None,
        "rpe_1s_rad": round(r.rot_rmse_rad, 5) if r else None,
        "poses": len(est_poses),
        "wheel_fallbacks": fallbacks,
    }
