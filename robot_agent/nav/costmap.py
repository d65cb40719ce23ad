"""Inflated costmap from the tri-state occupancy grid, with costmap_2d's cost conventions.

Values (uint8), as in ROS costmap_2d so that pictures and tuning carry over:

* ``254`` LETHAL: an occupied cell, or a known cell the mapper marked not traversable (steep,
  rough); the robot's centre there means a collision.
* ``253`` INSCRIBED: the cell centre is within ``robot_radius`` of a lethal cell centre; for the
  circular footprint used here that is also certain collision.
* ``1..252``: ``252 * exp(-cost_scaling * (d - robot_radius))`` for
  ``robot_radius < d <= inflation_radius`` (truncated, as costmap_2d's ``computeCost``): a soft
  push away from obstacles that the global planner weighs against path length.
* ``0`` FREE.
* ``255`` NO_INFORMATION: unknown, when unknown cells may not be planned through. With
  ``unknown_cost`` set (move_base's ``allow_unknown``), an unknown cell instead costs
  ``max(unknown_cost, inflation cost)``. Unknown cells inside the inscribed radius become 253
  either way, as costmap_2d's inflation layer does.

Distances are between cell centres (``d`` in metres = cells * resolution), computed for the whole
grid at once with an exact Euclidean distance transform (OpenCV's ``DIST_MASK_PRECISE``), so a
600 x 600 grid costs a few milliseconds rather than a per-obstacle stamping loop.
"""

from __future__ import annotations

import cv2
import numpy as np

from robot_agent.mapping.grid import world_to_cell

FREE = 0
MAX_NON_OBSTACLE = 252
INSCRIBED = 253
LETHAL = 254
NO_INFORMATION = 255

UNKNOWN, FREE_STATE, OCCUPIED = -1, 0, 1


def lethal_mask(state: np.ndarray, traversable: np.ndarray) -> np.ndarray:
    """Cells that are obstacles: occupied, or known free-of-objects but not traversable.

    Unknown cells are never lethal, whatever their traversable flag: the mapper has no
    evidence about them, and treating them as walls would make exploration impossible.
    """
    return (state == OCCUPIED) | ((state == FREE_STATE) & ~traversable.astype(bool))


def drop_lone_flags(state: np.ndarray, traversable: np.ndarray) -> np.ndarray:
    """``traversable`` with every lone flag cleared: a free cell marked not traversable none of
    whose 8 neighbours is lethal (occupied or flagged) counts as traversable again.

    The mapper charges a step's rise to one cell, so a real step edge is a line of flagged
    cells and a steep patch an area; one flagged cell with nothing around it is a single bad
    measurement. Inflated by the robot radius it blocks a disc of a metre, enough to shut a
    doorway it lies in front of, for as long as the map keeps it (a robot that cannot plan
    through the doorway never gets near enough to measure the cell again).
    """
    trav = traversable.astype(bool)
    flagged = (state == FREE_STATE) & ~trav
    if not flagged.any():
        return trav
    lethal = ((state == OCCUPIED) | flagged).astype(np.uint8)
    around = cv2.filter2D(
        lethal, cv2.CV_16S, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT
    )
    lone = flagged & (around == 1)  # the cell itself is its window's only lethal cell
    return trav | lone


def obstacle_distance(lethal: np.ndarray, *, resolution: float) -> np.ndarray:
    """Distance (m, float32) from each cell centre to the nearest lethal cell centre.

    ``inf`` everywhere when there is no lethal cell.
    """
    if not lethal.any():
        return np.full(lethal.shape, np.inf, dtype=np.float32)
    src = np.ascontiguousarray(~lethal, dtype=np.uint8)
    dist = cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist * np.float32(resolution)


