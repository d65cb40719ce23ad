"""Obstacle catalogue: the kinds of debris a USAR world holds, at their real sizes (metres).

Each kind is a sampler that draws one instance's parts from the world's seeded generator, so
sizes vary a little between instances (a real yard never holds two identical crates) while the
same seed always gives the same world. Parts are in the obstacle's frame, resting on its base.
New kinds are added to ``CATALOG``; generation looks them up by the names in the config.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from world_server.world.spec import Part

Sampler = Callable[[np.random.Generator], tuple[Part, ...]]

# Every sampler keeps a solid disc of at least this radius around its origin; generation uses it
# to rule out candidate centres that are certain to be rejected.
CORE_RADIUS_M = 0.12


@dataclass(frozen=True)
class ObstacleKind:
    name: str
    description: str
    sample: Sampler
    color: tuple[float, float, float, float]


def _jitter(rng: np.random.Generator, value: float, share: float) -> float:
    return float(value * rng.uniform(1.0 - share, 1.0 + share))


def _crate(rng: np.random.Generator) -> tuple[Part, ...]:
    # Wooden or plastic shipping crate: cube-ish, 0.6-1.2 m a side
    side = rng.uniform(0.6, 1.2)
    sx, sy, sz = (float(np.clip(side * rng.uniform(0.85, 1.15), 0.6, 1.2)) for _ in range(3))
    return (Part.box(sx / 2, sy / 2, sz / 2),)


def _garbage_bin(rng: np.random.Generator) -> tuple[Part, ...]:
    # Wheelie bin as a cylinder: about 0.6 m across, 1.0 m high
    return (Part.cylinder(_jitter(rng, 0.30, 0.1), _jitter(rng, 1.0, 0.1)),)


def _traffic_cone(rng: np.random.Generator) -> tuple[Part, ...]:
    # Square rubber base 0.36 m, then a cone stepped as three shrinking cylinders up to 0.7 m
    base = _jitter(rng, 0.36, 0.05)
    height = _jitter(rng, 0.70, 0.05)
    plate = 0.03
    parts = [Part.box(base / 2, base / 2, plate / 2)]
    step = (height - plate) / 3
    for i, r in enumerate((0.13, 0.09, 0.05)):
        parts.append(Part.cylinder(r * base / 0.36, step, z=plate + (i + 0.5) * step))
    return tuple(parts)


def _bookshelf(rng: np.random.Generator) -> tuple[Part, ...]:
    # Tall office bookshelf: 0.9 wide, 0.35 deep, 1.8 high
    w, d, h = _jitter(rng, 0.9, 0.1), _jitter(rng, 0.35, 0.1), _jitter(rng, 1.8, 0.08)
    return (Part.box(w / 2, d / 2, h / 2),)


def _dumpster(rng: np.random.Generator) -> tuple[Part, ...]:
    # Commercial skip: 1.8 long, 1.1 deep, 1.3 high
    w, d, h = _jitter(rng, 1.8, 0.08), _jitter(rng, 1.1, 0.08), _jitter(rng, 1.3, 0.08)
    return (Part.box(w / 2, d / 2, h / 2),)


def _rubble(rng: np.random.Generator) -> tuple[Part, ...]:
    # A pile of broken slabs and blocks: a central mass with pieces tumbled around it,
    # 0.2-0.5 m high, spread 1-1.5 m across
    spread = rng.uniform(1.0, 1.5)
    core = rng.uniform(0.35, 0.5) * spread
    parts = [
        Part.box(
            core / 2,
            rng.uniform(0.7, 1.0) * core / 2,
            rng.uniform(0.35, 0.5) / 2,
            yaw=float(rng.uniform(0, np.pi)),
        )
    ]
    for _ in range(int(rng.integers(4, 8))):
        sx, sy = rng.uniform(0.15, 0.45, size=2)
        hz = rng.uniform(0.2, 0.4) / 2
        reach = spread / 2 - 0.5 * max(sx, sy)
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(0.25, 1.0) * reach
        parts.append(
            Part.box(
                sx / 2,
                sy / 2,
                hz,
                x=float(dist * np.cos(ang)),
                y=float(dist * np.sin(ang)),
                yaw=float(rng.uniform(0, np.pi)),
            )
        )
    return tuple(parts)


def _desk(rng: np.random.Generator) -> tuple[Part, ...]:
    # Office desk as a solid block (a lidar sees the top and the modesty panel): 1.4 x 0.7 x 0.75
    w, d, h = _jitter(rng, 1.4, 0.1), _jitter(rng, 0.7, 0.1), _jitter(rng, 0.75, 0.05)
    return (Part.box(w / 2, d / 2, h / 2),)


def _cabinet(rng: np.random.Generator) -> tuple[Part, ...]:
    # Filing cabinet or wardrobe: 0.5-1.0 wide, 0.5 deep, 1.3-2.0 high
    w, d, h = rng.uniform(0.5, 1.0), _jitter(rng, 0.5, 0.1), rng.uniform(1.3, 2.0)
    return (Part.box(w / 2, d / 2, h / 2),)


def _slab(rng: np.random.Generator) -> tuple[Part, ...]:
    # A broken floor or wall slab resting on a block of debris: 1-2.5 m across, 0.15-0.25 m
    # thick, its top 0.4-0.9 m up (a robot cannot pass under it)
    sx, sy = rng.uniform(1.0, 2.5), rng.uniform(0.8, 1.8)
    t = rng.uniform(0.15, 0.25)
    base = rng.uniform(0.25, 0.65)
    bx, by = rng.uniform(0.3, 0.45, size=2)
    return (
        Part.box(bx, by, base / 2),
        Part.box(sx / 2, sy / 2, t / 2, z=base + t / 2, yaw=float(rng.uniform(0, np.pi))),
    )


def _beam(rng: np.random.Generator) -> tuple[Part, ...]:
    # A fallen beam or column, 2-4 m long, 0.25-0.35 m square, lying across a smaller one
    length, side = rng.uniform(2.0, 4.0), rng.uniform(0.25, 0.35)
    low = rng.uniform(0.15, 0.3)
    cross = (Part.box(0.5 * rng.uniform(0.8, 1.4), low / 2, low / 2, yaw=float(np.pi / 2)),)
    return (
        *cross,
        Part.box(
            length / 2, side / 2, side / 2, z=low + side / 2, yaw=float(rng.uniform(-0.6, 0.6))
        ),
    )


def _block(rng: np.random.Generator) -> tuple[Part, ...]:
    # A chunk of masonry or concrete: 0.4-1.0 m, 0.3-0.8 m high
    sx, sy = rng.uniform(0.4, 1.0, size=2)
    return (Part.box(sx / 2, sy / 2, rng.uniform(0.3, 0.8) / 2),)


def _door(rng: np.random.Generator) -> tuple[Part, ...]:
    # Placed by the building generator filling its doorway; this is a standard door
    return (Part.box(0.45, 0.075, 1.0),)


CATALOG: dict[str, ObstacleKind] = {
    k.name: k
    for k in (
        ObstacleKind(
            "crate", "shipping crate, 0.6-1.2 m cube-ish box", _crate, (0.55, 0.40, 0.22, 1.0)
        ),
        ObstacleKind(
            "garbage_bin",
            "wheelie bin, cylinder 0.6 m x 1.0 m",
            _garbage_bin,
            (0.15, 0.35, 0.18, 1.0),
        ),
        ObstacleKind(
            "traffic_cone",
            "traffic cone, 0.36 m base, 0.7 m high",
            _traffic_cone,
            (0.95, 0.45, 0.10, 1.0),
        ),
        ObstacleKind(
            "bookshelf", "bookshelf, 0.9 x 0.35 x 1.8 m", _bookshelf, (0.45, 0.30, 0.18, 1.0)
        ),
        ObstacleKind("dumpster", "dumpster, 1.8 x 1.1 x 1.3 m", _dumpster, (0.10, 0.30, 0.25, 1.0)),
        ObstacleKind(
            "rubble",
            "rubble pile, boxes 0.2-0.5 m high over 1-1.5 m",
            _rubble,
            (0.50, 0.48, 0.45, 1.0),
        ),
        ObstacleKind("desk", "office desk, 1.4 x 0.7 x 0.75 m", _desk, (0.62, 0.50, 0.35, 1.0)),
        ObstacleKind(
            "cabinet", "cabinet, 0.5-1.0 x 0.5 x 1.3-2.0 m", _cabinet, (0.40, 0.42, 0.48, 1.0)
        ),
        ObstacleKind(
            "slab", "broken slab on debris, 1-2.5 m, top 0.4-0.9 m", _slab, (0.62, 0.60, 0.56, 1.0)
        ),
        ObstacleKind(
            "beam", "fallen beam across a smaller one, 2-4 m", _beam, (0.45, 0.36, 0.30, 1.0)
        ),
        ObstacleKind("block", "masonry chunk, 0.4-1.0 m", _block, (0.58, 0.52, 0.48, 1.0)),
        ObstacleKind("door", "closed door leaf in a doorway", _door, (0.55, 0.30, 0.12, 1.0)),
    )
}


def get_kind(name: str) -> ObstacleKind:
    try:
        return CATALOG[name]
    except KeyError:
        raise ValueError(f"unknown obstacle kind {name!r}; known: {sorted(CATALOG)}") from None
