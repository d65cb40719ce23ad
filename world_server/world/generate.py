"""World generation from a ``WorldConfig`` and a seed: the steps every kind shares.

``world.kind`` picks a generator from ``kinds.GENERATORS`` (scatter, building, rubble, plan).
Around it this module makes the empty walled world and its terrain, rests every obstacle on the
ground, checks that what the generator reached meets what the config asked for (a request it
cannot meet raises :class:`~world_server.world.kinds.WorldRequestError` naming the key), and
records in ``spec.info`` what was placed.

The terrain and the bodies draw from separate child streams of the seed, so changing the
terrain settings leaves the layout alone.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from usar_swarm.base.config.models import TeamConfig, WorldConfig
from world_server.world.footprint import all_footprints, hull_of, obstacle_footprints, rasterize
from world_server.world.kinds import Site, WorldRequestError, get_generator
from world_server.world.kinds.base import PASS_MARGIN_M
from world_server.world.layout import layout_centres, team_extent_m
from world_server.world.spec import Obstacle, WorldSpec
from world_server.world.terrain import generate_terrain, height_at, slope_deg_at
from world_server.world.victims import Victim, place_victims, victim_notes

__all__ = [
    "generate_world",
    "world_from_config",
    "height_at",
    "slope_deg_at",
    "gap_m",
    "start_clear_radius_m",
    "describe_world",
]

PLANNED_TEAM = 6  # start discs hold a team this large at the default spacing
COVER_RES_M = 0.05  # raster of the covered-floor share
BOUNDARY_WALLS = 4  # WorldSpec.empty's walls come first in spec.walls


def gap_m(cfg: WorldConfig, robot_radius_m: float) -> float:
    """Clearance kept between any two obstacles and between obstacles and walls."""
    return max(cfg.obstacles.min_gap_m, 2.0 * robot_radius_m + PASS_MARGIN_M)


def start_clear_radius_m(cfg: WorldConfig, robot_radius_m: float) -> float:
    """Radius of the obstacle-free disc at each layout centre.

    At least ``start_clearance_m``, and always enough for a team of ``PLANNED_TEAM`` robots at
    the default spacing plus one obstacle gap around them.
    """
    spacing = TeamConfig.model_fields["spacing_m"].default
    team = team_extent_m(PLANNED_TEAM, spacing=spacing, robot_radius_m=robot_radius_m)
    return max(cfg.obstacles.start_clearance_m, team + gap_m(cfg, robot_radius_m))


def generate_world(cfg: WorldConfig, *, seed: int, robot_radius_m: float) -> WorldSpec:
    """A world of ``cfg.kind`` for ``cfg``; the same seed gives the same world, bit for bit.

    Raises ``WorldRequestError`` (a ``ConfigError``) when a setting cannot be met."""
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    generator = get_generator(cfg.kind)
    generator.check(cfg, robot_radius_m=robot_radius_m)
    body_ss, terrain_ss, victim_ss = np.random.SeedSequence(seed).spawn(3)
    spec = WorldSpec.empty(
        generator.size(cfg),
        wall_height_m=cfg.wall_height_m,
        wall_thickness_m=cfg.wall_thickness_m,
    )
    spec.seed = int(seed)
    gap = gap_m(cfg, robot_radius_m)
    clear_r = start_clear_radius_m(cfg, robot_radius_m)
    centres = layout_centres(spec.size)

    # Terrain, level around the starts
    spec.terrain = generate_terrain(
        cfg.terrain,
        size=spec.size,
        wall_thickness_m=spec.wall_thickness_m,
        flat_discs=[(cx, cy, clear_r) for cx, cy in centres.values()],
        rng=np.random.default_rng(terrain_ss),
    )

    # The kind's walls and bodies (one connected free region)
    site = Site(
        cfg=cfg,
        spec=spec,
        rng=np.random.default_rng(body_ss),
        robot_radius_m=robot_radius_m,
        gap_m=gap,
        start_clear_radius_m=clear_r,
        centres=centres,
    )
    built = generator.build(site)
    spec.starts = built.centres

    # Rest each body on the lowest ground under it (it sinks into a slope, never floats)
    bodies = [*built.fixed, *(p.obstacle for p in built.placed)]
    for o in bodies:
        spec.obstacles.append(_rested(spec, o))

    # Honest requests: what was asked for, reached or refused
    for request in built.requests:
        request.check()

    # Victims last, on the finished floor, from their own stream
    victims = _add_victims(spec, cfg, victim_ss, robot_radius_m, clear_r, report=built.report)

    spec.info = {
        "kind": cfg.kind,
        "density_requested": float(cfg.obstacles.density if cfg.kind == "scatter" else 0.0),
        "density_achieved": float(built.report.get("density_achieved", 0.0)),
        "floor_covered_share": _covered_share(spec),
        "obstacles": len(spec.obstacles),
        "obstacles_dropped_for_connectivity": built.dropped_for_connectivity,
        "requests": [
            {"key": f"world.{r.key}", "requested": r.requested, "achieved": r.achieved}
            for r in built.requests
        ],
        cfg.kind: built.report,
        "gap_m": float(gap),
        "start_clear_radius_m": float(clear_r),
        "robot_radius_m": float(robot_radius_m),
        "max_slope_deg": 0.0 if spec.terrain is None else float(spec.terrain.slope_deg.max()),
        "config": cfg.model_dump(mode="json"),
    }
    if victims:
        spec.info["victims"] = victim_notes(victims)
    return spec


def _add_victims(
    spec: WorldSpec,
    cfg: WorldConfig,
    seq: np.random.SeedSequence,
    robot_radius_m: float,
    clear_r: float,
    *,
    report: dict,
) -> list[Victim]:
    """``world.victims.count`` victims rested on the ground and added to the obstacles;
    raises ``WorldRequestError`` when fewer fit."""
    want = cfg.victims.count
    if want == 0:
        return []
    spec.info[cfg.kind] = report  # the placer reads the building's rooms
    starts = spec.starts if spec.starts is not None else layout_centres(spec.size)
    victims = place_victims(
        spec,
        cfg.victims,
        np.random.default_rng(seq),
        robot_radius_m=robot_radius_m,
        keep_out=[(x, y, clear_r) for x, y in starts.values()],
    )
    if len(victims) < want:
        raise WorldRequestError(
            key="victims.count",
            requested=want,
            achievable=len(victims),
            detail="no more room away from the starts, the bodies and each other",
        )
    for v in victims:
        spec.obstacles.append(_rested(spec, v.body))
    return victims


def _rested(spec: WorldSpec, o: Obstacle) -> Obstacle:
    if spec.terrain is None:
        return o
    pts = np.vstack([hull_of(obstacle_footprints(o)), (o.x, o.y)])
    z = float(height_at(spec, pts[:, 0], pts[:, 1]).min())
    return Obstacle(o.kind, o.x, o.y, o.yaw, o.parts, z)


def _covered_share(spec: WorldSpec) -> float:
    """Share of the floor inside the boundary walls under interior walls or obstacles."""
    x0, y0, x1, y1 = spec.interior
    shape = (int(math.ceil((y1 - y0) / COVER_RES_M)), int(math.ceil((x1 - x0) / COVER_RES_M)))
    fps = all_footprints(spec)[BOUNDARY_WALLS:]
    grid = rasterize(fps, shape=shape, origin=(x0, y0), resolution=COVER_RES_M)
    return float(grid.mean())


def describe_world(spec: WorldSpec) -> str:
    """One line saying what a world holds, for a run's printout."""
    info = spec.info
    kind = info.get("kind", "scatter")
    rep = info.get(kind, {})
    w, h = spec.size
    head = f"world {kind} {w:g} x {h:g} m (seed {spec.seed})"
    if kind == "building":
        body = (
            f"{rep['rooms']} rooms ({rep['halls']} halls), {rep['corridors']} corridors, "
            f"{rep['doors']} doors ({rep['doors_closed']} closed), {rep['collapses']} "
            f"collapsed walls, {rep['clutter_pieces']} pieces of clutter"
        )
    elif kind == "rubble":
        body = f"{rep['pieces']} debris pieces, passages >= {rep['passage_width_m']:.2f} m"
    elif kind == "plan":
        body = (
            f"{rep['wall_boxes']} wall boxes from {Path(rep['source']).name}, "
            f"{rep['free_m2']:.0f} m^2 free ({rep['sealed_free_m2']:.1f} m^2 sealed off)"
        )
    else:
        body = f"{info.get('obstacles', len(spec.obstacles))} obstacles"
    victims = info.get("victims") or []
    tail = f"; {len(victims)} victims" if victims else ""
    return f"{head}: {body}; floor covered {info.get('floor_covered_share', 0.0):.1%}{tail}"


def world_from_config(cfg: WorldConfig, *, seed: int, robot_radius_m: float) -> WorldSpec:
    """The saved world ``cfg.file`` when set, else a generated one (``cfg.seed`` wins over
    ``seed``, which is normally the run seed)."""
    if cfg.file is not None:
        return WorldSpec.load(cfg.file)
    return generate_world(
        cfg, seed=seed if cfg.seed is None else cfg.seed, robot_radius_m=robot_radius_m
    )