def build_costmap(
    state: np.ndarray,
    traversable: np.ndarray,
    *,
    resolution: float,
    robot_radius: float,
    inflation_radius: float,
    cost_scaling: float,
    unknown_cost: int | None,
    clearance: np.ndarray | None = None,
) -> np.ndarray:
    """uint8 cost grid (same shape as ``state``) with the conventions in the module docstring.

    ``state`` is int8 (-1 unknown, 0 free, 1 occupied), ``traversable`` bool; row is the y
    index and column the x index. ``unknown_cost=None`` leaves unknown cells at 255.
    ``clearance``, a float32 array of the grid's shape, is filled from the same distance
    transform with ``obstacle_distance`` of the lethal mask (m), to the bit.
    """
    if state.shape != traversable.shape:
        raise ValueError(f"state {state.shape} and traversable {traversable.shape} differ")
    if unknown_cost is not None and not 0 <= unknown_cost <= MAX_NON_OBSTACLE:
        raise ValueError(f"unknown_cost {unknown_cost} outside 0..{MAX_NON_OBSTACLE}")

    # Distance of every cell to the nearest obstacle, in cells (radii compared in cells with a
    # small tolerance, so that a radius of exactly 9 cells includes the cells 9 cells away)
    lethal = lethal_mask(state, traversable)
    dist = obstacle_distance(lethal, resolution=1.0)
    r_in = robot_radius / resolution + 1e-6
    r_out = inflation_radius / resolution + 1e-6
    if clearance is not None:
        # What a transform in metres gives: the cells times the float32 resolution
        np.multiply(dist, np.float32(resolution), out=clearance)

    # Exponential decay between the inscribed and the inflation radius
    cost = np.zeros(state.shape, dtype=np.uint8)
    band = (dist > r_in) & (dist <= r_out)
    excess = dist[band].astype(np.float64) * resolution - robot_radius
    cost[band] = (MAX_NON_OBSTACLE * np.exp(-cost_scaling * excess)).astype(np.uint8)

    # Unknown cells: no information, or a flat cost that inflation may raise
    unknown = state == UNKNOWN
    if unknown_cost is None:
        cost[unknown] = NO_INFORMATION
    else:
        cost[unknown] = np.maximum(cost[unknown], np.uint8(unknown_cost))

    # Inscribed and lethal cells override everything
    cost[dist <= r_in] = INSCRIBED
    cost[lethal] = LETHAL
    return cost


def stamp_discs(
    cost: np.ndarray,
    centres_xy: np.ndarray,
    *,
    radius: float,
    origin: tuple[float, float],
    resolution: float,
    value: int = INSCRIBED,
) -> np.ndarray:
    """A copy of ``cost`` with every cell whose centre lies within ``radius`` of a centre
    raised to ``value`` (default INSCRIBED: blocked for the global planner).

    For moving obstacles known by position only (teammates): stamped per tick on top of the
    cached static costmap, so that the global path goes round a teammate instead of leaving
    the local planner to squeeze past it.
    """
    out = cost.copy()
    rows, cols = cost.shape
    k = int(np.ceil(radius / resolution))
    for x, y in np.asarray(centres_xy, dtype=float).reshape(-1, 2):
        c = int(np.floor((x - origin[0]) / resolution))
        r = int(np.floor((y - origin[1]) / resolution))
        r0, r1, c0, c1 = max(r - k, 0), min(r + k + 1, rows), max(c - k, 0), min(c + k + 1, cols)
        if r0 >= r1 or c0 >= c1:
            continue
        yy = origin[1] + (np.arange(r0, r1) + 0.5) * resolution
        xx = origin[0] + (np.arange(c0, c1) + 0.5) * resolution
        inside = (yy[:, None] - y) ** 2 + (xx[None, :] - x) ** 2 <= radius**2
        block = out[r0:r1, c0:c1]
        block[inside] = np.maximum(block[inside], np.uint8(value))
    return out


def near_occupied(
    state: np.ndarray, xy: np.ndarray, *, origin: tuple[float, float], resolution: float
) -> np.ndarray:
    """[N] bool: the grid has an occupied cell at or next to (8-neighbourhood) each point
    (fixed structure the map holds)."""
    r, c = world_to_cell(np.reshape(xy, (-1, 2)), origin=origin, resolution=resolution).T
    rows, cols = state.shape
    out = np.zeros(len(r), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            rr, cc = r + dr, c + dc
            ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
            out[ok] |= state[rr[ok], cc[ok]] == OCCUPIED
    return out


def on_free_ground(
    state: np.ndarray,
    clearance: np.ndarray,
    xy: np.ndarray,
    *,
    origin: tuple[float, float],
    resolution: float,
    min_clear_m: float,
) -> np.ndarray:
    """[N] bool: each point lies in a cell the grid holds as free, at least ``min_clear_m``
    from the nearest lethal cell (``clearance``: ``obstacle_distance`` of the lethal mask).

    An obstacle point there is something the map has seen the place empty of, which may be
    moving (a teammate). New structure at the map's edge lies in unknown cells; a wall's or a
    cabinet's points land up to a cell or two in front of the cells the map holds for it
    (grazing rays, the grid's refresh lag): neither counts."""
    r, c = world_to_cell(np.reshape(xy, (-1, 2)), origin=origin, resolution=resolution).T
    rows, cols = state.shape
    ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    out = np.zeros(len(r), dtype=bool)
    out[ok] = (state[r[ok], c[ok]] == FREE_STATE) & (clearance[r[ok], c[ok]] >= min_clear_m)
    return out
