"""Exploration settings live in the shared config package."""

from usar_swarm.config.explore import ExploreConfig

__all__ = ["ExploreConfig"]
