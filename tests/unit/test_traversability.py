"""Slope fit and traversability on synthetic height data: planes sampled the way far lidar
rings sample them (few cells per window), with centroid jitter and height noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_agent.mapping.elevation import EDGE_X, EDGE_Y
from robot_agent.mapping.traversability import (
    NOT_TRAVERSABLE,
    TRAVERSABLE,
    edge_gradient,
    slope_deg,
    traversability,
)

RES = 0.1
K = 4  # slope_k: long edges between cells this far apart
FIT = dict(resolution=RES, half_window=2, min_edges=6, min_spread=1.5)


def long_edges(
    angle_deg: float,
    *,
    shape: tuple[int, int] = (80, 80),
    measured_share: float = 1.0,
    heading_rad: float = 0.3,
    noise_m: float = 0.005,
    seed: int = 0,
) -> tuple[np.ndarray, ...]:
    """(use, dz, sx, sy) of the long edges of a plane rising ``angle_deg`` towards
    ``heading_rad``, each cell measured (at a random centroid in it) with probability
    ``measured_share``: ground a few metres off is hit by one or two rings per cell."""
    rng = np.random.default_rng(seed)
    rows, cols = shape
    g = math.tan(math.radians(angle_deg)) * np.array([math.cos(heading_rad), math.sin(heading_rad)])
    measured = rng.random(shape) < measured_share
    yy, xx = np.mgrid[0:rows, 0:cols].astype(float)
    px = (xx + rng.random(shape)) * RES
    py = (yy + rng.random(shape)) * RES
    z = g[0] * px + g[1] * py + rng.normal(0.0, noise_m, shape)
    use = np.zeros((2, rows, cols), bool)
    dz, sx, sy = (np.zeros((2, rows, cols)) for _ in range(3))
    for k, (dr, dc) in ((EDGE_X, (0, K)), (EDGE_Y, (K, 0))):
        a = (slice(0, rows - dr), slice(0, cols - dc))
        b = (slice(dr, rows), slice(dc, cols))
        use[k][a] = measured[a] & measured[b]
        dz[k][a] = z[b] - z[a]
        sx[k][a] = px[b] - px[a]
        sy[k][a] = py[b] - py[a]
    return use, dz, sx, sy


def marked_share(angle_deg: float, **kwargs) -> tuple[float, float]:
    """(share of cells marked not traversable, share without a slope) over the interior."""
    use, dz, sx, sy = long_edges(angle_deg, **kwargs)
    gx, gy = edge_gradient(use, dz, sx, sy, **FIT)
    slope = slope_deg(gx, gy)
    free = np.zeros(slope.shape, np.int8)
    trav = traversability(free, slope, np.full(slope.shape, np.nan), max_slope_deg=20.0,
                          max_step_m=0.08)  # fmt: skip
    inner = (slice(10, -10), slice(10, -10))
    return float((trav[inner] == NOT_TRAVERSABLE).mean()), float(np.isnan(slope[inner]).mean())


@pytest.mark.parametrize("angle", [24.0, 28.0])
def test_sparsely_seen_steep_ramp_is_marked(angle: float) -> None:
    # One cell in five measured: the narrow window alone leaves most cells without a slope
    # (and a cell without one counted as traversable); the wider windows give them one
    marked, unfitted = marked_share(angle, measured_share=0.2)
    assert unfitted < 0.02
    assert marked > 0.95
    use, dz, sx, sy = long_edges(angle, measured_share=0.2)
    narrow = slope_deg(*edge_gradient(use, dz, sx, sy, **FIT, widen=()))
    assert np.isnan(narrow[10:-10, 10:-10]).mean() > 0.5  # the narrow window alone


@pytest.mark.parametrize("angle", [0.0, 10.0, 16.0])
def test_sparsely_seen_gentle_ramp_stays_traversable(angle: float) -> None:
    marked, unfitted = marked_share(angle, measured_share=0.2)
    assert unfitted < 0.02
    assert marked == 0.0


@pytest.mark.parametrize("angle", [0.0, 15.0, 25.0])
def test_widening_reads_the_slope_of_sparse_ground(angle: float) -> None:
    use, dz, sx, sy = long_edges(angle, measured_share=0.2, noise_m=0.0)
    slope = slope_deg(*edge_gradient(use, dz, sx, sy, **FIT))
    inner = slope[10:-10, 10:-10]
    assert np.nanmax(np.abs(inner - angle)) < 0.5


def test_dense_ground_keeps_the_narrow_fit() -> None:
    # Where the narrow window is accepted, the wider ones change nothing
    use, dz, sx, sy = long_edges(18.0, measured_share=1.0, noise_m=0.01)
    wide = edge_gradient(use, dz, sx, sy, **FIT)
    narrow = edge_gradient(use, dz, sx, sy, **FIT, widen=())
    inner = (slice(3, -7), slice(3, -7))
    assert np.isfinite(narrow[0][inner]).all()
    np.testing.assert_array_equal(wide[0][inner], narrow[0][inner])
    np.testing.assert_array_equal(wide[1][inner], narrow[1][inner])


def test_edges_along_one_ring_give_no_slope_at_any_width() -> None:
    # Measured rows 6 cells apart and only along x: no window knows the slope across them
    use, dz, sx, sy = long_edges(25.0, measured_share=1.0)
    rows = np.arange(use.shape[1]) % 6 == 0
    use[EDGE_Y] = False
    use[EDGE_X] &= rows[:, None]
    gx, gy = edge_gradient(use, dz, sx, sy, **FIT)
    assert np.isnan(gx).all() and np.isnan(gy).all()


def test_free_cell_without_slope_is_traversable_and_occupied_never() -> None:
    state = np.array([[0, 0, 1, -1]], np.int8)
    slope = np.array([[np.nan, 25.0, np.nan, 25.0]], np.float32)
    trav = traversability(state, slope, np.full(slope.shape, np.nan), max_slope_deg=20.0,
                          max_step_m=0.08)  # fmt: skip
    assert trav.tolist() == [[TRAVERSABLE, NOT_TRAVERSABLE, NOT_TRAVERSABLE, NOT_TRAVERSABLE]]
