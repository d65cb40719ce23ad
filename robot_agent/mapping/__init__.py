"""Occupancy and traversability mapping from map-frame lidar scans (pure numpy / numba).

``OccupancyGrid.integrate(points_map, origin_map)`` per scan; ``state()``, ``traversable()``
and ``to_occupancy_values()`` for the rest of the agent; ``export`` writes map_server files.
"""

from robot_agent.mapping.grid import GridGeometry
from robot_agent.mapping.ground import PointClass
from robot_agent.mapping.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, ScanStats
from robot_agent.mapping.ros import RosOccupancyGrid
from usar_swarm.base.config.mapping import MappingConfig, world_bounds

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "GridGeometry",
    "MappingConfig",
    "OccupancyGrid",
    "PointClass",
    "RosOccupancyGrid",
    "ScanStats",
    "world_bounds",
]
