"""Behaviours: what an agent does with its sensors at each control tick.

Every behaviour is a :class:`~robot_agent.behaviours.base.Behaviour` (the hooks the agent calls
are listed there). The registry maps the config name (``agent.behaviour``) to its class, and
:func:`make_behaviour` builds one from the agent's :class:`BehaviourContext`, so a new behaviour
needs no change to the agent loop: add its module, its class to ``REGISTRY`` and its name to the
``agent.behaviour`` choices of the config.
"""

from __future__ import annotations

import difflib

from robot_agent.behaviours.base import Behaviour, BehaviourContext, Observation
from robot_agent.behaviours.explore import Explore
from robot_agent.behaviours.navigate import Waypoints
from robot_agent.behaviours.policy import Policy
from robot_agent.behaviours.teleop import Teleop
from robot_agent.behaviours.wander import Wander

REGISTRY: dict[str, type[Behaviour]] = {
    "explore": Explore,
    "wander": Wander,
    "teleop": Teleop,
    "waypoints": Waypoints,
    "policy": Policy,  # goals from an external policy (docs/policy.md)
}


def make_behaviour(name: str, ctx: BehaviourContext) -> Behaviour:
    """The behaviour registered as ``name``, built from ``ctx``; ValueError for an unknown name."""
    cls = REGISTRY.get(name)
    if cls is None:
        close = difflib.get_close_matches(name, REGISTRY, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown behaviour {name!r}{hint}; known: {', '.join(REGISTRY)}")
    return cls.from_context(ctx)


__all__ = ["REGISTRY", "Behaviour", "BehaviourContext", "Observation", "make_behaviour"]
