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
    centre_heights,
    edge_gradient,
    edge_mask,
    edge_moments,
    slope_deg,
    step_onto,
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


def _scipy_fit(
    use: np.ndarray, dz: np.ndarray, sx: np.ndarray, sy: np.ndarray, halves: list[int], fit: dict
) -> tuple[np.ndarray, np.ndarray]:
    """The window fits written with scipy's box filter and numpy, whole arrays at a time: what
    the numba kernel must reproduce to the bit."""
    from scipy.ndimage import uniform_filter

    res = fit["resolution"]
    px = np.where(use, sx / res, 0.0)
    py = np.where(use, sy / res, 0.0)
    pz = np.where(use, dz, 0.0)
    pairs = ((px, px), (px, py), (py, py), (px, pz), (py, pz))
    moments = [use.sum(axis=0).astype(np.float64), *((a * b).sum(axis=0) for a, b in pairs)]
    out_x = np.full(moments[0].shape, np.nan)
    out_y = np.full(moments[0].shape, np.nan)
    todo = np.ones(moments[0].shape, dtype=bool)
    for half in halves:
        size = 2 * half + 1
        n, axx, axy, ayy, bx, by = (
            uniform_filter(m, size=size, mode="constant", cval=0.0) for m in moments
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            tr, det = axx + ayy, axx * ayy - axy * axy
            lam_min = 0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4 * det, 0.0))) / n
            ok = todo & (n * size * size >= fit["min_edges"] - 0.5) & (lam_min >= fit["min_spread"])
            out_x = np.where(ok, (ayy * bx - axy * by) / det / res, out_x)
            out_y = np.where(ok, (axx * by - axy * bx) / det / res, out_y)
        todo &= ~ok
    return out_x.astype(np.float32), out_y.astype(np.float32)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_window_fits_are_scipys_to_the_bit(dtype: type) -> None:
    """The compiled window fits give exactly what scipy's uniform_filter and numpy give, on
    random edges of every density, window and threshold (and windows wider than the array)."""
    rng = np.random.default_rng(11)
    for case in range(40):
        rows, cols = (int(v) for v in rng.integers(3, 60, 2))
        use = rng.random((2, rows, cols)) < rng.uniform(0.05, 0.9)
        dz, sx, sy = (
            (rng.normal(size=(2, rows, cols)) * s).astype(dtype) for s in (0.05, 0.3, 0.3)
        )
        fit = dict(
            resolution=RES,
            half_window=int(rng.integers(1, 4)),
            min_edges=int(rng.integers(1, 12)),
            min_spread=float(rng.choice([0.0, 0.5, 2.0])),
        )
        widen = (1.5, 2.0, 3.0, 4.0)
        halves = [fit["half_window"]] + [
            max(fit["half_window"], int(round(fit["half_window"] * f))) for f in widen
        ]
        halves = sorted(set(halves), key=halves.index)
        gx, gy = edge_gradient(use, dz, sx, sy, **fit, widen=widen)
        # edge_gradient works on the edges' bounding box grown by the widest window only
        rr, cc = np.nonzero(use.any(axis=0))
        h = max(halves)
        r0, r1 = max(rr.min() - h, 0), min(rr.max() + h + 1, rows)
        c0, c1 = max(cc.min() - h, 0), min(cc.max() + h + 1, cols)
        box = (slice(r0, r1), slice(c0, c1))
        want_x2, want_y2 = _scipy_fit(
            use[:, r0:r1, c0:c1], dz[:, r0:r1, c0:c1], sx[:, r0:r1, c0:c1],
            sy[:, r0:r1, c0:c1], halves, fit,
        )  # fmt: skip
        assert np.array_equal(gx[box], want_x2, equal_nan=True), f"case {case}: gx"
        assert np.array_equal(gy[box], want_y2, equal_nan=True), f"case {case}: gy"


def _numpy_step_onto(
    use: np.ndarray, dz: np.ndarray, sx: np.ndarray, sy: np.ndarray, gx: np.ndarray,
    gy: np.ndarray, res: float,
) -> np.ndarray:  # fmt: skip
    """``step_onto`` written with whole-array numpy operations, for the compiled one."""
    step = np.full(gx.shape, np.nan, dtype=np.float32)
    g_x, g_y = np.nan_to_num(gx), np.nan_to_num(gy)
    for k, (nx, ny) in ((EDGE_X, (res, 0.0)), (EDGE_Y, (0.0, res))):
        if k == EDGE_X:
            ex, ey = 0.5 * (g_x[:, :-1] + g_x[:, 1:]), 0.5 * (g_y[:, :-1] + g_y[:, 1:])
            sl_a, sl_b = (slice(None), slice(None, -1)), (slice(None), slice(1, None))
        else:
            ex, ey = 0.5 * (g_x[:-1, :] + g_x[1:, :]), 0.5 * (g_y[:-1, :] + g_y[1:, :])
            sl_a, sl_b = (slice(None, -1), slice(None)), (slice(1, None), slice(None))
        u = use[k][sl_a]
        d = dz[k][sl_a] - ex * (sx[k][sl_a] - nx) - ey * (sy[k][sl_a] - ny)
        step[sl_b] = np.fmax(step[sl_b], np.where(u, np.maximum(d, 0.0), np.nan).astype("f4"))
        step[sl_a] = np.fmax(step[sl_a], np.where(u, np.maximum(-d, 0.0), np.nan).astype("f4"))
    return step


