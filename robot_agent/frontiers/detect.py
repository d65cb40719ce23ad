"""Frontier detection, clustering, goal points and information gain, vectorized over the grid.

A frontier cell is a known-free, traversable cell 8-adjacent to an unknown cell (Yamauchi
1997). Frontier cells are grouped into 8-connected components, and a component longer than
``max_extent_m`` is cut into equal tiles, so that every cluster's goal is local: a 20 m frontier
along an open side would otherwise get one goal at its middle, far from most of it, and its
centroid would jump as it shrinks (one cause of explore_lite's flicker).

Each cluster gets a goal: among its cells that the robot can approach (within ``approach_m`` of
where its centre may go, measured through free space), the one nearest the centroid; the robot
drives to that cell's anchor, the nearest cell it can stand on. Gain is the unknown area within a
square of half-side ``gain_radius_m`` around the goal, from one integral image: an optimistic
estimate (walls are ignored) that is cheap enough to compute for every cluster every tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from robot_agent.frontiers.costfield import approach_anchors
from robot_agent.frontiers.window import Window
from robot_agent.mapping.grid import FREE, UNKNOWN, cell_to_world

_EIGHT = np.ones((3, 3), dtype=bool)


def frontier_mask(team_map: np.ndarray, traversable: np.ndarray | None = None) -> np.ndarray:
    """Free (and traversable) cells 8-adjacent to unknown ones. Outside the grid is not unknown,
    so the grid's border never makes a frontier."""
    free = team_map == FREE
    if traversable is not None:
        free &= traversable.astype(bool)
    return _frontier_cells(free, team_map)


def _frontier_cells(free: np.ndarray, team_map: np.ndarray) -> np.ndarray:
    # OpenCV's dilation (outside the image counts as nothing): 40x scipy's binary_dilation
    unknown = (team_map == UNKNOWN).view(np.uint8)
    near_unknown = cv2.dilate(unknown, _EIGHT.view(np.uint8)).view(bool)
    return free & near_unknown


