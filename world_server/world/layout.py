"""Start layouts: where a team begins (bottom-left corner, top-right corner, middle, explicit).

Each layout has a centre (``layout_centres``) that generation keeps free of obstacles, so one
world serves every layout. Robots fill the points of a square lattice with ``spacing_m`` nearest
to the centre, skipping points too close to walls or obstacles, which gives a compact block for
small teams and still works for large ones. Robots face into the world.
"""

from __future__ import annotations

import math

import numpy as np

from usar_swarm.base.config.loader import ConfigError
from usar_swarm.base.config.models import TeamConfig
from world_server.world.footprint import (
    Footprint,
    all_footprints,
    obstacle_footprints,
    wall_footprints,
)
from world_server.world.spec import WorldSpec

CORNER_INSET_M = 2.5  # corner centres sit this far from the world's edges (walls included)
SPAWN_MARGIN_M = 0.1  # extra clearance between a robot's circle and anything else
ROBOT_GAP_M = 0.1  # extra clearance between two robots' circles


def layout_centres(
    size: tuple[float, float], *, inset_m: float = CORNER_INSET_M
) -> dict[str, tuple[float, float]]:
    """Centre of each named layout for a world of ``size`` (W, H)."""
    w, h = float(size[0]), float(size[1])
    ix, iy = min(inset_m, w / 4), min(inset_m, h / 4)
    return {
        "bottom_left": (-w / 2 + ix, -h / 2 + iy),
        "top_right": (w / 2 - ix, h / 2 - iy),
        "middle": (0.0, 0.0),
    }


def spec_centres(spec: WorldSpec) -> dict[str, tuple[float, float]]:
    """The layout centres of a world: its own (a floor plan moves them into the rooms) or the
    defaults for its size."""
    return dict(spec.starts) if spec.starts is not None else layout_centres(spec.size)


def _layout_yaw(name: str, centre: tuple[float, float]) -> float:
    """Heading into the world: corners face the middle, the middle faces +x."""
    if name == "middle":
        return 0.0
    return math.atan2(-centre[1], -centre[0])


def lattice_offsets(count: int, *, spacing: float, tie_dir: tuple[float, float]) -> np.ndarray:
    """Lattice offsets [k, 2] sorted nearest first; ``k`` covers ``count`` with room to skip.

    Ties in distance prefer ``tie_dir`` (into the world), then angle, so the order is fixed.
    """
    half = int(math.ceil(math.sqrt(count))) + 3
    i, j = np.meshgrid(np.arange(-half, half + 1), np.arange(-half, half + 1))
    off = np.stack([i.ravel(), j.ravel()], axis=1).astype(float) * spacing
    dist = np.round(np.hypot(off[:, 0], off[:, 1]) / spacing, 6)
    along = np.round(off @ np.asarray(tie_dir, float) / spacing, 6)
    ang = np.round(np.arctan2(off[:, 1], off[:, 0]), 6)
    order = np.lexsort((ang, -along, dist))
    return off[order]


def team_extent_m(count: int, *, spacing: float, robot_radius_m: float) -> float:
    """Radius of the disc that holds ``count`` robots in an unobstructed lattice layout."""
    off = lattice_offsets(count, spacing=spacing, tie_dir=(1.0, 0.0))[:count]
    return float(np.hypot(off[:, 0], off[:, 1]).max()) + robot_radius_m


def _clearance(
    spec: WorldSpec, footprints: list[Footprint], x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Distance from each point to the nearest wall or obstacle part (negative outside)."""
    x0, y0, x1, y1 = spec.interior
    d = np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))
    for f in footprints:
        d = np.minimum(d, f.signed_distance(x, y))
    return d


def _nearest_body(spec: WorldSpec, x: float, y: float) -> str:
    """Name of the wall or obstacle nearest a point, for error messages."""
    labelled = [(f, "a wall") for f in wall_footprints(spec)]
    for k, o in enumerate(spec.obstacles):
        labelled += [(f, f"obstacle {k} ({o.kind})") for f in obstacle_footprints(o)]
    x0, y0, x1, y1 = spec.interior
    best, name = min(x - x0, x1 - x, y - y0, y1 - y), "a wall"
    for f, label in labelled:
        d = float(f.signed_distance(np.array(x), np.array(y)))
        if d < best:
            best, name = d, label
    return name


def _explicit(
    team: TeamConfig, spec: WorldSpec, robot_radius_m: float, footprints: list[Footprint]
) -> list[tuple[float, float, float]]:
    names = team.robot_names()
    poses = [(float(x), float(y), float(yaw)) for x, y, yaw in team.poses[: team.count]]
    xy = np.array([(p[0], p[1]) for p in poses])
    clear = _clearance(spec, footprints, xy[:, 0], xy[:, 1])
    for k, (x, y, _) in enumerate(poses):
        if clear[k] < robot_radius_m:
            raise ConfigError(
                f"robots.poses: robot {names[k]!r} at ({x:.2f}, {y:.2f}) collides with "
                f"{_nearest_body(spec, x, y)}: clearance {clear[k]:.2f} m < robot radius "
                f"{robot_radius_m:.2f} m"
            )
        for m in range(k):
            d = math.hypot(x - poses[m][0], y - poses[m][1])
            if d < 2 * robot_radius_m:
                raise ConfigError(
                    f"robots.poses: robot {names[k]!r} at ({x:.2f}, {y:.2f}) collides with robot "
                    f"{names[m]!r}: {d:.2f} m apart < {2 * robot_radius_m:.2f} m"
                )
    return poses


def start_poses(
    team: TeamConfig, spec: WorldSpec, *, robot_radius_m: float
) -> list[tuple[float, float, float]]:
    """(x, y, yaw) for each robot of ``team`` in ``spec``, collision-free, in name order.

    A team the world cannot hold raises ``ConfigError`` naming ``robots.count`` or
    ``robots.poses``."""
    footprints = all_footprints(spec)
    if team.start == "explicit":
        return _explicit(team, spec, robot_radius_m, footprints)

    # Lattice around the layout centre, nearest first
    centre = spec_centres(spec)[team.start]
    yaw = _layout_yaw(team.start, centre)
    tie = (
        (-math.sin(yaw), math.cos(yaw))
        if team.start == "middle"
        else (math.cos(yaw), math.sin(yaw))
    )
    spacing = max(team.spacing_m, 2 * robot_radius_m + ROBOT_GAP_M)
    need = robot_radius_m + SPAWN_MARGIN_M
    chosen: list[tuple[float, float]] = []
    grow = 0
    while len(chosen) < team.count:
        # Keep the lattice points with room for a robot; widen the search if too few
        off = lattice_offsets(team.count + grow, spacing=spacing, tie_dir=tie)
        px, py = centre[0] + off[:, 0], centre[1] + off[:, 1]
        ok = _clearance(spec, footprints, px, py) >= need
        chosen = [(float(a), float(b)) for a, b in zip(px[ok], py[ok], strict=True)]
        chosen = chosen[: team.count]
        if len(chosen) < team.count:
            if grow > 64 * team.count:
                raise ConfigError(
                    f"robots.count: no room for {team.count} robots near the {team.start!r} "
                    f"start at ({centre[0]:.1f}, {centre[1]:.1f}); found {len(chosen)}"
                )
            grow = 2 * grow + 8
    return [(x, y, float(yaw)) for x, y in chosen]
