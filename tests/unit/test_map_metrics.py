"""Map accuracy against the truth, with and without the one-cell tolerance."""

from __future__ import annotations

import numpy as np

from usar_swarm.base.metrics.maps import score_map


def _room() -> np.ndarray:
    truth = np.zeros((40, 40), bool)
    truth[10:20, 10:20] = True  # a 1 m box at 0.1 m cells
    return truth


def test_perfect_surface_map_scores_one() -> None:
    truth = _room()
    state = np.full(truth.shape, -1, np.int8)
    state[:] = 0
    state[truth] = -1  # the inside of the box is never seen
    state[10, 10:20] = state[19, 10:20] = 1
    state[10:20, 10] = state[10:20, 19] = 1
    score = score_map(state, truth, resolution=0.1)
    assert score.accuracy == 1.0 and score.accuracy_strict == 1.0
    assert score.occupied_precision == 1.0 and score.occupied_recall == 1.0


def test_one_cell_offset_is_tolerated_but_counted_strictly() -> None:
    truth = _room()
    state = np.zeros(truth.shape, np.int8)
    state[truth] = -1
    state[9, 10:20] = 1  # the face mapped one cell outside the footprint
    score = score_map(state, truth, resolution=0.1)
    assert score.occupied_precision == 1.0
    assert score.accuracy_strict < 1.0 and score.accuracy == 1.0


def test_phantom_obstacles_and_free_inside_walls_are_errors() -> None:
    truth = _room()
    state = np.zeros(truth.shape, np.int8)
    state[truth] = -1
    state[30:33, 30:33] = 1  # phantom: 9 cells far from any obstacle
    state[12:18, 12:18] = 0  # free deep inside the box: all 36 more than a cell from free
    score = score_map(state, truth, resolution=0.1)
    wrong = 9 + 36
    assert score.known_cells == int((state != -1).sum())
    assert np.isclose(score.accuracy, 1 - wrong / score.known_cells)
    assert score.occupied_precision == 0.0
