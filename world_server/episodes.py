"""Episodes of a run: which world each one gets, and the next world built before it is asked for.

A run is one or more episodes; a reset starts the next one in place. Episode 0 is the
config's world; a reset names a world seed or takes the next default one
(:func:`episode_world_seed`). :class:`Episodes` keeps the current episode's number and world
seed, the records of the episodes that ended, the reset counts, and a :class:`PlanPrefetch`
that generates the world the next reset most likely asks for while this episode runs, which
keeps a reset well under the time a world takes to generate.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from usar_swarm.base.config import Config, RobotModelConfig
from world_server.world import TruthGrid, WorldSpec, generate_world, start_poses, truth_grid


def episode_world_seed(base: int, episode: int) -> int:
    """The world seed of ``episode`` when a reset names none.

    Episode 0 is the config's world seed; later ones are drawn from (base, episode), so that
    parallel worlds (``run --worlds K`` gives world k the seed + k) never share a world the
    way consecutive seeds would (world 0's episode 1 would be world 1's episode 0).
    """
    if episode == 0:
        return int(base)
    state = np.random.SeedSequence([int(base), int(episode)]).generate_state(1, np.uint32)
    return int(state[0] & 0x7FFFFFFF)


@dataclass
class WorldPlan:
    """An episode's world, ready to load: the spec, its start layout and its coverage truth."""

    spec: WorldSpec
    seed: int
    poses: list[tuple[float, float, float]]
    cover: TruthGrid


def plan_world(config: Config, *, seed: int, model: RobotModelConfig) -> WorldPlan:
    """The world of an episode: generated from ``seed`` (or the world file), its starts and the
    truth lattice coverage is measured on. Pure computation: it may run in a thread."""
    if config.world.file is not None:
        spec = WorldSpec.load(config.world.file)
        seed = spec.seed if spec.seed is not None else config.world_seed
    else:
        spec = generate_world(config.world, seed=seed, robot_radius_m=model.radius_m)
    poses = start_poses(config.robots, spec, robot_radius_m=model.radius_m)
    cover = truth_grid(spec, resolution=config.agent.mapping.resolution_m, robot=model)
    return WorldPlan(spec, int(seed), poses, cover)


class PlanPrefetch:
    """Builds the next default episode's :class:`WorldPlan` in a background thread.

    World generation is rejection sampling in Python (0.5 to 2.5 s for 20 to 60 m worlds);
    done while the current episode runs, a reset only loads the result.
    """

    def __init__(self, seed: int, build: Callable[[int], WorldPlan]) -> None:
        self.seed = seed
        self._build = build
        self._plan: WorldPlan | None = None
        self._error: Exception | None = None
        self._thread = threading.Thread(target=self._run, name=f"prefetch-{seed}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._plan = self._build(self.seed)
        except Exception as exc:  # handed to the reset that takes the plan
            self._error = exc

    def take(self) -> WorldPlan:
        self._thread.join()
        if self._error is not None:
            raise self._error
        assert self._plan is not None
        return self._plan


class Episodes:
    """The current episode, the records of those that ended, and the next world's plan."""

    def __init__(self, config: Config, *, model: RobotModelConfig, first_world_seed: int) -> None:
        self.cfg = config
        self.model = model
        self.number = 0
        self.base_world_seed = config.world_seed
        self.world_seed = first_world_seed
        self.records: list[dict] = []
        self.resets: Counter[str] = Counter()
        self._prefetch: PlanPrefetch | None = None
        self._named_seed: int | None = None  # the seed the last reset asked for

    def plan(self, seed: int) -> WorldPlan:
        return plan_world(self.cfg, seed=seed, model=self.model)

    def take_plan(self, seed: int | None) -> WorldPlan:
        """The next episode's world: ``seed``'s, or the next default one; prefetched if it was
        guessed right."""
        self._named_seed = seed
        if seed is None:
            seed = episode_world_seed(self.base_world_seed, self.number + 1)
        prefetch, self._prefetch = self._prefetch, None
        if prefetch is not None and prefetch.seed == seed:
            return prefetch.take()
        return self.plan(seed)

    def start_prefetch(self) -> None:
        """Build the world the next reset most likely asks for while this episode runs: the
        next default one, or after a reset that named seed S, the world of S + 1 (clients that
        count their seeds up). Called after each reset only, never in the first episode: a run
        that resets once has shown it will reset again, one that never does pays nothing."""
        guess = (
            episode_world_seed(self.base_world_seed, self.number + 1)
            if self._named_seed is None
            else self._named_seed + 1
        )
        self._prefetch = PlanPrefetch(guess, self.plan)

    def advance(self, plan: WorldPlan) -> None:
        """The next episode begins, on ``plan``'s world."""
        self.number += 1
        self.world_seed = plan.seed

    def record(
        self, *, reason: str, sim_t: float, ticks: int, coverage: dict, wall_s: float
    ) -> dict:
        """The current episode's entry of ``summary.json``'s ``episodes`` (and its end event)."""
        return {
            "episode": self.number,
            "world_seed": self.world_seed,
            "sim_time_s": round(sim_t, 6),
            "ticks": ticks,
            "coverage": coverage["coverage"],
            "exploration_time_s": coverage["exploration_time_s"],
            "stop_reason": reason,
            "wall_time_s": round(wall_s, 3),
        }
