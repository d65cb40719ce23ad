"""A thermal camera that detects victims, cast with the lidar's ray caster.

A person is warm against a cold scene, so a thermal camera sees a victim wherever a line of
sight reaches enough of its body, and nothing behind a wall. The model:

1. Each victim's surface is sampled once (points on every face but the bottom, with their
   outward normals, :func:`victim_targets`).
2. Per frame and robot, the points whose face turns to the camera are its silhouette; those
   inside the pinhole image (``hfov_deg``, ``width`` x ``height``) and within ``range_m`` get
   a ray from the camera, and a point is seen when the first hit lies at the point (nothing in
   between; the robot's own body is invisible to its rays).
3. The victim is detected when the seen share of its silhouette reaches ``min_visible_share``
   and the seen points span ``min_pixels`` in the image.
4. A detection reports where the seen part's centre lies, in the robot's base frame (forward,
   left), with range noise that grows with distance and a bearing noise: the agent places it
   in its map frame with its own pose estimate. Spurious detections come at
   ``false_positive_rate_hz``, at a random bearing in view and a random range.

:class:`ThermalRig` steps every robot's camera at the frame rate and keeps, as ground truth
for the run's metrics, when each victim was first detected and by whom.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from usar_swarm.base.config.victims import ThermalConfig
from usar_swarm.base.messages import ThermalDetections
from usar_swarm.base.rates import SimRate
from world_server.sensors.casters import RayCaster
from world_server.world.victims import Victim

SEEN_TOLERANCE_M = 0.05  # a hit this much short of the point still reaches it


@dataclass(frozen=True)
class VictimTarget:
    """The sampled surface of one victim: points (N, 3) and outward normals (N, 3)."""

    id: str
    xy: tuple[float, float]
    points: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class Sighting:
    """One detection: a true victim's id (None for a false positive), what the camera
    measured in the base frame (x forward, y left) and the seen share."""

    victim: str | None
    xy_base: tuple[float, float]
    share: float
    range_m: float


def _box_samples(hx: float, hy: float, hz: float, per_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points and normals on the five faces of a box centred at 0 (no bottom face)."""
    pts, nrm = [], []

    def grid(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        na, nb = max(2, math.ceil(2 * a * per_m)), max(2, math.ceil(2 * b * per_m))
        u = (np.arange(na) + 0.5) / na * 2 * a - a
        v = (np.arange(nb) + 0.5) / nb * 2 * b - b
        uu, vv = np.meshgrid(u, v)
        return uu.ravel(), vv.ravel()

    for axis, half, (a, b) in ((0, hx, (hy, hz)), (1, hy, (hx, hz)), (2, hz, (hx, hy))):
        uu, vv = grid(a, b)
        for sign in (1.0, -1.0) if axis < 2 else (1.0,):
            p = np.zeros((len(uu), 3))
            others = [k for k in range(3) if k != axis]
            p[:, axis] = sign * half
            p[:, others[0]], p[:, others[1]] = uu, vv
            n = np.zeros_like(p)
            n[:, axis] = sign
            pts.append(p)
            nrm.append(n)
    return np.vstack(pts), np.vstack(nrm)


def victim_targets(victims: Sequence[Victim], *, samples_per_m: float) -> list[VictimTarget]:
    """The sampled surface of each victim's parts, in world coordinates."""
    out = []
    for v in victims:
        body = v.body
        c, s = math.cos(body.yaw), math.sin(body.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pts, nrm = [], []
        for part in body.parts:
            if part.shape != "box":
                raise ValueError(f"victim {v.id}: only box parts are sampled, got {part.shape}")
            p, n = _box_samples(*part.half_extents, samples_per_m)
            pc, ps = math.cos(part.yaw), math.sin(part.yaw)
            prot = np.array([[pc, -ps, 0.0], [ps, pc, 0.0], [0.0, 0.0, 1.0]])
            p = p @ prot.T + np.asarray(part.offset)
            n = n @ prot.T
            pts.append(p @ rot.T + (body.x, body.y, body.z))
            nrm.append(n @ rot.T)
        out.append(VictimTarget(v.id, v.xy, np.vstack(pts), np.vstack(nrm)))
    return out


def vfov_rad(cfg: ThermalConfig) -> float:
    return 2.0 * math.atan(math.tan(math.radians(cfg.hfov_deg) / 2) * cfg.height / cfg.width)


def detect(
    cfg: ThermalConfig,
    targets: Sequence[VictimTarget],
    *,
    position: np.ndarray,
    rotation: np.ndarray,
    base_pose: tuple[float, float, float],
    caster: RayCaster,
    exclude_robot: int | None,
    rng: np.random.Generator,
) -> list[Sighting]:
    """One frame of the camera at ``position`` with ``rotation`` (columns: forward, left, up
    in the world); ``base_pose`` (x, y, yaw) is the robot base the detections are relative to.
    """
    tan_h = math.tan(math.radians(cfg.hfov_deg) / 2)
    tan_v = math.tan(vfov_rad(cfg) / 2)
    focal_px = 0.5 * cfg.width / tan_h
    eye = np.asarray(position, dtype=np.float64)
    # Every victim's candidate points: facing the camera, in the image, within range
    rays: list[np.ndarray] = []
    spans: list[tuple[VictimTarget, np.ndarray, np.ndarray, int]] = []
    for t in targets:
        if math.hypot(t.xy[0] - eye[0], t.xy[1] - eye[1]) > cfg.range_m + 2.0:
            continue
        to_eye = eye - t.points
        facing = np.einsum("ij,ij->i", t.normals, to_eye) > 1e-9
        n_facing = int(facing.sum())
        if n_facing == 0:
            continue
        q = (t.points[facing] - eye) @ rotation  # camera frame: forward, left, up
        dist = np.linalg.norm(q, axis=1)
        fwd = q[:, 0]
        ok = (fwd > 1e-3) & (dist <= cfg.range_m)
        ok &= np.abs(q[:, 1]) <= tan_h * fwd
        ok &= np.abs(q[:, 2]) <= tan_v * fwd
        if not ok.any():
            continue
        spans.append((t, t.points[facing][ok], q[ok], n_facing))
        rays.append(t.points[facing][ok])
    sightings: list[Sighting] = []
    if spans:
        # One cast for all candidate points of the frame
        pts = np.vstack(rays)
        vec = pts - eye
        dist = np.linalg.norm(vec, axis=1)
        hits = caster.cast(
            np.broadcast_to(eye, pts.shape).copy(),
            vec / dist[:, None],
            cfg.range_m + 1.0,
            exclude_robot=exclude_robot,
        )
        seen_all = hits >= dist - SEEN_TOLERANCE_M
        k = 0
        for t, p, q, n_facing in spans:
            seen = seen_all[k : k + len(p)]
            k += len(p)
            share = float(seen.sum()) / n_facing
            if share < cfg.min_visible_share:
                continue
            qs = q[seen]
            u = focal_px * qs[:, 1] / qs[:, 0]
            v = focal_px * qs[:, 2] / qs[:, 0]
            if max(np.ptp(u), np.ptp(v)) < cfg.min_pixels:
                continue
            centre = p[seen].mean(axis=0)
            sightings.append(_measured(cfg, t.id, centre, share, base_pose, rng))
    # Spurious detections: a hot pipe, a radiator, sun on a wall
    frame_s = 1.0 / cfg.rate_hz
    if cfg.false_positive_rate_hz > 0 and rng.random() < cfg.false_positive_rate_hz * frame_s:
        bearing = float(rng.uniform(-1.0, 1.0)) * math.radians(cfg.hfov_deg) / 2
        r = float(rng.uniform(1.0, cfg.range_m))
        fwd = rotation[:, 0]
        heading = math.atan2(fwd[1], fwd[0]) + bearing
        spot = eye + r * np.array([math.cos(heading), math.sin(heading), 0.0])
        sightings.append(_measured(cfg, None, spot, 0.0, base_pose, rng))
    return sightings


def _measured(
    cfg: ThermalConfig,
    victim: str | None,
    point: np.ndarray,
    share: float,
    base_pose: tuple[float, float, float],
    rng: np.random.Generator,
) -> Sighting:
    """The point as the camera measures it from the base: noisy range and bearing."""
    bx, by, yaw = base_pose
    dx, dy = float(point[0]) - bx, float(point[1]) - by
    c, s = math.cos(yaw), math.sin(yaw)
    fx, fy = c * dx + s * dy, -s * dx + c * dy
    r = math.hypot(fx, fy)
    r_meas = max(0.0, r + float(rng.normal(0.0, cfg.range_std_m(r))))
    b_meas = math.atan2(fy, fx) + float(rng.normal(0.0, math.radians(cfg.bearing_noise_deg)))
    return Sighting(victim, (r_meas * math.cos(b_meas), r_meas * math.sin(b_meas)), share, r)


class CameraPose:
    """What the rig needs of a robot: its camera pose, its base pose, its body id."""

    def __init__(
        self,
        camera: Callable[[], tuple[np.ndarray, np.ndarray]],
        base: Callable[[], tuple[float, float, float]],
        body_id: int,
    ) -> None:
        self.camera, self.base, self.body_id = camera, base, body_id


@dataclass
class ThermalRig:
    """Every robot's thermal camera at the frame rate, and the first detection of each victim
    (ground truth for the metrics: sim time and robot)."""

    cfg: ThermalConfig
    targets: list[VictimTarget]
    seed: int
    rate: SimRate = field(init=False)
    first_seen: dict[str, tuple[float, str]] = field(default_factory=dict)
    # Per victim: sum and count of the distances of its detections, placed with the robot's
    # true pose, from its centre: the camera's own error, without the agent's SLAM error
    sensor_error: dict[str, list[float]] = field(default_factory=dict)
    false_positives: int = 0
    seq: dict[str, int] = field(default_factory=dict)
    _rngs: dict[str, np.random.Generator] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.rate = SimRate(self.cfg.rate_hz)

    def step(
        self,
        t: float,
        robots: Mapping[str, CameraPose],
        caster: RayCaster,
        *,
        episode: int,
    ) -> list[tuple[str, ThermalDetections]]:
        """The frames due at ``t``: one message per robot (empty ones too, so the agent's
        sequence stays gapless)."""
        if not self.rate.due(t):
            return []
        out = []
        for k, (name, robot) in enumerate(robots.items()):
            rng = self._rngs.setdefault(name, np.random.default_rng([self.seed, k]))
            pos, rot = robot.camera()
            pitch = math.radians(self.cfg.pitch_deg)
            rot = rot @ _pitch_down(pitch)
            found = detect(
                self.cfg,
                self.targets,
                position=pos,
                rotation=rot,
                base_pose=robot.base(),  # the same instant as the camera's pose
                caster=caster,
                exclude_robot=robot.body_id,
                rng=rng,
            )
            base = robot.base()
            for s in found:
                if s.victim is None:
                    self.false_positives += 1
                    continue
                self.first_seen.setdefault(s.victim, (t, name))
                x, y = _placed(base, s.xy_base)
                tx, ty = self._xy[s.victim]
                acc = self.sensor_error.setdefault(s.victim, [0.0, 0.0])
                acc[0] += math.hypot(x - tx, y - ty)
                acc[1] += 1
            self.seq[name] = self.seq.get(name, 0) + 1
            xy = np.array([s.xy_base for s in found], dtype=np.float32).reshape(-1, 2)
            out.append(
                (
                    name,
                    ThermalDetections(
                        robot=name,
                        stamp=t,
                        seq=self.seq[name],
                        xy=xy,
                        share=np.array([s.share for s in found], dtype=np.float32),
                        episode=episode,
                    ),
                )
            )
        return out

    @property
    def _xy(self) -> dict[str, tuple[float, float]]:
        return {t.id: t.xy for t in self.targets}

    def sensor_error_m(self) -> dict[str, float]:
        """Per victim, the mean distance of its detections (true pose) from its centre."""
        return {v: s / n for v, (s, n) in self.sensor_error.items() if n}


def _placed(base: tuple[float, float, float], xy: tuple[float, float]) -> tuple[float, float]:
    """A base-frame point in the world, from the base pose (x, y, yaw)."""
    bx, by, yaw = base
    c, s = math.cos(yaw), math.sin(yaw)
    return bx + c * xy[0] - s * xy[1], by + s * xy[0] + c * xy[1]


def _pitch_down(pitch: float) -> np.ndarray:
    """Rotation about the camera's left axis that tilts its forward axis down by ``pitch``."""
    c, s = math.cos(pitch), math.sin(pitch)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
