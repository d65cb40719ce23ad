"""Run configuration: typed models and the YAML loader."""

from usar_swarm.base.config.loader import (
    ConfigError,
    config_from_yaml_text,
    dump_config,
    load_config,
    robot_model,
)
from usar_swarm.base.config.models import Config, RobotModelConfig

__all__ = [
    "Config",
    "ConfigError",
    "RobotModelConfig",
    "config_from_yaml_text",
    "dump_config",
    "load_config",
    "robot_model",
]
