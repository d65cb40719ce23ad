"""Built-in frontier exploration: frontier clusters, cost-to-go fields and goal selection."""

from robot_agent.explore.config import ExploreConfig
from robot_agent.explore.costfield import approach_field, cost_to_go, passable_mask
from robot_agent.explore.explorer import FrontierExplorer, Goal, Outcome
from robot_agent.explore.frontier import (
    FrontierSet,
    cluster_frontiers,
    find_frontiers,
    frontier_mask,
    unknown_gain,
)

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
