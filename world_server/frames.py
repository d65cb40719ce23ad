"""Robot frames on the world side: what each robot believes its start pose is, and the truth.

With ``robots.shared_frame: false`` every robot starts at the origin of its own frame; with a
``start_pose_error`` it starts from a noisy copy of its true pose. Either way the world serves
that *believed* start pose and knows ``T_world_frame`` = true start · believed start⁻¹ of
every robot, so it re-expresses what the robots report in their frames (pose estimates, local
maps) in the world frame for its metrics, and scores the transforms between frames the robots
accepted (:class:`FrameScores`): translation and rotation error against the truth, when each
was first accepted, and every false merge (an accepted transform beyond the thresholds).
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from typing import Any

import cv2
import numpy as np

from usar_swarm.base import se2
from usar_swarm.base.config import Config
from usar_swarm.base.messages import FrameReport, LocalMap, PoseEstimate, pack_layer, unpack_layer

FALSE_MERGE_M = 0.5  # an accepted transform further off than this (or the angle) merged wrong
FALSE_MERGE_DEG = 5.0

Pose6 = tuple[float, ...]  # x, y, z, roll, pitch, yaw


def lift(t: np.ndarray) -> np.ndarray:
    """A planar 3x3 transform as a 4x4 (rotation about z)."""
    out = np.eye(4)
    out[:2, :2] = t[:2, :2]
    out[:2, 3] = t[:2, 2]
    return out


def believed_start(config: Config, name: str, start: Pose6, *, episode: int) -> Pose6:
    """The start pose a robot is told: its own origin, a noisy truth, or the truth."""
    x, y, z, roll, pitch, yaw = start
    team = config.robots
    if not team.shared_frame:
        return (0.0, 0.0, z, roll, pitch, 0.0)
    sigma_m, sigma_deg = team.start_pose_error
    if sigma_m <= 0 and sigma_deg <= 0:
        return start
    rng = np.random.default_rng([config.run.seed, zlib.crc32(name.encode()), episode])
    dx, dy = rng.normal(0.0, sigma_m, size=2) if sigma_m > 0 else (0.0, 0.0)
    dyaw = math.radians(float(rng.normal(0.0, sigma_deg))) if sigma_deg > 0 else 0.0
    return (x + float(dx), y + float(dy), z, roll, pitch, yaw + dyaw)


def world_from_frame(true_start: Pose6, believed: Pose6) -> np.ndarray:
    """3x3 ``T_world_frame`` of a robot's frame."""
    t_true = se2.se2(true_start[0], true_start[1], true_start[5])
    t_belief = se2.se2(believed[0], believed[1], believed[5])
    return t_true @ se2.inverse(t_belief)


def pose_in_frame(pose: Pose6, t_w_f: np.ndarray) -> Pose6:
    """A true pose (world frame) in a robot's own frame: where an agent that rejoins the run
    is told it stands, in the frame its map and its teammates' transforms are in."""
    x, y, z, roll, pitch, yaw = pose
    fx, fy, fyaw = se2.xyyaw(se2.inverse(t_w_f) @ se2.se2(x, y, yaw))
    return (fx, fy, z, roll, pitch, fyaw)


def pose_to_world(msg: PoseEstimate, t_w_f: np.ndarray) -> PoseEstimate:
    m = lift(t_w_f) @ msg.matrix
    yaw = math.atan2(m[1, 0], m[0, 0])
    return dataclasses.replace(msg, x=float(m[0, 3]), y=float(m[1, 3]), yaw=yaw, matrix=m)


