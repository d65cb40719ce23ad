"""A reactive wander on the lidar scan: drive toward open space, turn away from obstacles.

It stands in for exploration until navigation lands, but uses the real sensor and command
path: the near-horizontal rings of the VLP-16 scan in, velocity commands out.
"""

from __future__ import annotations

import numpy as np

from robot_agent.behaviours.base import Behaviour, BehaviourContext, Observation
from usar_swarm.base.config.models import RobotModelConfig, WanderConfig


class Wander(Behaviour):
    """Toward open space on the near-horizontal rings; ``seed`` drives the slow steering bias."""

    def __init__(self, *, cfg: WanderConfig, model: RobotModelConfig, seed: int) -> None:
        self.cfg = cfg
        self.model = model
        self.rng = np.random.default_rng(seed)
        self.bias = 0.0
        self.turning = 0.0  # committed turn direction while escaping

    @classmethod
    def from_context(cls, ctx: BehaviourContext) -> Wander:
        return cls(cfg=ctx.config.agent.wander, model=ctx.model, seed=ctx.seed)

    def _horizontal_ranges(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        scan = obs.scan
        assert scan is not None
        rings = np.argsort(np.abs(scan.elevation))[:2]  # the two rings nearest horizontal
        r = scan.ranges[rings].astype(np.float64)
        r[r <= 0] = scan.max_range  # no return: open space
        return scan.azimuth.astype(np.float64), r.min(axis=0)

    def step(self, obs: Observation) -> tuple[float, float]:
        if obs.scan is None:
            return 0.0, 0.0
        az, r = self._horizontal_ranges(obs)
        az = (az + np.pi) % (2 * np.pi) - np.pi
        half = np.radians(self.cfg.sector_deg) / 2
        lateral = np.abs(r * np.sin(az))
        corridor = (np.abs(az) < np.pi / 2) & (lateral < self.model.width_m / 2 + 0.15)
        ahead = np.min(r[corridor] * np.cos(az[corridor]), initial=np.inf)
        # Escape: too close ahead, turn in place toward the more open side until clear.
        if ahead < self.cfg.clearance_m:
            if self.turning == 0.0:
                left = np.mean(np.minimum(r[(az > 0) & (az < np.pi / 2)], 5.0))
                right = np.mean(np.minimum(r[(az < 0) & (az > -np.pi / 2)], 5.0))
                self.turning = 1.0 if left >= right else -1.0
            return 0.0, self.turning * self.cfg.turn_rate_rps
        self.turning = 0.0
        # Cruise: steer toward the most open direction in the forward sector, with a slow
        # random bias so that robots do not all follow the same walls.
        self.bias = 0.95 * self.bias + 0.05 * self.rng.normal(0.0, 0.6)
        front = np.abs(az) < half
        score = np.minimum(r[front], 6.0) - 0.8 * np.abs(az[front] - self.bias)
        target = az[front][int(np.argmax(score))]
        w = float(np.clip(1.5 * target, -self.cfg.turn_rate_rps, self.cfg.turn_rate_rps))
        v = self.cfg.speed_mps * float(np.clip((ahead - self.cfg.clearance_m) / 1.5, 0.2, 1.0))
        return v, w
