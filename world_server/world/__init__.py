"""Worlds: obstacle catalogue, generation, world files, start layouts, truth grid, scene."""

from .catalog import CATALOG, ObstacleKind, get_kind
from .generate import (
    describe_world,
    gap_m,
    generate_world,
    start_clear_radius_m,
    world_from_config,
)
from .kinds import GENERATORS, WorldRequestError, get_generator
from .layout import layout_centres, spec_centres, start_poses
from .spec import Obstacle, Part, Terrain, WorldSpec
from .terrain import height_at, slope_deg_at
from .truth import TruthGrid, feature_masks, truth_grid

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
