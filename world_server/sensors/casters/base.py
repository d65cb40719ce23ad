"""The ray-caster interface the lidar (and the comm model's line-of-sight test) cast through.

A caster answers "how far along each ray is the first surface" for one PyBullet client. Backends
differ in speed, not in meaning: ``rayTestBatch`` is the reference, any faster backend is checked
against it (tests/unit/test_lidar.py). A robot's own body never returns to its own sensor.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import ClassVar, Protocol, TypeVar, runtime_checkable

import numpy as np

from .bullet_scene import HasBodyId, Heightfield, LinkTriangles


@runtime_checkable
class RayCaster(Protocol):
    name: ClassVar[str]

    def sync(self, client_id: int, *, robots: Iterable[int | HasBodyId] | None = None) -> None:
        """(Re)read the client's bodies. ``robots`` are the bodies a cast may exclude (default:
        every body that can move); call again after adding or removing bodies."""
        ...

    def sync_static(
        self,
        *,
        heightfields: Sequence[Heightfield] = (),
        triangles: Sequence[LinkTriangles] = (),
    ) -> None:
        """Re-read the static bodies only, after the scene was replaced around the same robots
        (a world reset); ``heightfields``/``triangles`` as the backend's constructor takes."""
        ...

    def update_dynamic(self) -> None:
        """Refresh the poses of moving bodies; call once per physics step before casting."""
        ...

    def cast(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        max_range: float,
        *,
        exclude_robot: int | None = None,
    ) -> np.ndarray:
        """Distances (N,) float64 to the first hit along unit ``directions``; ``inf`` for none
        within ``max_range``. ``exclude_robot`` (a body id given as a robot to ``sync``) is
        invisible to these rays."""
        ...

    def cast_fans(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        counts: Sequence[int] | np.ndarray,
        max_range: float,
        *,
        exclude_robots: Sequence[int | None],
    ) -> np.ndarray:
        """Fans of rays in one call, e.g. every robot's lidar columns of one physics step: fan
        ``g`` is the next ``counts[g]`` ``directions`` from ``origins[g]``, blind to
        ``exclude_robots[g]``. The same distances as one ``cast`` per fan."""
        ...


CASTERS: dict[str, type[RayCaster]] = {}


C = TypeVar("C", bound=type)


def register_caster(name: str) -> Callable[[C], C]:
    """Class decorator adding a backend under the name ``LidarConfig.backend`` uses."""

    def add(cls: C) -> C:
        cls.name = name  # type: ignore[attr-defined]
        CASTERS[name] = cls
        return cls

    return add


def make_caster(
    name: str,
    client_id: int,
    *,
    robots: Iterable[int | HasBodyId] | None = None,
    **options: object,
) -> RayCaster:
    """Build the backend ``name`` with its ``options`` and sync it to ``client_id``."""
    try:
        cls = CASTERS[name]
    except KeyError:
        raise ValueError(f"unknown ray caster {name!r}; known: {sorted(CASTERS)}") from None
    caster = cls(**options)
    caster.sync(client_id, robots=robots)
    return caster
