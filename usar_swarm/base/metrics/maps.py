"""Map accuracy against ground truth (pure numpy/scipy).

A lidar sees an obstacle's surface, and a surface seldom runs through cell centres, so the cell
a wall point lands in may lie just outside the obstacle's rasterized footprint. Comparisons
therefore allow ``tolerance_cells`` (one cell by default, as map-evaluation studies do); the
strict figure is reported beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

UNKNOWN, FREE, OCCUPIED = -1, 0, 1


@dataclass
class MapScore:
    accuracy: float
    accuracy_strict: float
    occupied_precision: float
    occupied_recall: float
    known_cells: int
    known_area_m2: float

    def as_dict(self) -> dict[str, float]:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _share(num: int, den: int) -> float:
    return float(num) / den if den else float("nan")


def score_map(
    state: np.ndarray, truth_occupied: np.ndarray, *, resolution: float, tolerance_cells: int = 1
) -> MapScore:
    """Compare a tri-state map with the truth occupancy on the same lattice.

    - accuracy: share of known cells whose state matches the truth (occupied within the
      tolerance of a truth-occupied cell; free where the truth is free, or on a footprint edge
      within the tolerance of truth-free space);
    - occupied precision: share of occupied cells near a truth-occupied cell;
    - occupied recall: share of truth surface cells (occupied cells touching truth-free space)
      in the observed area that have an occupied cell within the tolerance.
    """
    if state.shape != truth_occupied.shape:
        raise ValueError(f"map {state.shape} and truth {truth_occupied.shape} differ in shape")
    truth_occ = truth_occupied.astype(bool)
    truth_free = ~truth_occ
    k = 2 * tolerance_cells + 1
    near_occ = ndimage.maximum_filter(truth_occ, size=k)
    near_free = ndimage.maximum_filter(truth_free, size=k)
    occ = state == OCCUPIED
    free = state == FREE
    known = occ | free

    occ_ok = occ & near_occ
    free_ok = free & near_free
    strict_ok = (occ & truth_occ) | (free & truth_free)
    surface = truth_occ & ndimage.binary_dilation(truth_free, structure=np.ones((3, 3)))
    observed = ndimage.maximum_filter(known, size=k)
    seen_surface = surface & observed
    recalled = seen_surface & ndimage.maximum_filter(occ, size=k)
    n_known = int(known.sum())
    return MapScore(
        accuracy=_share(int(occ_ok.sum() + free_ok.sum()), n_known),
        accuracy_strict=_share(int(strict_ok.sum()), n_known),
        occupied_precision=_share(int(occ_ok.sum()), int(occ.sum())),
        occupied_recall=_share(int(recalled.sum()), int(seen_surface.sum())),
        known_cells=n_known,
        known_area_m2=round(n_known * resolution**2, 3),
    )