def test_steps_are_numpys_to_the_bit() -> None:
    """The compiled step test gives the values numpy's whole-array form gives, with NaN and
    infinite gradients, NaN rises and float32 or float64 inputs (zeros may differ in sign)."""
    rng = np.random.default_rng(2)
    for case in range(60):
        rows, cols = (int(v) for v in rng.integers(1, 40, 2))
        dtype = np.float32 if case % 3 else np.float64
        use = rng.random((2, rows, cols)) < 0.5
        dz = (rng.normal(size=(2, rows, cols)) * 0.05).astype(dtype)
        dz[rng.random(dz.shape) < 0.05] = np.nan
        sx = (rng.normal(size=(2, rows, cols)) * 0.05 + RES).astype(dtype)
        sy = (rng.normal(size=(2, rows, cols)) * 0.05).astype(dtype)
        gx, gy = (
            (rng.normal(size=(rows, cols)) * 0.2).astype(np.float32),
            np.zeros((rows, cols), np.float32),
        )
        gx[rng.random(gx.shape) < 0.2] = np.nan
        gy[rng.random(gy.shape) < 0.1] = np.inf
        with np.errstate(over="ignore", invalid="ignore"):  # the infinite gradients
            want = _numpy_step_onto(use, dz, sx, sy, gx, gy, RES)
        got = step_onto(use, dz, sx, sy, gx, gy, resolution=RES)
        assert got.dtype == np.float32
        assert np.array_equal(got, want, equal_nan=True), f"case {case}"


def test_centre_heights_are_numpys_to_the_bit() -> None:
    """The compiled height correction gives numpy's whole-array values, on 1-D cell lists and
    2-D windows (a strided view too), with NaN and infinite gradients."""
    rng = np.random.default_rng(3)
    for case in range(40):
        shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40))) if case % 2 else (300,)
        elevation = rng.normal(size=shape).astype(np.float32)
        elevation[rng.random(shape) < 0.2] = np.nan
        frame = np.zeros(tuple(s + 4 for s in shape), np.float32)
        offset_x = frame[tuple(slice(2, 2 + s) for s in shape)]  # a view, as _derive passes
        offset_x[...] = rng.normal(size=shape) * 0.05
        offset_y = (rng.normal(size=shape) * 0.05).astype(np.float32)
        gx, gy = (rng.normal(size=(2, *shape)) * 0.3).astype(np.float32)
        gx[rng.random(shape) < 0.3] = np.nan
        gy[rng.random(shape) < 0.05] = np.inf
        with np.errstate(invalid="ignore", over="ignore"):
            corr = np.nan_to_num(gx) * offset_x + np.nan_to_num(gy) * offset_y
            want = (elevation - corr).astype(np.float32)
            got = centre_heights(elevation, offset_x, offset_y, gx, gy)
        assert got.dtype == np.float32
        assert np.array_equal(got, want, equal_nan=True), f"case {case}"


