"""Navigation settings live in the shared config package."""

from usar_swarm.config.nav import NavConfig, RecoveryName, RobotLimits

__all__ = ["NavConfig", "RecoveryName", "RobotLimits"]
