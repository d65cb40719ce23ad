"""Start-up of an agent: its numba kernels compiled before it joins a world."""

from __future__ import annotations

import time

import numpy as np

from robot_agent.frontiers import FrontierExplorer
from robot_agent.mapping import OccupancyGrid
from robot_agent.mapping.synthetic import Box, Scene, room, scan
from robot_agent.nav import NavGrid, Navigator
from robot_agent.perception import mapping_config, scan_points
from robot_agent.slam.degeneracy import estimate_normals
from robot_agent.slam.deskew import deskew
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config import Config
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.config.nav import RobotLimits
from usar_swarm.base.messages import Scan


def warm_up_kernels(config: Config, model: RobotModelConfig) -> float:
    """Map a synthetic sweep of a small room, explore and plan in it once, and throw it all
    away; returns the CPU seconds it took.

    The numba kernels of the scan's points, the mapper, the explorer, the planner, the
    deskew and the degeneracy check compile on their first call (tens of seconds on a fresh
    install under load). Done here, before the agent joins its world, that is start-up time;
    left to the first scans of a lockstep run, it could outlast the world's wait for an
    answer and make the agent skip scans, so that the first run of a fresh install would
    differ from every later one.
    """
    c0 = time.process_time()
    cfg = mapping_config(config, model, 0.3).model_copy(
        update={"bounds": (-4.0, -4.0, 4.0, 4.0), "prior_map": None}
    )
    grid = OccupancyGrid(cfg)
    scene = Scene(boxes=(*room((6.0, 6.0)), Box((1.0, 1.0, 0.0), (1.5, 1.5, 1.0))))
    origin = (-1.0, -1.0, cfg.sensor_height_m)
    pts, no_return = scan(scene, origin, rings=16, columns=180)
    grid.integrate(pts[~no_return], np.asarray(origin))
    state, trav = grid.state(), grid.traversable()
    FrontierExplorer(config.agent.explore).select(
        0.0, origin[:2], state, trav, origin=grid.origin, resolution=grid.resolution
    )
    nav = Navigator(config.agent.nav, RobotLimits.from_model(model))
    nav.set_goal(1.5, -1.5)
    nav_grid = NavGrid(state, trav, grid.origin, grid.resolution, version=0)
    nav.step(0.0, np.array([origin[0], origin[1], 0.0]), (0.0, 0.0), nav_grid, None, None)
    estimate_normals(pts[:50], pts, k=10, max_planarity=0.05)  # the degeneracy check's kernel
    sweep = Scan(
        robot="warm-up", stamp=0.0, seq=0, ranges=np.ones((2, 3), np.float32),
        elevation=np.zeros(2, np.float32), azimuth=np.zeros(3, np.float32),
        col_time=np.zeros(3, np.float32), mount=[0.0] * 6, max_range=10.0,
    )  # fmt: skip
    received = decode(encode(sweep), Scan)  # the arrays as a received scan holds them
    scan_points(received if received is not None else sweep)  # the scan's points
    stamps = np.linspace(0.0, 0.1, len(pts))
    deskew(np.ascontiguousarray(pts), stamps, np.eye(4), 0.0, 100.0)  # the odometry's deskew
    return time.process_time() - c0
