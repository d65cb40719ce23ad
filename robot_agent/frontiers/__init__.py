"""Built-in frontier exploration: frontier clusters, cost-to-go fields and goal selection."""

from robot_agent.frontiers.costfield import approach_field, cost_to_go, passable_mask
from robot_agent.frontiers.detect import (
    FrontierSet,
    cluster_frontiers,
    find_frontiers,
    frontier_mask,
    unknown_gain,
)
from robot_agent.frontiers.explorer import FrontierExplorer, Goal, Outcome
from usar_swarm.base.config.explore import ExploreConfig

__all__ = [
    "ExploreConfig",
    "FrontierExplorer",
    "FrontierSet",
    "Goal",
    "Outcome",
    "approach_field",
    "cluster_frontiers",
    "cost_to_go",
    "find_frontiers",
    "frontier_mask",
    "passable_mask",
    "unknown_gain",
]
