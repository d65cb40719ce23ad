"""The free-space fill between a coarse lidar's columns (robot_agent.mapping.gapfill)."""

from __future__ import annotations

import math

import numpy as np

from robot_agent.mapping.gapfill import gap_beams
from robot_agent.mapping.occupancy import FREE, UNKNOWN, OccupancyGrid
from robot_agent.mapping.synthetic import Box, Scene, room, scan
from usar_swarm.base.config.mapping import MappingConfig

ORIGIN = (-8.5, -8.5, 0.3)
BOUNDS = (-10.0, -10.0, 10.0, 10.0)


def _cluttered() -> Scene:
    rng = np.random.default_rng(3)
    boxes = list(room((20.0, 20.0)))
    for _ in range(25):
        c = rng.uniform(-9.0, 9.0, 2)
        s = rng.uniform(0.2, 1.0, 2)
        h = rng.uniform(0.3, 1.5)
        boxes.append(
            Box((c[0] - s[0] / 2, c[1] - s[1] / 2, 0.0), (c[0] + s[0] / 2, c[1] + s[1] / 2, h))
        )
    return Scene(boxes=tuple(boxes))


def _state(scene: Scene, columns: int, fill_deg: float, *, max_gap_deg: float = 2.0) -> np.ndarray:
    grid = OccupancyGrid(
        MappingConfig(bounds=BOUNDS, gap_fill_deg=fill_deg, gap_fill_max_deg=max_gap_deg)
    )
    pts, no_return = scan(scene, ORIGIN, columns=columns)
    grid.integrate(pts[~no_return], np.asarray(ORIGIN))
    return grid.state()


def _inside_boxes(scene: Scene, state_shape: tuple[int, int]) -> np.ndarray:
    """Cells whose centre lies in a box (walls included)."""
    rows, cols = state_shape
    y, x = np.mgrid[0:rows, 0:cols]
    cx, cy = BOUNDS[0] + (x + 0.5) * 0.1, BOUNDS[1] + (y + 0.5) * 0.1
    inside = np.zeros(state_shape, dtype=bool)
    for b in scene.boxes:
        inside |= (cx >= b.lo[0]) & (cx <= b.hi[0]) & (cy >= b.lo[1]) & (cy <= b.hi[1])
    return inside


def test_the_fill_clears_the_gaps_of_a_coarse_sweep_and_only_free_cells():
    scene = _cluttered()
    fine = _state(scene, 1800, 0.0)
    coarse = _state(scene, 450, 0.0)
    filled = _state(scene, 450, 0.2)
    known = lambda s: int((s != UNKNOWN).sum())  # noqa: E731
    # 450 columns leave unknown wedges beyond ~7 m; the fill recovers most of them
    lost = known(fine) - known(coarse)
    assert lost > 2000
    assert known(filled) - known(coarse) > 0.5 * lost
    # What the fill clears is what the fine sweep sees, and no more often inside an obstacle
    # than the real beams' free cells are (a cell whose centre is in a box can be crossed at
    # its corner, or under a low box's top); the occupied cells are the coarse sweep's
    inside = _inside_boxes(scene, filled.shape)
    new = (filled == FREE) & (coarse == UNKNOWN)
    assert (new & inside).sum() / new.sum() <= ((coarse == FREE) & inside).sum() / (
        coarse == FREE
    ).sum()
    assert not (new & (fine == UNKNOWN)).any()
    assert ((filled == 1) == (coarse == 1)).all()


def test_a_fine_sweep_has_no_gaps_to_fill():
    scene = _cluttered()
    assert (_state(scene, 1800, 0.2) == _state(scene, 1800, 0.0)).all()


def test_no_virtual_beam_passes_an_obstacle_hit_in_a_neighbouring_column():
    # A post 4 m ahead, wider than the column gap: the beams beside it run 15 m free, the
    # beams on it stop at 4 m, and nothing behind the post becomes free
    post = Box((-4.5 - 0.15, -8.5 - 0.15, 0.0), (-4.5 + 0.15, -8.5 + 0.15, 1.5))
    scene = Scene(boxes=(*room((20.0, 20.0)), post))
    filled = _state(scene, 450, 0.2)
    rows, cols = filled.shape
    y, x = np.mgrid[0:rows, 0:cols]
    cx, cy = BOUNDS[0] + (x + 0.5) * 0.1, BOUNDS[1] + (y + 0.5) * 0.1
    # The post's shadow: directions through its core, farther than its back face
    ang = np.arctan2(cy - ORIGIN[1], cx - ORIGIN[0])
    dist = np.hypot(cx - ORIGIN[0], cy - ORIGIN[1])
    shadow = (np.abs(ang) < math.atan2(0.1, 4.0)) & (dist > 4.3)
    assert shadow.sum() > 50
    assert (filled[shadow] == UNKNOWN).all()


def test_gaps_wider_than_the_limit_stay_unknown():
    scene = _cluttered()
    coarse = _state(scene, 450, 0.0)  # columns 0.8 degrees apart
    assert (_state(scene, 450, 0.2, max_gap_deg=0.5) == coarse).all()
    assert (_state(scene, 450, 0.2, max_gap_deg=1.0) != coarse).sum() > 1000


def test_virtual_beams_are_spaced_by_the_fill_step():
    # An empty room seen by 450 columns: three virtual beams in each 0.8-degree gap
    scene = Scene(boxes=room((20.0, 20.0)))
    pts, no_return = scan(scene, ORIGIN, columns=450)
    pts = pts[~no_return]
    cls = np.full(len(pts), 3, dtype=np.uint8)  # every point an obstacle hit: free up to it
    t_free = np.ones(len(pts))
    ends = gap_beams(
        pts, np.asarray(ORIGIN), cls, t_free, math.radians(0.2), math.radians(2.0), 0.05
    )
    assert len(ends) == 3 * 450
    step = np.diff(np.sort(np.arctan2(ends[:, 1] - ORIGIN[1], ends[:, 0] - ORIGIN[0])))
    assert np.isclose(np.median(step), math.radians(0.2), rtol=1e-6)
