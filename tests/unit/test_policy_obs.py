"""Observation channels, candidate ranking and macro-action reward ingredients (policy_obs)."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.policy_obs import (
    CHANNELS,
    Lattice,
    MacroProgress,
    coarse_index,
    observation_channels,
    rank_candidates,
)

U, F, X = -1, 0, 1


def _index(lattice: Lattice, state: np.ndarray, origin=(-5.0, -5.0), res=0.1) -> np.ndarray:
    return coarse_index(lattice, src_shape=state.shape, src_origin=origin, src_resolution=res)


def test_lattice_covers_the_world_with_whole_cells():
    assert Lattice.for_world((20.0, 20.0), 1.0).shape == (20, 20)
    lat = Lattice.for_world((12.5, 8.0), 1.0)
    assert lat.shape == (8, 13) and lat.origin == (-6.25, -4.0)
    idx, inside = lat.cells_of(np.array([[-6.2, -3.9], [6.2, 3.9], [7.0, 0.0]]))
    assert inside.tolist() == [True, True, False]
    assert idx[0] == 0 and idx[1] == 8 * 13 - 1 and idx[2] == -1


def test_channels_explored_share_obstacles_robots_candidates():
    # 10 x 10 m map at 0.1 m; the left 3.5 m known free, one occupied cell at (x, y) = (1.05, 2.05)
    state = np.full((100, 100), U, np.int8)
    state[:, :35] = F
    state[70, 60] = X
    lat = Lattice.for_world((10.0, 10.0), 1.0)
    ch = observation_channels(
        state, lattice=lat, index=_index(lat, state),
        robots_xy=[(-4.5, -4.5), (30.0, 0.0)], candidates_xy=np.array([[0.5, 0.5]]),
    )  # fmt: skip
    assert ch.shape == (len(CHANNELS), 10, 10) and ch.dtype == np.uint8
    explored, obstacles, robots, cands = ch
    assert (explored[:, :3] == 255).all() and (explored[:, 4:6] == 0).all()
    assert (explored[:, 3] == 128).all()  # half of the column's cells known
    assert explored[7, 6] == 3  # the occupied cell is known: 1 of 100
    assert np.argwhere(obstacles).tolist() == [[7, 6]]
    assert np.argwhere(robots).tolist() == [[0, 0]]  # the point outside the world is dropped
    assert np.argwhere(cands).tolist() == [[5, 5]]


def test_channels_at_the_map_resolution_are_the_map():
    rng = np.random.default_rng(3)
    state = rng.integers(-1, 2, size=(40, 60)).astype(np.int8)
    lat = Lattice.for_world((6.0, 4.0), 0.1)
    ch = observation_channels(state, lattice=lat, index=_index(lat, state, (-3.0, -2.0)))
    np.testing.assert_array_equal(ch[0] == 255, state != U)
    np.testing.assert_array_equal(ch[1] == 255, state == X)


def test_rank_candidates_best_eligible_first_and_padded():
    goal_xy = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    gain = np.array([1.0, 2.0, 3.0, 4.0])
    cost = np.array([5.0, 6.0, 7.0, np.inf])
    utility = np.array([3.0, 9.0, 5.0, 100.0])
    eligible = np.isfinite(cost)
    rows, order = rank_candidates(goal_xy, gain, cost, utility, eligible, 4)
    assert order.tolist() == [1, 2, 0]
    assert rows.shape == (4, 4) and rows.dtype == np.float32
    np.testing.assert_allclose(rows[0], [1, 1, 2, 6])
    np.testing.assert_allclose(rows[3], 0)
    rows, order = rank_candidates(goal_xy, gain, cost, utility, eligible, 2)
    assert order.tolist() == [1, 2] and rows.shape == (2, 4)


def test_macro_progress_counts_new_reobserved_and_interaction():
    res = 0.5
    prog = MacroProgress(resolution=res, interaction_radius_m=2.0)
    known0 = np.zeros((10, 10), bool)
    known0[:, :5] = True
    lo = np.zeros((10, 10))
    prog.update(0.0, lo, (0.0, 0.0))
    prog.start(0.0, known0, (0.0, 0.0))
    # Tick 1: a scan updates 2 known cells and 3 unknown ones; a teammate 3 m away
    lo = lo.copy()
    lo[0, 0:2] += 0.4
    lo[0, 5:8] -= 0.4
    prog.update(1.0, lo, (3.0, 4.0), [3.0])
    # Tick 2: the same known cells again (counted once), teammate 1.5 m away for 1 s
    lo = lo.copy()
    lo[0, 0:2] += 0.4
    prog.update(2.0, lo, (3.0, 4.0), [1.5])
    own = known0.copy()
    own[0, 5:8] = True
    team = own.copy()
    team[9, 9] = True
    out = prog.take(2.0, own, team)
    assert out["new_m2"] == pytest.approx(3 * res**2)
    assert out["team_new_m2"] == pytest.approx(4 * res**2)
    assert out["reobserved_m2"] == pytest.approx(2 * res**2)
    assert out["min_teammate_m"] == pytest.approx(1.5)
    assert out["interaction_s"] == pytest.approx(1.0)
    assert out["elapsed_s"] == pytest.approx(2.0) and out["distance_m"] == pytest.approx(5.0)
    # A new macro action starts from nothing
    prog.start(2.0, team, (3.0, 4.0))
    out = prog.take(2.5, own, team)
    assert out["new_m2"] == 0 and out["reobserved_m2"] == 0 and out["min_teammate_m"] is None


def test_macro_progress_restarts_when_the_map_changes_shape():
    prog = MacroProgress(resolution=0.1, interaction_radius_m=1.0)
    prog.start(0.0, np.ones((4, 4), bool), (0.0, 0.0))
    prog.update(0.5, np.zeros((4, 4)), (0.0, 0.0))
    prog.update(1.0, np.ones((6, 6)), (0.0, 0.0))
    assert prog.geometry_resets == 1
    out = prog.take(1.0, np.ones((6, 6), bool), np.ones((6, 6), bool))
    assert out["new_m2"] == pytest.approx(36 * 0.01)


def test_the_optional_fifth_channel_marks_the_known_victims():
    state = np.full((100, 100), U, np.int8)
    lat = Lattice.for_world((10.0, 10.0), 1.0)
    four = observation_channels(state, lattice=lat, index=_index(lat, state))
    assert four.shape == (4, 10, 10)  # off: MADE-Net's channels only
    five = observation_channels(
        state, lattice=lat, index=_index(lat, state), victims_xy=[(2.5, -3.5), (20.0, 0.0)]
    )
    assert five.shape == (5, 10, 10)
    np.testing.assert_array_equal(five[:4], four)
    assert np.argwhere(five[4]).tolist() == [[1, 7]]  # the one inside the world
    none_known = observation_channels(state, lattice=lat, index=_index(lat, state), victims_xy=[])
    assert none_known.shape == (5, 10, 10) and not none_known[4].any()
