"""The fast frontier search against the reference it replaced (``frontier_reference``).

The explorer searches only the bounding box of the known cells grown by a margin, and its
Dijkstra kernel was rewritten for speed; neither may change a bit of what it decides. Fields,
anchors, clusters, goals, costs and gains are compared exactly on a recorded 30 x 30 m map,
the same map inside a mostly-unknown own-frame-sized grid, and random maps (open ground with
many equal-cost ties, known cells on the grid's border, no obstacles, nothing known).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robot_agent.frontiers import (
    ExploreConfig,
    FrontierExplorer,
    approach_field,
    cost_to_go,
    find_frontiers,
    passable_mask,
)
from robot_agent.frontiers.costfield import multi_source_dijkstra
from robot_agent.mapping.grid import FREE, cell_to_world
from tests.unit import frontier_reference as ref
from usar_swarm.base.images import read_pgm

RES = 0.1
U, F, X = -1, 0, 1
RECORDED = Path(__file__).parent / "data" / "building30_r1.pgm"  # a building_30x30 run's map
SET_FIELDS = (
    "labels", "cell_rc", "cell_xy", "cell_label", "size", "centroid_xy", "frontier_rc",
    "frontier_xy", "goal_rc", "goal_xy", "cost_m", "gain_m2",
)  # fmt: skip


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to the bit, dtype and shape included (nan equal to nan)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _recorded() -> tuple[np.ndarray, np.ndarray]:
    """(state, traversable) of a recorded map; some free cells flagged not traversable."""
    image = read_pgm(RECORDED)[::-1]
    state = np.full(image.shape, U, np.int8)
    state[image == 254], state[image == 0] = F, X
    rng = np.random.default_rng(0)
    trav = (state == F) & (rng.random(state.shape) > 0.02)
    return state, trav


def _own_frame(state: np.ndarray, trav: np.ndarray, n: int = 850) -> tuple:
    """The map inside an n x n unknown grid, off centre (an own-frame map), and its origin."""
    big, bt = np.full((n, n), U, np.int8), np.zeros((n, n), bool)
    r0, c0 = 300, 250
    big[r0 : r0 + state.shape[0], c0 : c0 + state.shape[1]] = state
    bt[r0 : r0 + state.shape[0], c0 : c0 + state.shape[1]] = trav
    return big, bt, (-15.0 - c0 * RES, -15.0 - r0 * RES)


def _random_map(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Blobs of free and unknown space with scattered obstacles, often open and tie-rich."""
    h, w = shape
    m = np.full(shape, U, np.int8)
    for _ in range(int(rng.integers(1, 6))):
        r, c = rng.integers(h), rng.integers(w)
        hr, hc = rng.integers(2, max(3, h // 2)), rng.integers(2, max(3, w // 2))
        m[max(r - hr, 0) : r + hr, max(c - hc, 0) : c + hc] = F
    m[(m == F) & (rng.random(shape) < rng.choice([0.0, 0.02, 0.1]))] = X
    if rng.random() < 0.5:  # a wall across
        m[rng.integers(h), :] = X
    return m


def _assert_set_equal(got, want: dict) -> None:
    for name in SET_FIELDS:
        assert _same(getattr(got, name), want[name]), name


def _check_select(state, trav, xy, cfg: ExploreConfig, origin) -> None:
    ex = FrontierExplorer(cfg)
    ex.select(0.0, xy, state, trav, origin=origin, resolution=RES)
    want = ref.frontier_set(state, trav, xy, cfg, origin=origin, resolution=RES)
    if want is None:
        assert ex.frontiers is None
        return
    _assert_set_equal(ex.frontiers, want)
    # A cost-to-go field given by the caller (whole-grid sized) is searched the same way
    passable = ref.passable_mask(state, trav, resolution=RES, robot_radius_m=0.5)
    start = (
        (int(want["cell_rc"][0, 0]), int(want["cell_rc"][0, 1])) if len(want["cell_rc"]) else (0, 0)
    )
    field = ref.cost_to_go(passable, start, resolution=RES, snap_radius_m=1.0)
    ex.select(1.0, xy, state, trav, field, origin=origin, resolution=RES)
    geo = {"origin": origin, "resolution": RES}
    _assert_set_equal(ex.frontiers, ref.find_frontiers(
        state, trav, field, max_extent_m=cfg.max_cluster_extent_m, min_cells=cfg.min_cluster_cells,
        approach_m=cfg.approach_m, gain_radius_m=cfg.gain_radius_m, **geo,
    ))  # fmt: skip


def _free_points(state: np.ndarray, origin, k: int, rng: np.random.Generator) -> np.ndarray:
    free = np.argwhere(state == FREE)
    rc = free[rng.choice(len(free), size=k, replace=False)]
    return cell_to_world(rc, origin=origin, resolution=RES)


def test_select_searches_a_recorded_map_as_before():
    state, trav = _recorded()
    origin = (-15.0, -15.0)
    rng = np.random.default_rng(1)
    for xy in _free_points(state, origin, 4, rng):
        _check_select(state, trav, xy, ExploreConfig(), origin)
    # A robot off the known map: no free cell within the snap radius
    _check_select(state, trav, (14.9, 14.9), ExploreConfig(), origin)


def test_select_searches_a_mostly_unknown_own_frame_map_as_before():
    state, trav = _recorded()
    big, bt, origin = _own_frame(state, trav)
    for xy in _free_points(big, origin, 2, np.random.default_rng(2)):
        _check_select(big, bt, xy, ExploreConfig(), origin)
        _check_select(big, bt, xy, ExploreConfig(gain_radius_m=4.0, approach_m=0.5), origin)


@pytest.mark.parametrize("seed", range(30))
def test_select_on_random_maps_equals_the_reference(seed: int):
    rng = np.random.default_rng(seed)
    shape = tuple(int(v) for v in rng.integers(8, 90, size=2))
    state = _random_map(rng, shape)
    trav = (state == F) & (rng.random(shape) > rng.choice([0.0, 0.05]))
    if rng.random() < 0.3:
        trav = None
    elif rng.random() < 0.3:  # a traversability layer (-1 unknown, 0 no, 1 yes), not a mask
        trav = np.where(state == U, -1, trav).astype(np.int8)
    cfg = ExploreConfig(
        robot_radius_m=float(rng.choice([0.0, 0.15, 0.33])),
        approach_m=float(rng.choice([0.0, 0.5, 1.0])),
        gain_radius_m=float(rng.choice([0.3, 2.5])),
        max_cluster_extent_m=float(rng.choice([0.5, 2.0])),
        start_snap_m=float(rng.choice([0.0, 1.0])),
    )
    origin = tuple(float(v) for v in rng.uniform(-5, 5, size=2))
    if (state == F).any():
        for xy in _free_points(state, origin, 2, rng):
            _check_select(state, trav, xy + rng.uniform(-0.3, 0.3, size=2), cfg, origin)
    _check_select(state, trav, (origin[0] + 0.05, origin[1] + 0.05), cfg, origin)


def test_nothing_known_and_nothing_free_give_no_frontiers_as_before():
    for m in (np.full((40, 50), U, np.int8), np.where(np.eye(40, 50) > 0, X, U).astype(np.int8)):
        _check_select(m, None, (1.0, 1.0), ExploreConfig(), (0.0, 0.0))


@pytest.mark.parametrize("seed", range(12))
def test_public_field_functions_equal_the_reference(seed: int):
    """passable_mask, cost_to_go, approach_field and find_frontiers on whole grids."""
    rng = np.random.default_rng(100 + seed)
    shape = tuple(int(v) for v in rng.integers(8, 70, size=2))
    state = _random_map(rng, shape)
    trav = (state == F) & (rng.random(shape) > 0.03)
    radius = float(rng.choice([0.0, 0.2, 0.33, 0.5]))
    p = passable_mask(state, trav, resolution=RES, robot_radius_m=radius)
    assert _same(p, ref.passable_mask(state, trav, resolution=RES, robot_radius_m=radius))
    start = (int(rng.integers(shape[0])), int(rng.integers(shape[1])))
    field = cost_to_go(p, start, resolution=RES, snap_radius_m=1.0)
    assert _same(field, ref.cost_to_go(p, start, resolution=RES, snap_radius_m=1.0))
    region = (state == F) & trav
    for targets in (None, region & (rng.random(shape) < 0.1)):
        got = approach_field(field, region, resolution=RES, max_m=0.7, targets=targets)
        want = ref.approach_field(field, region, resolution=RES, max_m=0.7, targets=targets)
        assert _same(got[0], want[0]) and _same(got[1], want[1])
    geo = {"origin": (0.3, -2.0), "resolution": RES}
    _assert_set_equal(
        find_frontiers(state, trav, field, **geo), ref.find_frontiers(state, trav, field, **geo)
    )


@pytest.mark.parametrize("seed", range(20))
def test_dijkstra_kernel_equals_the_reference_to_the_bit(seed: int):
    """Many sources with equal costs on open ground: ties everywhere, so a changed pop order
    or a differently rounded sum shows in the anchors or the distances."""
    rng = np.random.default_rng(200 + seed)
    rows, cols = (int(v) for v in rng.integers(3, 60, size=2))
    open_ = rng.random((rows, cols)) > rng.choice([0.0, 0.1, 0.35])
    n = int(rng.integers(1, 30 if seed % 3 else 300))  # many: a sort of more than a few
    src = np.column_stack([rng.integers(rows, size=n), rng.integers(cols, size=n)])
    cost = rng.choice([0.0, 0.0, 0.5, np.sqrt(2.0), 3.0], size=n)
    weight = None if seed % 2 else rng.choice([0.0, 0.25, 1.0, 0.1], size=(rows, cols))
    max_cost = float(rng.choice([np.inf, 5.0, 12.5]))
    got = multi_source_dijkstra(open_, src, source_cost=cost, step_weight=weight, max_cost=max_cost)
    want = ref.multi_source_dijkstra(
        open_, src, source_cost=cost, step_weight=weight, max_cost=max_cost
    )
    assert _same(got[0], want[0]) and _same(got[1], want[1])
    assert np.isfinite(got[0]).sum() > min(n, 2)


@pytest.mark.parametrize("seed", range(8))
def test_one_seed_dijkstra_settles_unsorted_to_the_bit(seed: int):
    """From one seed the bucket kernel skips its sort by (distance, index): on big open maps
    (many cells of one bucket, equal-cost ties everywhere), the recorded map and with a cost
    limit, distances and anchors still equal the heap reference's."""
    rng = np.random.default_rng(300 + seed)
    if seed == 0:
        state, trav = _recorded()
        open_ = passable_mask(state, trav, resolution=RES, robot_radius_m=0.3)
    else:
        rows, cols = (int(v) for v in rng.integers(80, 260, size=2))
        open_ = rng.random((rows, cols)) > rng.choice([0.0, 0.05, 0.3])
    free = np.argwhere(open_)
    src = free[rng.integers(len(free))][None]
    cost = np.array([rng.choice([0.0, 0.5, np.sqrt(2.0)])])
    max_cost = float(rng.choice([np.inf, 40.0]))
    got = multi_source_dijkstra(open_, src, source_cost=cost, max_cost=max_cost)
    want = ref.multi_source_dijkstra(open_, src, source_cost=cost, max_cost=max_cost)
    assert _same(got[0], want[0]) and _same(got[1], want[1])
    assert np.isfinite(got[0]).sum() > 500
