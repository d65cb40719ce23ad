"""The depth camera end to end without Zenoh: the world's sim publishes valid depth images at
their rate, and the agent's perception maps from them alone (mapping source ``camera``) while
KISS-ICP still localizes on the lidar."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from robot_agent.mapping.teammates import TeammateDiscs
from robot_agent.perception import Perception
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config import Config, load_config, robot_model
from usar_swarm.base.geometry import pose_matrix
from usar_swarm.base.messages import Depth, Odom, Scan
from world_server.sim import Sim


def camera_config(sources: list[str], **extra: object) -> Config:
    """One robot in a 10 x 10 m world with the depth camera at 2 Hz; ``extra`` adds dotted
    overrides."""
    return load_config(
        overrides={
            "world.size_m": [10, 10],
            "world.obstacles.density": 0.05,
            "robots.count": 1,
            "run.seed": 4,
            "run.physics_dt_s": 0.02,
            "sensors.lidar.horizontal_resolution": 450,
            "sensors.lidar.rate_hz": 5.0,
            "sensors.imu.enabled": False,
            "sensors.depth_camera.enabled": True,
            "sensors.depth_camera.rate_hz": 2.0,
            "agent.slam.scan_period_s": 0.2,
            "agent.mapping.sources": sources,
            **extra,
        }
    )


def drive(cfg: Config, seconds: float, w: float = 0.6) -> tuple[Sim, list[tuple[str, Any]]]:
    """r1 turning in place at ``w`` for ``seconds``; its messages in publishing order, each
    encoded and decoded as it would cross Zenoh."""
    out: list[tuple[str, Any]] = []
    types = {"scan": Scan, "odom": Odom, "camera/depth": Depth}

    def publish(robot: str, topic: str, msg: Any) -> None:
        if robot == "r1" and topic in types:
            back = decode(encode(msg), types[topic])
            assert back is not None, f"{topic} failed its own validation"
            out.append((topic, back))

    class NoLaps:
        def lap(self, stage: str) -> None:
            pass

    sim = Sim.from_config(cfg, publish=publish, laps=NoLaps())
    steps = round(seconds / cfg.run.physics_dt_s)
    for _ in range(steps):
        sim.command("r1", v=0.0, w=w, tick=0)
        sim.step()
    return sim, out


def perceive(
    cfg: Config,
    sim: Sim,
    messages: list[tuple[str, Any]],
    teammates: Callable[[float], TeammateDiscs | None] = lambda now: None,
) -> Perception:
    """r1's perception fed in order: odometry, then each scan, then the depth images that
    came with it (as the agent maps them after the tick's scan); ``teammates`` gives the
    discs the agent would pass at a stamp."""
    start = sim.robots["r1"].start
    per = Perception(cfg, robot_model(cfg), pose_matrix(*start))
    pending: list[Depth] = []
    for topic, msg in messages:
        if topic == "odom":
            per.add_odom(msg)
        elif topic == "camera/depth":
            pending.append(msg)
        elif topic == "scan":
            per.add_scan(msg, teammates(msg.stamp))
            for depth in pending:
                per.add_depth(depth, teammates(depth.stamp))
            pending.clear()
    return per


@pytest.fixture(scope="module")
def turned() -> tuple[Config, Sim, list[tuple[str, Any]]]:
    """Three seconds of a robot turning on the spot, with the seed profile's camera mapping."""
    cfg = camera_config(["camera"])
    sim, messages = drive(cfg, 3.0)
    sim.close()
    return cfg, sim, messages


def test_the_world_publishes_depth_images_at_their_rate(turned) -> None:
    cfg, _, messages = turned
    images = [m for t, m in messages if t == "camera/depth"]
    # At the first physics step, then every period (2 Hz) up to the end
    assert [m.stamp for m in images] == pytest.approx([0.02, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    assert [m.seq for m in images] == list(range(1, 8))
    first = images[0]
    assert first.depth.shape == (cfg.sensors.depth_camera.height, cfg.sensors.depth_camera.width)
    valid = first.depth[first.depth > 0]
    assert 0.5 < valid.size / first.depth.size  # the floor at least, seen from 0.2 m up
    assert valid.min() >= 0.3 and valid.max() <= 20.0
    assert first.mount[0] > 0.2  # the ZED2 sits at the front of the base


def test_camera_mapping_builds_the_grid_from_the_frustum_and_lidar_only_localizes(
    turned,
) -> None:
    cfg, sim, messages = turned
    camera = perceive(cfg, sim, messages)
    # Every image but the last, which came after the last scan
    assert camera.times.depth_images == 6 and camera.times.scans >= 10
    assert camera.last_result is not None and camera.last_result.status == "icp"
    assert camera.mapped is not None  # the local planner still gets the lidar's obstacles
    # The lidar alone on the same messages: 360 degrees out to 15 m
    lidar = perceive(camera_config(["lidar"]), sim, messages)
    assert lidar.times.depth_images == 0
    assert camera.grid is not None and lidar.grid is not None
    known_camera = int(camera.grid.known_mask().sum())
    known_lidar = int(lidar.grid.known_mask().sum())
    print(f"\nknown cells: camera {known_camera}, lidar {known_lidar}")
    assert 200 < known_camera < known_lidar
    # What the camera knows lies within its 5 m range limit of where the robot turned
    rows, cols = np.nonzero(camera.grid.known_mask())
    xy = camera.grid.cell_to_world(np.stack((rows, cols), axis=-1))
    x0, y0 = sim.robots["r1"].start[:2]
    assert np.hypot(xy[:, 0] - x0, xy[:, 1] - y0).max() < 5.0 + 0.5
