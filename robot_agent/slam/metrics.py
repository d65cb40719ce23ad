"""SLAM metrics for the agent side: ours (``usar_swarm.base.metrics.slam``) plus KISS-ICP's own.

The numpy implementation lives in ``usar_swarm`` because the world-side metrics use it and
``usar_swarm`` must not import KISS-ICP. The two wrappers here expose ``kiss_icp.metrics``
so that results can be compared with published KISS-ICP numbers (and to cross-check ours).
"""

from __future__ import annotations

import numpy as np
from kiss_icp.metrics import absolute_trajectory_error, sequence_error

from usar_swarm.base.metrics.slam import Ate, Rpe, align_se3, ate, drift, path_length, rpe

__all__ = [
    "Ate",
    "Rpe",
    "align_se3",
    "ate",
    "drift",
    "kiss_ate",
    "kitti_sequence_error",
    "path_length",
    "rpe",
]


def kiss_ate(gt, est) -> tuple[float, float]:
    """KISS-ICP's ATE after its own rigid alignment: (rotation RMSE rad, translation RMSE m)."""
    rot, trans = absolute_trajectory_error(list(np.asarray(gt)), list(np.asarray(est)))
    return float(rot), float(trans)


def kitti_sequence_error(gt, est) -> tuple[float, float]:
    """KITTI drift over 100-800 m segments: (translation %, rotation deg/100 m); NaN if short."""
    tra, rot = sequence_error(list(np.asarray(gt)), list(np.asarray(est)))
    return float(tra), float(rot)