def test_fitting_some_cells_gives_the_whole_fits_there() -> None:
    """``edge_gradient(cells=...)`` fits only a block of cells (the derived layers' tiles), each
    to the bit what the fit of every cell gives it, and leaves the rest NaN."""
    rng = np.random.default_rng(5)
    for case in range(40):
        rows, cols = (int(v) for v in rng.integers(5, 70, 2))
        use = rng.random((2, rows, cols)) < rng.uniform(0.05, 0.9)
        if case % 4 == 0:  # edges in one corner only: a block may miss their box
            use[:, rows // 3 :, :] = False
        dz, sx, sy = (
            (rng.normal(size=(2, rows, cols)) * s).astype(np.float32) for s in (0.05, 0.3, 0.3)
        )
        fit = dict(FIT, min_edges=int(rng.integers(1, 8)), min_spread=float(rng.choice([0, 1.5])))
        whole_x, whole_y = edge_gradient(use, dz, sx, sy, **fit)
        r0, c0 = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        r1, c1 = int(rng.integers(r0 + 1, rows + 1)), int(rng.integers(c0 + 1, cols + 1))
        gx, gy = edge_gradient(use, dz, sx, sy, **fit, cells=(r0, r1, c0, c1))
        block = (slice(r0, r1), slice(c0, c1))
        assert np.array_equal(gx[block], whole_x[block], equal_nan=True), f"case {case}: gx"
        assert np.array_equal(gy[block], whole_y[block], equal_nan=True), f"case {case}: gy"
        outside = np.ones((rows, cols), bool)
        outside[block] = False
        assert np.isnan(gx[outside]).all() and np.isnan(gy[outside]).all(), f"case {case}"
    assert np.isfinite(whole_x).any()


def _numpy_edge_mask(edge_n: np.ndarray, blocked: np.ndarray, min_votes: int, k: int) -> np.ndarray:
    """``edge_mask`` written with whole-array numpy operations."""
    ok = edge_n >= max(min_votes, 1)
    ok[EDGE_X, :, :-k] &= ~blocked[:, :-k] & ~blocked[:, k:]
    ok[EDGE_X, :, -k:] = False
    ok[EDGE_Y, :-k, :] &= ~blocked[:-k, :] & ~blocked[k:, :]
    ok[EDGE_Y, -k:, :] = False
    return ok


def test_edge_mask_is_numpys() -> None:
    """The compiled edge mask equals the whole-array form, on window views of bigger arrays
    (as the derived layers pass them), for short and long edges and grids narrower than k."""
    rng = np.random.default_rng(6)
    for case in range(30):
        rows, cols = (int(v) for v in rng.integers(1, 50, 2))
        big_n = rng.integers(0, 4, (2, rows + 6, cols + 6)).astype(np.uint16)
        big_blocked = rng.random((rows + 6, cols + 6)) < 0.2
        edge_n, blocked = (
            big_n[:, 3 : 3 + rows, 2 : 2 + cols],
            big_blocked[3 : 3 + rows, 1 : 1 + cols],
        )
        votes, k = int(rng.integers(0, 3)), int(rng.choice([1, 4]))
        got = edge_mask(edge_n, blocked, min_votes=votes, k=k)
        assert got.dtype == bool
        assert np.array_equal(got, _numpy_edge_mask(edge_n, blocked, votes, k)), f"case {case}"


def test_slope_is_the_whole_array_formula() -> None:
    """``slope_deg`` (computed where a gradient exists) gives the whole-array formula's values,
    with one gradient NaN and the other not, infinities, and float32 or float64 gradients."""
    rng = np.random.default_rng(9)
    for case in range(20):
        dtype = np.float32 if case % 2 else np.float64
        gx, gy = (rng.normal(size=(2, 37, 53)) * 0.5).astype(dtype)
        gx[rng.random(gx.shape) < 0.6] = np.nan
        gy[rng.random(gy.shape) < 0.5] = np.nan
        gx[rng.random(gx.shape) < 0.02] = np.inf
        want = np.degrees(np.arctan(np.hypot(gx, gy))).astype(np.float32)
        got = slope_deg(gx, gy)
        assert got.dtype == np.float32 and np.array_equal(got, want, equal_nan=True), case


@pytest.mark.parametrize("dtypes", [("f4", "f4", "f4"), ("f8", "f8", "f8"), ("f4", "f8", "f4")])
def test_edge_moments_are_numpys_to_the_bit(dtypes: tuple[str, str, str]) -> None:
    """The compiled moments (edge count and offset products summed over both directions) are
    numpy's whole-array form to the bit, in numpy's dtypes, on window views with NaN offsets."""
    rng = np.random.default_rng(12)
    for case in range(30):
        rows, cols = (int(v) for v in rng.integers(1, 50, 2))
        use = (rng.random((2, rows + 3, cols + 4)) < rng.uniform(0.05, 0.9))[:, 1:-2, 2:-2]
        dz, sx, sy = (
            (rng.normal(size=(2, rows + 3, cols + 4)) * s).astype(t)[:, 2:-1, 1:-3]
            for s, t in zip((0.05, 0.3, 0.3), dtypes, strict=True)
        )
        sx[rng.random(sx.shape) < 0.05] = np.nan
        px, py = np.where(use, sx / RES, 0.0), np.where(use, sy / RES, 0.0)
        pz = np.where(use, dz, 0.0)
        pairs = ((px, px), (px, py), (py, py), (px, pz), (py, pz))
        want = [use.sum(axis=0).astype(np.float64), *((a * b).sum(axis=0) for a, b in pairs)]
        got = edge_moments(use, dz, sx, sy, resolution=RES)
        for m, (g, w) in enumerate(zip(got, want, strict=True)):
            assert g.dtype == w.dtype, f"case {case}: moment {m} dtype"
            assert np.array_equal(g.view(f"u{g.itemsize}"), w.view(f"u{w.itemsize}")), (
                f"case {case}: moment {m}"
            )
