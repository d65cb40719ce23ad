"""Worlds: obstacle catalogue, generation, world files, start layouts, truth grid, scene."""

from world_server.world.catalog import CATALOG, ObstacleKind, get_kind
from world_server.world.generate import (
    describe_world,
    gap_m,
    generate_world,
    start_clear_radius_m,
    world_from_config,
)
from world_server.world.kinds import GENERATORS, WorldRequestError, get_generator
from world_server.world.layout import layout_centres, spec_centres, start_poses
from world_server.world.spec import Obstacle, Part, Terrain, WorldSpec
from world_server.world.terrain import height_at, slope_deg_at
from world_server.world.truth import TruthGrid, feature_masks, truth_grid

__all__ = [
    "CATALOG",
    "ObstacleKind",
    "get_kind",
    "generate_world",
    "describe_world",
    "GENERATORS",
    "get_generator",
    "WorldRequestError",
    "spec_centres",
    "world_from_config",
    "gap_m",
    "start_clear_radius_m",
    "layout_centres",
    "start_poses",
    "Obstacle",
    "Part",
    "Terrain",
    "WorldSpec",
    "height_at",
    "slope_deg_at",
    "TruthGrid",
    "truth_grid",
    "feature_masks",
]
