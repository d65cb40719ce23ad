"""The simulation core (``world_server.sim.Sim``) stepped on its own, with no Zenoh: what it
senses, in which order its stages run, and that a run is reproducible from its seed."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from usar_swarm.base.config import Config, load_config
from usar_swarm.base.messages import Imu, Odom, Scan
from world_server.sim import Sim

STEPS = 200  # one sim second at the default 5 ms physics step


def small_config(**overrides: Any) -> Config:
    return load_config(
        overrides={
            "world.size_m": [8, 8],
            "world.obstacles.density": 0.04,
            "robots.count": 2,
            "run.seed": 3,
            "sensors.lidar.horizontal_resolution": 360,
            "sensors.lidar.backend": "bullet",
            "sensors.imu.enabled": True,
            **overrides,
        }
    )


class Recorder:
    """The sim's publish callable and laps clock: what it was handed, in order."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, str, Any]] = []
        self.laps: list[str] = []

    def publish(self, robot: str, topic: str, msg: Any) -> None:
        self.messages.append((robot, topic, msg))

    def lap(self, stage: str) -> None:
        self.laps.append(stage)

    def of(self, robot: str, topic: str) -> list[Any]:
        return [m for r, t, m in self.messages if r == robot and t == topic]


def run(cfg: Config, steps: int = STEPS) -> tuple[Sim, Recorder]:
    rec = Recorder()
    sim = Sim.from_config(cfg, publish=rec.publish, laps=rec)
    for name in sim.robots:
        sim.command(name, v=0.3, w=0.2, tick=0)
    for _ in range(steps):
        sim.step()
    return sim, rec


def test_one_second_gives_each_sensor_its_rate() -> None:
    cfg = small_config()
    sim, rec = run(cfg)
    try:
        assert sim.t == pytest.approx(1.0)
        for name in ("r1", "r2"):
            scans, odoms = rec.of(name, "scan"), rec.of(name, "odom")
            imus = rec.of(name, "imu")
            # Sweeps are stamped at their start: the tenth one ends with the second
            assert [m.stamp for m in scans] == pytest.approx([k / 10 for k in range(10)])
            # Odometry and IMU: at the first step, then every period up to the second
            for msgs, hz in ((odoms, cfg.sensors.odom.rate_hz), (imus, cfg.sensors.imu.rate_hz)):
                expected = [0.005] + [k / hz for k in range(1, round(hz) + 1)]
                assert [m.stamp for m in msgs] == pytest.approx(expected)
            assert all(isinstance(m, Scan) and m.robot == name for m in scans)
            assert [m.seq for m in odoms] == list(range(1, len(odoms) + 1))
            assert all(isinstance(m, Odom) and m.episode == 0 for m in odoms)
            assert all(isinstance(m, Imu) for m in imus)
            assert scans[0].ranges.shape == (cfg.sensors.lidar.rings, 360)
        assert sim.robots["r1"].commands == [(0.0, 0, 0.3, 0.2)]
    finally:
        sim.close()


def test_a_step_books_its_stages_in_order() -> None:
    cfg = small_config(**{"run.contact_every_steps": 1})
    sim, rec = run(cfg, steps=1)
    try:
        assert rec.laps == ["drive", "physics", "caster_sync", "lidar", "sensors", "contacts"]
    finally:
        sim.close()


def test_the_same_seed_senses_the_same_and_another_does_not() -> None:
    a, rec_a = run(small_config())
    b, rec_b = run(small_config())
    c, rec_c = run(small_config(**{"run.seed": 4}))
    try:
        ranges = [np.stack([m.ranges for m in r.of("r1", "scan")]) for r in (rec_a, rec_b, rec_c)]
        assert np.array_equal(ranges[0], ranges[1])
        assert a.robots["r1"].robot.pose() == b.robots["r1"].robot.pose()
        assert not np.array_equal(ranges[0], ranges[2])
    finally:
        for sim in (a, b, c):
            sim.close()


def test_place_robots_starts_an_episode_with_fresh_sensors() -> None:
    sim, rec = run(small_config())
    try:
        first = sim.robots["r1"]
        start = first.start
        sim.t = 0.0
        sim.place_robots([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], episode=1)
        fresh = sim.robots["r1"]
        assert fresh is not first and fresh.robot is first.robot
        assert (fresh.scan_seq, fresh.odom_seq, fresh.commands) == (0, 0, [])
        assert fresh.start != start and fresh.start[:2] == pytest.approx((0.0, 0.0), abs=1e-6)
        rec.messages.clear()
        for _ in range(20):
            sim.step()
        assert {m.episode for _, _, m in rec.messages} == {1}
    finally:
        sim.close()
