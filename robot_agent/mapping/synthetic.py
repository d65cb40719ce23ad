"""Analytic lidar scans of simple scenes, to test and benchmark the mapper without a simulator.

A scene is axis-aligned boxes (walls, crates) on a ground that is a piecewise-linear profile
z(x) (flat floor, ramps), so every beam's first hit has a closed form: the slab test for the
boxes, and for the ground the first plane piece the beam goes below inside that piece's x
range (for a continuous height profile that is the first crossing). The beam pattern is a
VLP-16's: ``rings`` elevations evenly over the vertical field of view, ``columns`` azimuths.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class GroundProfile:
    """Ground height z(x), linear between knots and constant beyond the end knots."""

    xs: tuple[float, ...] = (0.0,)
    zs: tuple[float, ...] = (0.0,)

    def height(self, x: np.ndarray) -> np.ndarray:
        return np.interp(x, self.xs, self.zs)

    @classmethod
    def ramp(cls, x0: float, length: float, angle_deg: float) -> GroundProfile:
        """Flat floor, a ramp rising along +x from x0, then a plateau."""
        top = length * np.tan(np.radians(angle_deg))
        return cls(xs=(x0, x0 + length), zs=(0.0, float(top)))


@dataclass(frozen=True)
class Scene:
    boxes: tuple[Box, ...] = ()
    ground: GroundProfile = field(default_factory=GroundProfile)


def room(
    size: tuple[float, float], *, height: float = 1.5, thickness: float = 0.2
) -> tuple[Box, ...]:
    """Four walls whose inner faces enclose a size[0] x size[1] rectangle around the origin."""
    hx, hy, t = size[0] / 2, size[1] / 2, thickness
    return (
        Box((-hx - t, -hy - t, 0.0), (-hx, hy + t, height)),
        Box((hx, -hy - t, 0.0), (hx + t, hy + t, height)),
        Box((-hx, -hy - t, 0.0), (hx, -hy, height)),
        Box((-hx, hy, 0.0), (hx, hy + t, height)),
    )


def beam_directions(
    *,
    rings: int = 16,
    fov_up_deg: float = 15.0,
    fov_down_deg: float = -15.0,
    columns: int = 1800,
    yaw: float = 0.0,
) -> np.ndarray:
    """(rings * columns, 3) unit beam directions, ring-major, rotated by ``yaw``."""
    elev = np.radians(np.linspace(fov_down_deg, fov_up_deg, rings))
    az = yaw + np.arange(columns) * (2 * np.pi / columns)
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    d = np.stack(
        [ce * np.cos(az)[None], ce * np.sin(az)[None], np.broadcast_to(se, (rings, columns))],
        axis=-1,
    )
    return d.reshape(-1, 3)


def cast(scene: Scene, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Distance along each unit direction to the first surface; inf for none."""
    o = np.asarray(origin, dtype=np.float64)
    d = np.where(np.abs(dirs) < 1e-12, 1e-12, dirs)
    best = np.full(len(d), np.inf)
    # Boxes: slab test
    for box in scene.boxes:
        t1 = (np.asarray(box.lo) - o) / d
        t2 = (np.asarray(box.hi) - o) / d
        t_near = np.minimum(t1, t2).max(axis=1)
        t_far = np.maximum(t1, t2).min(axis=1)
        hit = (t_near > 0) & (t_near <= t_far)
        best = np.where(hit & (t_near < best), t_near, best)
    # Ground: each plane piece of the profile, valid inside its own x range
    xs, zs = scene.ground.xs, scene.ground.zs
    pieces = [(-np.inf, xs[0], zs[0], 0.0, xs[0])]
    for k in range(len(xs) - 1):
        slope = (zs[k + 1] - zs[k]) / (xs[k + 1] - xs[k])
        pieces.append((xs[k], xs[k + 1], zs[k], slope, xs[k]))
    pieces.append((xs[-1], np.inf, zs[-1], 0.0, xs[-1]))
    for a, b, z0, m, xref in pieces:
        # o_z + t d_z = z0 + m (o_x + t d_x - xref)
        denom = d[:, 2] - m * d[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z0 + m * (o[0] - xref) - o[2]) / denom
        x = o[0] + t * d[:, 0]
        ok = (denom < 0) & (t > 0) & (x >= a - 1e-9) & (x <= b + 1e-9)
        best = np.where(ok & (t < best), t, best)
    return best


def scan(
    scene: Scene,
    origin: tuple[float, float, float],
    *,
    yaw: float = 0.0,
    rings: int = 16,
    columns: int = 1800,
    noise_std: float = 0.0,
    max_range: float = 100.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One sweep: (N, 3) map-frame points and (N,) no-return mask (endpoints at max_range)."""
    dirs = beam_directions(rings=rings, columns=columns, yaw=yaw)
    r = cast(scene, np.asarray(origin), dirs)
    no_return = ~(r <= max_range)
    r = np.where(no_return, max_range, r)
    if noise_std > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        r = np.where(no_return, r, r + rng.normal(0.0, noise_std, r.shape))
    return np.asarray(origin, dtype=np.float64) + r[:, None] * dirs, no_return
