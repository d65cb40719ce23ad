"""Behaviours: what an agent does with its sensors at each control tick.

A behaviour is a class with ``step(obs: Observation) -> (v, w)``; the registry maps the config
name (``agent.behaviour``) to its class, so new behaviours need no change to the agent loop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from robot_agent.behaviours.base import Observation
from robot_agent.behaviours.explore import Explore
from robot_agent.behaviours.navigate import Waypoints
from robot_agent.behaviours.policy import Policy
from robot_agent.behaviours.teleop import Teleop
from robot_agent.behaviours.wander import Wander


class Behaviour(Protocol):
    def step(self, obs: Observation) -> tuple[float, float]: ...


REGISTRY: dict[str, Callable[..., Behaviour]] = {
    "explore": Explore,
    "wander": Wander,
    "teleop": Teleop,
    "waypoints": Waypoints,
    "policy": Policy,  # issue 7: goals from an external policy
}


def make_behaviour(name: str, **kwargs) -> Behaviour:
    try:
        return REGISTRY[name](**kwargs)
    except KeyError:
        raise ValueError(f"unknown behaviour {name!r}; known: {', '.join(REGISTRY)}") from None


__all__ = ["Behaviour", "Observation", "REGISTRY", "make_behaviour"]