def map_to_world(
    msg: LocalMap,
    t_w_f: np.ndarray,
    *,
    world_origin: tuple[float, float],
    world_shape: tuple[int, int],
) -> LocalMap:
    """A robot's local map resampled (nearest cell) onto the world lattice of its resolution."""
    res = float(msg.resolution)
    rows, cols = world_shape

    def pix(origin: tuple[float, float]) -> np.ndarray:
        return np.array([[res, 0, origin[0] + res / 2], [0, res, origin[1] + res / 2], [0, 0, 1]])

    # world pixel → robot pixel
    warp = np.linalg.inv(pix((msg.origin[0], msg.origin[1]))) @ np.linalg.inv(t_w_f)
    warp = warp @ pix(world_origin)
    layers = []
    for packed in (msg.state, msg.traversable):
        layer = unpack_layer(packed, msg.shape).astype(np.int16) + 1  # 0: unknown
        moved = cv2.warpAffine(
            layer,
            warp[:2],
            (cols, rows),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        layers.append(pack_layer((moved - 1).astype(np.int8)))
    return dataclasses.replace(
        msg,
        origin=[float(world_origin[0]), float(world_origin[1])],
        shape=[rows, cols],
        state=layers[0],
        traversable=layers[1],
    )


@dataclasses.dataclass
class Scored:
    robot: str  # who accepted it
    a: str
    b: str
    accepted_at_s: float
    confidence: float = 0.0
    error_m: float = 0.0
    error_deg: float = 0.0
    max_error_m: float = 0.0
    max_error_deg: float = 0.0
    reports: int = 0


class FrameScores:
    """The transforms the robots accepted, against the truth of their frames."""

    def __init__(self, frames: dict[str, np.ndarray]) -> None:
        self.frames = frames  # robot → T_world_frame
        self.scored: dict[tuple[str, str, str], Scored] = {}
        self.rejected = 0

    def absorb(self, report: FrameReport) -> None:
        edges = zip(
            report.a, report.b, report.xyyaw, report.confidence, report.accepted_at, strict=True
        )
        for a, b, xyz, conf, at in edges:
            if a not in self.frames or b not in self.frames:
                self.rejected += 1
                continue
            truth = se2.inverse(self.frames[a]) @ self.frames[b]
            err_m, err_rad = se2.difference(truth, se2.se2(*(float(v) for v in xyz)))
            err_deg = math.degrees(err_rad)
            key = (report.robot, str(a), str(b))
            s = self.scored.setdefault(key, Scored(report.robot, str(a), str(b), float(at)))
            s.confidence = float(conf)
            s.error_m, s.error_deg = err_m, err_deg
            s.max_error_m = max(s.max_error_m, err_m)
            s.max_error_deg = max(s.max_error_deg, err_deg)
            s.accepted_at_s = min(s.accepted_at_s, float(at))
            s.reports += 1

    def summary(self, config: Config) -> dict[str, Any]:
        """The ``frames`` block of summary.json."""
        rows = sorted(self.scored.values(), key=lambda s: (s.robot, s.a, s.b))
        false = [
            s for s in rows if s.max_error_m > FALSE_MERGE_M or s.max_error_deg > FALSE_MERGE_DEG
        ]
        first: dict[str, float] = {}
        for s in rows:
            if s.robot in (s.a, s.b):
                for mate in (s.a, s.b):
                    if mate != s.robot:
                        key = f"{s.robot}-{mate}"
                        first[key] = min(first.get(key, math.inf), s.accepted_at_s)
        return {
            "shared_frame": config.robots.shared_frame,
            "start_pose_error": list(config.robots.start_pose_error),
            "false_merge_threshold": [FALSE_MERGE_M, FALSE_MERGE_DEG],
            "accepted": len(rows),
            "false_merges": len(false),
            "max_error_m": round(max((s.max_error_m for s in rows), default=0.0), 4),
            "max_error_deg": round(max((s.max_error_deg for s in rows), default=0.0), 4),
            "first_accepted_s": {k: round(v, 3) for k, v in sorted(first.items())},
            "transforms": [
                {
                    "robot": s.robot,
                    "a": s.a,
                    "b": s.b,
                    "accepted_at_s": round(s.accepted_at_s, 3),
                    "confidence": round(s.confidence, 4),
                    "error_m": round(s.error_m, 4),
                    "error_deg": round(s.error_deg, 4),
                    "max_error_m": round(s.max_error_m, 4),
                    "max_error_deg": round(s.max_error_deg, 4),
                    "reports": s.reports,
                    "false_merge": s in false,
                }
                for s in rows
            ],
            "rejected_reports": self.rejected,
        }
