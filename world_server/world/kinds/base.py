"""The interface every world kind implements, and the honest-request check they share.

A generator gets a :class:`Site` (the walled, terrained, still empty world plus the seeded
stream and the robot's size) and fills in walls and obstacles. It never touches PyBullet: the
world it returns is a :class:`~world_server.world.spec.WorldSpec` of primitives that the scene
builder turns into bodies, so generation unit-tests fast.

What a generator could not do is never silent. It returns :class:`Request` records (config key,
requested value, value reached); a request missed by more than its tolerance raises
:class:`WorldRequestError`, a :class:`~usar_swarm.base.config.ConfigError` the CLI reports
with exit code 2 before any process starts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from usar_swarm.base.config import ConfigError
from usar_swarm.base.config.models import WorldConfig
from world_server.world.placement import Placed
from world_server.world.spec import Obstacle, WorldSpec

PASS_MARGIN_M = 0.1  # a passage is the robot's diameter plus this


class WorldRequestError(ConfigError):
    """A world setting the generator cannot meet: names the key, the requested and the
    achievable value."""

    def __init__(self, *, key: str, requested: float, achievable: float, detail: str = ""):
        self.key, self.requested, self.achievable = key, float(requested), float(achievable)
        tail = f" ({detail})" if detail else ""
        super().__init__(
            f"world.{key}: requested {requested:.3g}, achievable {achievable:.3g}{tail}"
        )


@dataclass(frozen=True)
class Request:
    """A setting the world was asked for and what it reached.

    ``at_least`` requests fail when ``achieved < requested - tolerance``; others when the two
    differ by more than the tolerance either way.
    """

    key: str  # under ``world.``
    requested: float
    achieved: float
    tolerance: float
    detail: str = ""
    at_least: bool = False

    def met(self) -> bool:
        if self.at_least:
            return self.achieved >= self.requested - self.tolerance
        return abs(self.achieved - self.requested) <= self.tolerance

    def check(self) -> None:
        if not self.met():
            raise WorldRequestError(
                key=self.key,
                requested=self.requested,
                achievable=self.achieved,
                detail=self.detail,
            )


def density_tolerance(requested: float) -> float:
    """A covered share may miss by 5 % of itself or 0.005, whichever is larger."""
    return max(0.05 * requested, 0.005)


@dataclass
class Site:
    """What a generator starts from: an empty walled world with its terrain, and its inputs."""

    cfg: WorldConfig
    spec: WorldSpec
    rng: np.random.Generator
    robot_radius_m: float
    gap_m: float  # clearance between separate obstacles (a robot fits through)
    start_clear_radius_m: float
    centres: dict[str, tuple[float, float]]  # start-layout centres kept free

    @property
    def passage_m(self) -> float:
        """The narrowest opening a robot drives through: its diameter plus a margin."""
        return 2.0 * self.robot_radius_m + PASS_MARGIN_M


@dataclass
class Built:
    """A generator's result: bodies it may not drop (doors), what it placed, what it reports."""

    placed: list[Placed]
    fixed: list[Obstacle] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)
    requests: list[Request] = field(default_factory=list)
    dropped_for_connectivity: int = 0
    centres: dict[str, tuple[float, float]] | None = None  # start centres when not the default


class WorldGenerator(ABC):
    """One world kind. ``check`` validates settings before generation; ``build`` fills the
    site's walls and returns the obstacles (already connected: one free region)."""

    kind: ClassVar[str]

    def check(self, cfg: WorldConfig, *, robot_radius_m: float) -> None:  # noqa: B027
        """Raise :class:`WorldRequestError` for settings no world of this kind can meet."""

    def size(self, cfg: WorldConfig) -> tuple[float, float]:
        """The world's (W, H) in metres: the configured size unless the kind brings its own."""
        return (float(cfg.size_m[0]), float(cfg.size_m[1]))

    @abstractmethod
    def build(self, site: Site) -> Built: ...


def require_passable(key: str, width: float, *, robot_radius_m: float) -> None:
    """A configured opening must let the robot through with the margin."""
    need = 2.0 * robot_radius_m + PASS_MARGIN_M
    if width < need - 1e-9:
        raise WorldRequestError(
            key=key,
            requested=width,
            achievable=need,
            detail=f"narrower than the robot's {2 * robot_radius_m:.2f} m plus "
            f"{PASS_MARGIN_M:.2f} m margin",
        )
