"""Navigation cores (move_base-style): costmap, A* global planner, DWA local planner,
stuck detection and recovery, and the goal state machine that ties them together.

Everything here is pure code over numpy arrays; the robot-agent process feeds it the grid,
pose, scan and teammates each control tick and sends the returned velocity command.
"""

from robot_agent.nav.astar import AStarPlanner, PlanResult, astar_cells
from robot_agent.nav.costmap import (
    INSCRIBED,
    LETHAL,
    NO_INFORMATION,
    build_costmap,
    drop_lone_flags,
    lethal_mask,
)
from robot_agent.nav.dwa import DWAPlanner, DWAResult
from robot_agent.nav.navigator import (
    GoalResult,
    NavGrid,
    Navigator,
    NavState,
    NavStatus,
    NavTimes,
    Outcome,
)
from robot_agent.nav.recovery import RECOVERY_BEHAVIOURS, RecoveryManager, StuckDetector
from robot_agent.nav.social import GiveWay, TeamState
from usar_swarm.base.config.nav import NavConfig, RobotLimits

__all__ = [
    "INSCRIBED",
    "LETHAL",
    "NO_INFORMATION",
    "RECOVERY_BEHAVIOURS",
    "AStarPlanner",
    "DWAPlanner",
    "DWAResult",
    "GiveWay",
    "GoalResult",
    "NavConfig",
    "NavGrid",
    "NavState",
    "NavStatus",
    "NavTimes",
    "Outcome",
    "Navigator",
    "PlanResult",
    "RecoveryManager",
    "RobotLimits",
    "StuckDetector",
    "TeamState",
    "astar_cells",
    "build_costmap",
    "drop_lone_flags",
    "lethal_mask",
]
