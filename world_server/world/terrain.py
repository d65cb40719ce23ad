"""Terrain: smooth random hills on a heightfield, and height/slope look-ups.

Hills are Gaussian mounds of width ``feature_size_m``. Each hill is given a planned steepest
slope: ``steep_share`` of them above the robot's climbable slope (so the world holds places a
robot must go around) and the rest below it. The sum is faded to flat ground around the start
areas and along the walls, then scaled so the steepest slope on the grid equals the configured
maximum. Slopes are measured with central differences on the sample grid (``Terrain.slope_deg``)
and looked up bilinearly, the same way everywhere (generation, truth grid, tests).
"""

from __future__ import annotations

import math

import numpy as np

from usar_swarm.base.config.models import RobotModelConfig, TerrainConfig
from world_server.world.spec import Terrain, WorldSpec

CLIMBABLE_SLOPE_DEG: float = RobotModelConfig.model_fields["max_slope_deg"].default
WALL_FLAT_M = 1.0  # flat band along the walls so walls stand on level ground


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def generate_terrain(
    cfg: TerrainConfig,
    *,
    size: tuple[float, float],
    wall_thickness_m: float,
    flat_discs: list[tuple[float, float, float]],
    rng: np.random.Generator,
    climbable_slope_deg: float = CLIMBABLE_SLOPE_DEG,
) -> Terrain | None:
    """Random hills, or None for a flat floor (``max_slope_deg == 0``).

    ``flat_discs`` are (x, y, radius) areas kept level (the start areas).
    """
    if cfg.max_slope_deg <= 0.0:
        return None
    w, h = size
    nx = max(int(round(w / cfg.resolution_m)) + 1, 2)
    ny = max(int(round(h / cfg.resolution_m)) + 1, 2)
    xs = np.linspace(-w / 2, w / 2, nx)
    ys = np.linspace(-h / 2, h / 2, ny)
    gx, gy = np.meshgrid(xs, ys)

    # Plan the hills: count from the area, steepness split by steep_share
    sigma0 = 0.5 * cfg.feature_size_m
    n_hills = max(1, int(round(0.5 * w * h / cfg.feature_size_m**2)))
    n_steep = int(round(cfg.steep_share * n_hills))
    top = cfg.max_slope_deg
    if top > climbable_slope_deg and n_steep > 0:
        steep = rng.uniform(climbable_slope_deg + 0.5 * (top - climbable_slope_deg), top, n_steep)
        steep[0] = top
        gentle = rng.uniform(0.3, 0.9, n_hills - n_steep) * climbable_slope_deg
    else:
        # No hill is asked to be steep (or none can be): the top stays climbable
        top = min(top, climbable_slope_deg)
        steep = np.empty(0)
        gentle = rng.uniform(0.3, 1.0, n_hills) * top
        gentle[0] = top
    slopes = rng.permutation(np.concatenate([steep, gentle]))

    # Sum the Gaussian hills; a Gaussian's steepest slope is A / sigma * e^-1/2
    heights = np.zeros_like(gx)
    for slope in slopes:
        cx, cy = rng.uniform(-w / 2, w / 2), rng.uniform(-h / 2, h / 2)
        sigma = sigma0 * rng.uniform(0.75, 1.25)
        amp = math.tan(math.radians(slope)) * sigma * math.exp(0.5)
        heights += amp * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * sigma**2))

    # Fade to level ground around the starts and along the walls
    ramp = max(cfg.feature_size_m, 4 * cfg.resolution_m)
    mask = np.ones_like(gx)
    for cx, cy, r in flat_discs:
        mask *= _smoothstep((np.hypot(gx - cx, gy - cy) - r) / ramp)
    edge = np.minimum(w / 2 - np.abs(gx), h / 2 - np.abs(gy)) - wall_thickness_m - WALL_FLAT_M
    mask *= _smoothstep(edge / ramp)
    heights *= mask

    # Scale so the steepest slope on the grid is the planned top
    terrain = Terrain(heights.astype(np.float32), (float(w), float(h)))
    steepest = math.tan(math.radians(float(terrain.slope_deg.max())))
    if steepest <= 0.0:
        return None
    heights *= math.tan(math.radians(top)) / steepest
    return Terrain(heights.astype(np.float32), (float(w), float(h)))


def _bilinear(
    grid: np.ndarray, size: tuple[float, float], x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    ny, nx = grid.shape
    fx = np.clip((np.asarray(x, float) + size[0] / 2) / size[0] * (nx - 1), 0, nx - 1)
    fy = np.clip((np.asarray(y, float) + size[1] / 2) / size[1] * (ny - 1), 0, ny - 1)
    i0 = np.minimum(np.floor(fx).astype(int), nx - 2)
    j0 = np.minimum(np.floor(fy).astype(int), ny - 2)
    tx, ty = fx - i0, fy - j0
    g = grid.astype(np.float64, copy=False)
    return (1 - ty) * ((1 - tx) * g[j0, i0] + tx * g[j0, i0 + 1]) + ty * (
        (1 - tx) * g[j0 + 1, i0] + tx * g[j0 + 1, i0 + 1]
    )


def height_at(spec: WorldSpec, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """Ground height (bilinear between samples; 0 on a flat world). Accepts arrays."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if spec.terrain is None:
        return np.zeros(np.broadcast(x, y).shape)
    return _bilinear(spec.terrain.heights, spec.size, x, y)


def slope_deg_at(spec: WorldSpec, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """Ground slope in degrees (bilinear between the samples' slopes). Accepts arrays."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if spec.terrain is None:
        return np.zeros(np.broadcast(x, y).shape)
    return _bilinear(spec.terrain.slope_deg, spec.size, x, y)
