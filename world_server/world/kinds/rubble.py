"""``rubble``: a dense debris field with narrow passages (``world.rubble``).

Slabs resting on debris, fallen beams, masonry chunks and rubble piles gather into heaps that
may overlap; separate heaps keep ``passage_width_m`` between them, the narrowest opening a
robot drives through. The field lies on the configured terrain; the start discs stay empty.
"""

from __future__ import annotations

from world_server.world.kinds.base import (
    Built,
    Request,
    Site,
    WorldGenerator,
    density_tolerance,
    require_passable,
)
from world_server.world.kinds.scatter import catalog_sampler, covered_share, scatter_field


class RubbleGenerator(WorldGenerator):
    kind = "rubble"

    def check(self, cfg, *, robot_radius_m: float) -> None:
        require_passable(
            "rubble.passage_width_m", cfg.rubble.passage_width_m, robot_radius_m=robot_radius_m
        )

    def build(self, site: Site) -> Built:
        rcfg = site.cfg.rubble
        if rcfg.density <= 0 or not any(w > 0 for w in rcfg.kinds.values()):
            return Built(placed=[], report={"pieces": 0, "density_achieved": 0.0})
        gap = rcfg.passage_width_m
        placed, dropped = scatter_field(
            site,
            density=rcfg.density,
            sample=catalog_sampler({str(k): w for k, w in rcfg.kinds.items()}),
            gap=gap,
            spaced_first=False,
        )
        achieved = covered_share(placed, site.spec.interior)
        kinds: dict[str, int] = {}
        for p in placed:
            kinds[p.obstacle.kind] = kinds.get(p.obstacle.kind, 0) + 1
        return Built(
            placed=placed,
            report={
                "pieces": len(placed),
                "pieces_by_kind": dict(sorted(kinds.items())),
                "density_achieved": achieved,
                "passage_width_m": gap,
            },
            requests=[
                Request(
                    key="rubble.density",
                    requested=rcfg.density,
                    achieved=achieved,
                    tolerance=density_tolerance(rcfg.density),
                    detail=f"{len(placed)} pieces with {gap:.2f} m passages on "
                    f"{site.spec.size[0]:g} x {site.spec.size[1]:g} m",
                    at_least=True,
                )
            ],
            dropped_for_connectivity=dropped,
        )