def cluster_frontiers(
    mask: np.ndarray, *, max_extent_cells: float, min_cells: int = 1
) -> tuple[np.ndarray, int]:
    """Label frontier cells: 8-connected components, each cut into equal tiles no longer than
    ``max_extent_cells`` per axis; clusters smaller than ``min_cells`` are dropped.

    Returns (labels, count): labels is int32, 0 off the frontier, 1..count for the clusters.
    """
    comp, n = ndimage.label(mask, structure=_EIGHT)
    labels = np.zeros(mask.shape, dtype=np.int32)
    if n == 0:
        return labels, 0
    rr, cc = np.nonzero(comp)
    lab = comp[rr, cc] - 1
    # Bounding box of every component
    rmin = np.full(n, np.iinfo(np.int64).max)
    cmin = rmin.copy()
    rmax = np.full(n, -1)
    cmax = rmax.copy()
    np.minimum.at(rmin, lab, rr)
    np.minimum.at(cmin, lab, cc)
    np.maximum.at(rmax, lab, rr)
    np.maximum.at(cmax, lab, cc)
    # Equal tiles per axis, as few as keep each tile within the extent
    ext_r, ext_c = rmax - rmin + 1, cmax - cmin + 1
    n_r = np.maximum(np.ceil(ext_r / max_extent_cells), 1).astype(np.int64)
    n_c = np.maximum(np.ceil(ext_c / max_extent_cells), 1).astype(np.int64)
    tr = np.minimum(((rr - rmin[lab]) * n_r[lab]) // ext_r[lab], n_r[lab] - 1)
    tc = np.minimum(((cc - cmin[lab]) * n_c[lab]) // ext_c[lab], n_c[lab] - 1)
    offset = np.concatenate([[0], np.cumsum(n_r * n_c)[:-1]])
    chunk = offset[lab] + tr * n_c[lab] + tc
    # Compact ids and drop small clusters
    uniq, inv, counts = np.unique(chunk, return_inverse=True, return_counts=True)
    keep = counts >= min_cells
    new_id = np.cumsum(keep).astype(np.int32) * keep
    labels[rr, cc] = new_id[inv]
    return labels, int(keep.sum())


@dataclass(frozen=True)
class FrontierSet:
    """All frontier clusters of one map, as parallel arrays (K clusters, N frontier cells).

    ``cell_*`` describe every frontier cell, ``cell_label`` its cluster (0-based).
    ``goal_rc`` / ``goal_xy`` is where the robot should drive (-1 / nan when the cluster cannot
    be approached); ``frontier_rc`` is the cluster cell that goal looks at; ``cost_m`` is the
    cost-to-go at the goal (inf when unreachable); ``gain_m2`` the unknown area near the goal.
    """

    labels: np.ndarray
    cell_rc: np.ndarray
    cell_xy: np.ndarray
    cell_label: np.ndarray
    size: np.ndarray
    centroid_xy: np.ndarray
    frontier_rc: np.ndarray
    frontier_xy: np.ndarray
    goal_rc: np.ndarray
    goal_xy: np.ndarray
    cost_m: np.ndarray
    gain_m2: np.ndarray

    def __len__(self) -> int:
        return len(self.size)

    @property
    def reachable(self) -> np.ndarray:
        return np.isfinite(self.cost_m)


def unknown_gain(
    team_map: np.ndarray, rc: np.ndarray, *, radius_cells: int, resolution: float
) -> np.ndarray:
    """Unknown area (m^2) in the (2r+1)^2 square around each (row, col), by an integral image
    (OpenCV's: exact integer sums, a tenth of the time of two numpy cumsums)."""
    unknown = (team_map == UNKNOWN).view(np.uint8)
    h, w = unknown.shape
    integral = cv2.integral(unknown, sdepth=cv2.CV_32S).astype(np.int64)
    rc = np.asarray(rc, dtype=np.int64).reshape(-1, 2)
    r0 = np.clip(rc[:, 0] - radius_cells, 0, h)
    r1 = np.clip(rc[:, 0] + radius_cells + 1, 0, h)
    c0 = np.clip(rc[:, 1] - radius_cells, 0, w)
    c1 = np.clip(rc[:, 1] + radius_cells + 1, 0, w)
    count = integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0]
    return count * resolution**2


def search_margin(gain_radius_m: float, resolution: float) -> int:
    """Cells beyond the known ones that ``find_frontiers`` looks at: the gain square's
    half-side around a goal (a known cell), one for the frontier test, and one to spare."""
    return max(int(round(gain_radius_m / resolution)), 1) + 1


def find_frontiers(
    team_map: np.ndarray,
    traversable: np.ndarray | None,
    cost_m: np.ndarray,
    *,
    origin: tuple[float, float],
    resolution: float,
    max_extent_m: float = 2.0,
    min_cells: int = 3,
    approach_m: float = 1.0,
    gain_radius_m: float = 2.5,
    window: Window | None = None,
) -> FrontierSet:
    """Frontier clusters of ``team_map`` with goal points, path costs and gains.

    ``cost_m`` is a cost-to-go field in metres from the robot (inf where unreachable), e.g. from
    ``costfield.cost_to_go`` or the planner. The search runs on the known cells' bounding box
    grown by ``search_margin`` (see ``window``), with the same results as on the whole grid.
    Given a ``window`` (at least that box and margin), the three arrays are its cells only;
    what is returned is always in the whole grid's cells.
    """
    if window is None:
        window = Window.around_known(team_map, search_margin(gain_radius_m, resolution))
        team_map, cost_m = window.crop(team_map), window.crop(cost_m)
        traversable = None if traversable is None else window.crop(traversable)
    offset = window.offset

    # Detect and cluster
    region = team_map == FREE
    if traversable is not None:
        region &= traversable.astype(bool)
    mask = _frontier_cells(region, team_map)
    labels, k = cluster_frontiers(
        mask, max_extent_cells=max_extent_m / resolution, min_cells=min_cells
    )
    cell_win = np.argwhere(labels > 0)
    cell_label = labels[cell_win[:, 0], cell_win[:, 1]] - 1
    cell_rc = cell_win + offset
    cell_xy = cell_to_world(cell_rc, origin=origin, resolution=resolution).reshape(-1, 2)

    # Size and centroid
    size = np.bincount(cell_label, minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.stack(
            [np.bincount(cell_label, cell_xy[:, i], minlength=k) / size for i in (0, 1)], axis=-1
        ).reshape(k, 2)

    # Approachability of every frontier cell through free space
    cell_anchor = approach_anchors(
        cost_m, region, cell_win, resolution=resolution, max_m=approach_m, targets=mask
    )

    # Goal: the approachable cell nearest the centroid of its cluster
    d2 = ((cell_xy - centroid[cell_label]) ** 2).sum(axis=1) if k else np.zeros(0)
    d2 = np.where(cell_anchor >= 0, d2, np.inf)
    order = np.lexsort((d2, cell_label))
    _, first = np.unique(cell_label[order], return_index=True)
    best = order[first]
    frontier_rc = cell_rc[best].reshape(k, 2)
    ok = np.isfinite(d2[best])
    w = team_map.shape[1]
    best_anchor = cell_anchor[best]
    goal_win = np.where(ok[:, None], np.stack([best_anchor // w, best_anchor % w], -1), 0)
    goal_win = goal_win.reshape(k, 2)
    goal_rc = np.where(ok[:, None], goal_win + offset, -1)
    goal_xy = np.where(
        ok[:, None],
        cell_to_world(goal_rc, origin=origin, resolution=resolution).reshape(k, 2),
        np.nan,
    )
    cost = np.where(ok, cost_m[goal_win[:, 0], goal_win[:, 1]], np.inf)

    # Information gain around where the robot will stand
    gain = unknown_gain(
        team_map,
        np.where(ok[:, None], goal_win, cell_win[best].reshape(k, 2)),
        radius_cells=int(round(gain_radius_m / resolution)),
        resolution=resolution,
    )
    return FrontierSet(
        labels=window.paste(labels),
        cell_rc=cell_rc,
        cell_xy=cell_xy,
        cell_label=cell_label,
        size=size,
        centroid_xy=centroid,
        frontier_rc=frontier_rc,
        frontier_xy=cell_to_world(frontier_rc, origin=origin, resolution=resolution).reshape(k, 2),
        goal_rc=goal_rc,
        goal_xy=goal_xy,
        cost_m=cost,
        gain_m2=gain,
    )
