"""Coverage metric: reachable free area, coverage, per-robot shares, tracker, resampling."""

from __future__ import annotations

import numpy as np
import pytest

from usar_swarm.base.metrics.coverage import (
    CoverageTracker,
    coverage,
    known_on_grid,
    per_robot_coverage,
    reachable_free,
    resample_nearest,
)

RES = 0.1
ORIGIN = (-5.0, -5.0)
R = 0.33


def _reach(occ: np.ndarray, starts=((-3.0, -3.0),)) -> np.ndarray:
    return reachable_free(occ, None, starts, resolution=RES, origin=ORIGIN, robot_radius=R)


def test_closed_room_is_excluded_and_walls_never_count():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[60:62, 60:98] = occ[60:98, 60:62] = True  # closed room: rows/cols 62..97
    reach = _reach(occ)
    assert not reach[62:98, 62:98].any()
    assert not (reach & occ).any()
    # Everything else that is free is reachable, including the cells against the walls
    outside = ~occ
    outside[62:98, 62:98] = False
    np.testing.assert_array_equal(reach, outside)


def test_a_start_inside_the_room_reaches_only_the_room():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[60:62, 60:98] = occ[60:98, 60:62] = True
    reach = _reach(occ, starts=[(3.0, 3.0)])  # cell (80, 80)
    assert reach[62:98, 62:98].all() and reach.sum() == 36 * 36


def test_door_narrower_than_the_robot_keeps_the_room_out_wider_lets_it_in():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[60:62, 60:98] = occ[60:98, 60:62] = True
    narrow = occ.copy()
    narrow[60:62, 75:80] = False  # 0.5 m door, robot is 0.66 m wide
    wide = occ.copy()
    wide[60:62, 72:84] = False  # 1.2 m door
    assert not _reach(narrow)[70:90, 70:90].any()
    assert _reach(wide)[62:98, 62:98].all()


def test_untraversable_cells_are_not_reachable_free():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    trav = np.ones_like(occ)
    trav[:, 48:52] = False  # a steep ridge across the world
    reach = reachable_free(occ, trav, [(-3.0, 0.0)], resolution=RES, origin=ORIGIN, robot_radius=R)
    assert reach[:, 10:40].any() and not reach[:, 48:].any()


def test_start_off_the_grid_or_in_a_wall_is_an_error():
    occ = np.zeros((50, 50), bool)
    occ[:, 20:30] = True
    with pytest.raises(ValueError, match="outside the 50x50 truth grid"):
        reachable_free(occ, None, [(99.0, 0.0)], resolution=RES, origin=(0, 0), robot_radius=R)
    with pytest.raises(ValueError, match="no cell with robot clearance nearby"):
        reachable_free(occ, None, [(2.5, 2.5)], resolution=RES, origin=(0, 0), robot_radius=R)


def test_coverage_full_half_and_none():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    reach = _reach(occ)
    assert coverage(np.ones_like(reach), reach) == 1.0
    assert coverage(np.zeros_like(reach), reach) == 0.0
    half = np.zeros_like(reach)
    half[:, :50] = True
    assert coverage(half, reach) == pytest.approx(0.5, abs=0.01)
    with pytest.raises(ValueError, match="resample the robot maps"):
        coverage(half[:, :10], reach)


def test_per_robot_own_and_unique_shares():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    reach = _reach(occ)
    left = np.zeros_like(reach)
    left[:, :50] = True
    right = ~left
    shares = per_robot_coverage({"r1": left, "r2": right, "r3": left}, reach)
    assert shares["r2"]["own"] == pytest.approx(0.5, abs=0.01)
    assert shares["r2"]["unique"] == shares["r2"]["own"]
    assert shares["r1"]["unique"] == 0.0 and shares["r1"]["own"] == pytest.approx(0.5, abs=0.01)


def test_tracker_records_the_first_crossing_of_each_target():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    reach = _reach(occ)
    tracker = CoverageTracker(reach, targets=(0.5, 0.95))
    known = np.zeros_like(reach)
    values = []
    for step, cols in enumerate(range(0, 101, 10)):
        known[:, :cols] = True
        values.append(tracker.update(float(step), known))
    values = np.array(values)
    assert np.all(np.diff(values) >= 0) and values[-1] == 1.0
    assert tracker.time_to(0.95) == float(np.argmax(values >= 0.95))
    assert tracker.time_to(0.5) == float(np.argmax(values >= 0.5))
    assert tracker.time_to(0.5) < tracker.time_to(0.95)
    assert tracker.curve.shape == (11, 2)
    np.testing.assert_array_equal(tracker.curve[:, 1], values)
    with pytest.raises(ValueError, match="before the previous one"):
        tracker.update(3.0, known)


def test_tracker_without_crossing_reports_none():
    reach = np.ones((10, 10), bool)
    tracker = CoverageTracker(reach)
    tracker.update(0.0, np.zeros_like(reach))
    assert tracker.time_to(0.95) is None


def test_resample_coarser_robot_grid_onto_truth_grid():
    robot = np.full((10, 10), -1, np.int8)  # 0.2 m cells, origin (-1, -1)
    robot[5, 5] = 0  # world x, y in [0, 0.2)
    known = known_on_grid(
        robot,
        robot_origin=(-1.0, -1.0),
        robot_resolution=0.2,
        truth_shape=(20, 20),
        truth_origin=(0.0, 0.0),
        truth_resolution=0.1,
    )
    expected = np.zeros((20, 20), bool)
    expected[:2, :2] = True
    np.testing.assert_array_equal(known, expected)


def test_resample_finer_grid_and_fill_outside():
    src = np.arange(16, dtype=np.int16).reshape(4, 4)  # 0.05 m cells from (0, 0)
    out = resample_nearest(
        src,
        src_origin=(0.0, 0.0),
        src_resolution=0.05,
        dst_shape=(3, 3),
        dst_origin=(0.0, 0.0),
        dst_resolution=0.1,
        fill=-7,
    )
    # Destination centres at 0.05 and 0.15 m fall in source cells 1 and 3; 0.25 m is outside
    np.testing.assert_array_equal(out, [[5, 7, -7], [13, 15, -7], [-7, -7, -7]])


def test_dilation_back_does_not_leak_through_a_thin_wall():
    occ = np.zeros((100, 100), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[60, 60:98] = occ[60:98, 60] = True  # a room behind 0.1 m walls
    reach = _reach(occ)
    assert not reach[61:98, 61:98].any()
    assert reach[59, 10:50].all()  # the cells against the outside of the wall count
