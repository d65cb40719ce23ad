"""The RL trainer's rate: PettingZoo env episodes per hour and decisions per second.

The env (``usar_swarm.apps.policy.UsarParallelEnv``) runs a real world and its agents in
lockstep, every scan used; the policy is the built-in greedy choice, the first candidate of
every request (the candidates come best first). The first ``reset`` launches the processes and
is timed apart (``startup_s``); the measured window opens when it returns and ends with the
last episode, so every later reset is inside it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from usar_swarm.base.config.profiles import load_config_with_profile

REPO = Path(__file__).resolve().parents[2]
ENV_WORLDS = {
    "policy_20x20": REPO / "configs" / "policy_20x20.yaml",
    "building_30x30": REPO / "configs" / "building_30x30.yaml",
}


@dataclass
class EnvRun:
    """Episodes of one env: counts, sim and wall time of the measured window."""

    world: str
    profile: str
    robots: int
    episodes: int = 0
    decisions: int = 0
    steps: int = 0
    sim_s: float = 0.0  # simulated seconds summed over the episodes
    wall_s: float = 0.0  # the window: first episode's first step to the last episode's end
    startup_s: float = math.nan  # the first reset: launch and join
    reset_s: list[float] = field(default_factory=list)  # each later reset, in the window
    terminated: int = 0  # episodes that reached the coverage target (the others: truncated)

    @property
    def episodes_per_hour(self) -> float:
        return self.episodes / self.wall_s * 3600.0 if self.wall_s > 0 else math.nan

    @property
    def decisions_per_s(self) -> float:
        return self.decisions / self.wall_s if self.wall_s > 0 else math.nan


def env_throughput(
    world: str,
    *,
    episodes: int,
    out_dir: Path,
    profile: str = "training",
    robots: int = 3,
    max_episode_s: float = 300.0,
    seed: int = 1,
) -> EnvRun:
    """``episodes`` episodes of the env on ``world`` (a key of ``ENV_WORLDS``), each to the
    coverage target or ``max_episode_s`` of sim, always taking the first candidate."""
    from usar_swarm.apps.policy import UsarParallelEnv

    cfg = load_config_with_profile(
        ENV_WORLDS[world],
        profile=profile,
        overrides={
            "robots.count": robots,
            "run.mode": "lockstep",
            "run.seed": seed,
            "run.name": f"env-{world}",
            "run.out_dir": str(out_dir),
        },
    )
    res = EnvRun(world, profile, robots)
    env = UsarParallelEnv(cfg, max_episode_s=max_episode_s)
    try:
        t0 = time.monotonic()
        _, infos = env.reset()
        res.startup_s = time.monotonic() - t0
        window0 = time.monotonic()
        for k in range(episodes):
            if k:
                _, infos = env.reset()
                res.reset_s.append(env.reset_wall_s)
            terminated = False
            while env.agents:
                due = [a for a in env.agents if infos[a]["decision_due"]]
                _, _, terms, _, infos = env.step(dict.fromkeys(due, 0))
                res.decisions += len(due)
                res.steps += 1
                terminated = terminated or any(terms.values())
            res.episodes += 1
            res.terminated += terminated
            assert env.client is not None
            res.sim_s += env.client.sim_time
        res.wall_s = time.monotonic() - window0
    finally:
        env.close()
    return res
