"""Communication model: link models, injected scenarios and radio shaping (pure numpy).

The world evaluates a link model into a :class:`LinkTable`; agents shape their packets with a
:class:`Radio` over the latest table. Nothing here touches Zenoh, PyBullet or files other
than scenario YAML.
"""

from usar_swarm.base.comm.links import (
    CAUSES,
    LINK_MODELS,
    LinkModel,
    LinkTable,
    OpenLink,
    make_link_model,
    occlusion_matrix,
    register_link_model,
)
from usar_swarm.base.comm.radio import DROP_CAUSES, Delivery, Packet, Radio, RadioCounters
from usar_swarm.base.comm.scenario import (
    Effects,
    Scenario,
    effects_at,
    load_scenario,
    scenario_events,
)

__all__ = [
    "CAUSES",
    "DROP_CAUSES",
    "LINK_MODELS",
    "Delivery",
    "Effects",
    "LinkModel",
    "LinkTable",
    "OpenLink",
    "Packet",
    "Radio",
    "RadioCounters",
    "Scenario",
    "effects_at",
    "load_scenario",
    "make_link_model",
    "occlusion_matrix",
    "register_link_model",
    "scenario_events",
]
