"""Worlds: obstacle catalogue, generation, world files, start layouts, truth grid, scene."""

from .catalog import CATALOG, ObstacleKind, get_kind
from .generate import gap_m, generate_world, start_clear_radius_m, world_from_config
from .layout import layout_centres, start_poses
from .spec import Obstacle, Part, Terrain, WorldSpec
from .terrain import height_at, slope_deg_at
from .truth import TruthGrid, truth_grid

__all__ = [
    "CATALOG",
    "ObstacleKind",
    "get_kind",
    "generate_world",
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
]
