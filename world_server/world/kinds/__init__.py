"""World kinds: one generator per ``world.kind``, looked up in ``GENERATORS``."""

from world_server.world.kinds.base import Built, Request, Site, WorldGenerator, WorldRequestError
from world_server.world.kinds.building import BuildingGenerator
from world_server.world.kinds.plan import PlanGenerator, load_floor_plan, merge_boxes
from world_server.world.kinds.rubble import RubbleGenerator
from world_server.world.kinds.scatter import ScatterGenerator

GENERATORS: dict[str, WorldGenerator] = {
    g.kind: g for g in (ScatterGenerator(), BuildingGenerator(), RubbleGenerator(), PlanGenerator())
}


def get_generator(kind: str) -> WorldGenerator:
    try:
        return GENERATORS[kind]
    except KeyError:
        raise ValueError(f"unknown world kind {kind!r}; known: {sorted(GENERATORS)}") from None


__all__ = [
    "GENERATORS",
    "get_generator",
    "Built",
    "Request",
    "Site",
    "WorldGenerator",
    "WorldRequestError",
    "load_floor_plan",
    "merge_boxes",
]
