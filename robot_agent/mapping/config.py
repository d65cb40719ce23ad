"""Mapping settings live in the shared config package (validated with the run config)."""

from usar_swarm.config.mapping import *  # noqa: F403
from usar_swarm.config.mapping import MappingConfig, world_bounds

__all__ = ["MappingConfig", "world_bounds"]
