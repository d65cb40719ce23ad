"""``scatter``: an open floor with obstacles of real sizes (``world.obstacles``).

Obstacles are first spaced: every outline keeps ``gap`` from the walls and from every other
outline, so a robot fits between any two. Spaced placement saturates near 0.075 of the floor;
a denser request goes on with piles: new obstacles may overlap placed ones (a heap of crates
and debris), while separate piles still keep the gap. The start discs stay empty.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from world_server.world.catalog import get_kind
from world_server.world.footprint import wall_footprints
from world_server.world.kinds.base import (
    Built,
    Request,
    Site,
    WorldGenerator,
    density_tolerance,
    require_passable,
)
from world_server.world.placement import (
    AreaCounter,
    KeepOut,
    Placed,
    Region,
    Sampler,
    connect,
    place,
)

PILE_EDGE_M = 0.05  # piles may lean on the walls
CONNECT_RES_M = 0.05  # the connectivity pass sees the truth grid's lattice at this size
REFILL_ROUNDS = 4  # rounds of placing and dropping pocket-making obstacles


def catalog_sampler(weights: Mapping[str, float]) -> Sampler:
    """Draw a kind by relative weight, then its parts from the catalogue."""
    kinds = [k for k, w in weights.items() if w > 0]
    for k in kinds:
        get_kind(k)  # unknown kinds fail before any sampling
    probs = np.array([weights[k] for k in kinds], dtype=float)
    probs /= probs.sum()

    def sample(rng: np.random.Generator):
        kind = kinds[int(rng.choice(len(kinds), p=probs))]
        return kind, get_kind(kind).sample(rng)

    return sample


def start_keep_outs(site: Site) -> list[KeepOut]:
    return [
        KeepOut(np.array([c], dtype=float), site.start_clear_radius_m)
        for c in site.centres.values()
    ]


def covered_share(placed: list[Placed], bounds: tuple[float, float, float, float]) -> float:
    """Share of ``bounds`` covered by the union of the obstacles' footprints."""
    counter = AreaCounter(bounds)
    for p in placed:
        counter.commit(counter.added(p.footprints)[1])
    x0, y0, x1, y1 = bounds
    return counter.area / ((x1 - x0) * (y1 - y0))


def scatter_field(
    site: Site,
    *,
    density: float,
    sample: Sampler,
    gap: float,
    spaced_first: bool,
    pile_gap: float | None = None,
) -> tuple[list[Placed], int]:
    """Obstacles over the whole floor up to ``density``, then connected; returns them and how
    many the connectivity pass dropped. Spaced obstacles keep ``gap``; piles keep ``pile_gap``
    (default ``gap``) from each other."""
    spec = site.spec
    region = Region(spec.interior, edge_gap=gap, keep_out=start_keep_outs(site))
    target = density * spec.floor_area_m2
    placed: list[Placed] = []
    counter = None
    if spaced_first:
        placed, counter = place(region, sample=sample, target_m2=target, gap=gap, rng=site.rng)
    short = (density - density_tolerance(density)) * spec.floor_area_m2  # what passes honesty
    resolution = CONNECT_RES_M
    dropped = 0
    for _ in range(REFILL_ROUNDS):
        # Piles up to the target, then drop what walls a pocket off; refill what was dropped
        if counter is None or counter.area < short:
            placed, counter = place(
                Region(spec.interior, edge_gap=PILE_EDGE_M, keep_out=region.keep_out),
                sample=sample,
                target_m2=target,
                gap=gap if pile_gap is None else pile_gap,
                rng=site.rng,
                touch=True,
                placed=placed,
                counter=counter,
            )
        placed, n = connect(
            spec,
            wall_footprints(spec),
            placed,
            robot_radius_m=site.robot_radius_m,
            resolution=resolution,
        )
        dropped += n
        if n == 0:
            break
        counter = AreaCounter(spec.interior)
        for p in placed:
            counter.commit(counter.added(p.footprints)[1])
    return placed, dropped


class ScatterGenerator(WorldGenerator):
    kind = "scatter"

    def check(self, cfg, *, robot_radius_m: float) -> None:
        require_passable(
            "obstacles.pile_gap_m", cfg.obstacles.pile_gap_m, robot_radius_m=robot_radius_m
        )

    def build(self, site: Site) -> Built:
        ocfg = site.cfg.obstacles
        if ocfg.density <= 0 or not any(w > 0 for w in ocfg.kinds.values()):
            return Built(placed=[], report={"obstacles": 0, "density_achieved": 0.0})
        placed, dropped = scatter_field(
            site,
            density=ocfg.density,
            sample=catalog_sampler({str(k): w for k, w in ocfg.kinds.items()}),
            gap=site.gap_m,
            spaced_first=True,
            pile_gap=ocfg.pile_gap_m,
        )
        achieved = covered_share(placed, site.spec.interior)
        return Built(
            placed=placed,
            report={"obstacles": len(placed), "density_achieved": achieved},
            requests=[
                Request(
                    key="obstacles.density",
                    requested=ocfg.density,
                    achieved=achieved,
                    tolerance=density_tolerance(ocfg.density),
                    at_least=True,
                    detail=f"{len(placed)} obstacles, {ocfg.pile_gap_m:.2f} m between piles, on "
                    f"{site.spec.size[0]:g} x {site.spec.size[1]:g} m",
                )
            ],
            dropped_for_connectivity=dropped,
        )
