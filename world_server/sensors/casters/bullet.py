"""The reference caster: PyBullet's own ``rayTestBatch``.

About 0.34 M rays/s per thread here. Calls are chunked at 16,383 rays: more fails ("exceed the
maximum batch size") and exactly 16,384 numpy rays have been seen to return nothing.

Self-exclusion uses Bullet's collision filter bits: each robot's links get a group of their own
(one bit from bit 6 up, leaving Bullet's predefined default/static/kinematic/debris/sensor/
character bits alone) and a robot's rays carry ``collisionFilterMask`` with its bit cleared.
Physics contacts are unaffected as long as masks are Bullet's defaults (all bits), which is
what PyBullet gives every body; a world that sets its own masks must include these bits.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pybullet as p

from .base import register_caster
from .bullet_scene import (
    HasBodyId,
    Heightfield,
    LinkTriangles,
    all_bodies,
    body_ids,
    is_static,
    link_indices,
)

MAX_BATCH = 16_383
FIRST_ROBOT_BIT = 6
LAST_ROBOT_BIT = 30  # bit 31 would be the sign bit of a C int


@register_caster("bullet")
class BulletCaster:
    name = "bullet"

    def __init__(
        self,
        *,
        num_threads: int = 1,
        batch_size: int = MAX_BATCH,
        heightfields: Sequence[Heightfield] = (),
    ) -> None:
        """``num_threads`` as in ``rayTestBatch`` (0 lets Bullet choose); the default of 1
        leaves the other core to the other processes. ``heightfields`` is accepted for
        interface parity: Bullet needs no help to see its own shapes."""
        if not 1 <= batch_size <= MAX_BATCH:
            raise ValueError(f"batch_size must be in 1..{MAX_BATCH}")
        self.num_threads = num_threads
        self.batch_size = batch_size
        self.client_id: int | None = None
        self._bit: dict[int, int] = {}

    def sync(self, client_id: int, *, robots: Iterable[int | HasBodyId] | None = None) -> None:
        ids = body_ids(robots)
        if ids is None:
            ids = [b for b in all_bodies(client_id) if not is_static(client_id, b)]
        capacity = LAST_ROBOT_BIT - FIRST_ROBOT_BIT + 1
        if len(ids) > capacity:
            raise ValueError(
                f"the bullet caster can exclude at most {capacity} robots, got {len(ids)}"
            )
        self.client_id = client_id
        self._bit = {}
        for k, body in enumerate(ids):
            bit = 1 << (FIRST_ROBOT_BIT + k)
            self._bit[body] = bit
            for link in link_indices(client_id, body):
                p.setCollisionFilterGroupMask(body, link, bit, -1, physicsClientId=client_id)

    def sync_static(
        self, *, heightfields: Sequence[Heightfield] = (), triangles: Sequence[LinkTriangles] = ()
    ) -> None:
        """Nothing to do: the robots keep their filter bits and Bullet sees the new scene."""
        if self.client_id is None:
            raise RuntimeError("call sync(client_id) before sync_static")

    def update_dynamic(self) -> None:
        """Nothing to do: Bullet casts against its own current poses."""

    def cast_fans(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        counts: Sequence[int] | np.ndarray,
        max_range: float,
        *,
        exclude_robots: Sequence[int | None],
    ) -> np.ndarray:
        """One ``cast`` per fan (each needs its own filter mask)."""
        fan_o = np.reshape(origins, (-1, 3))
        d = np.reshape(directions, (-1, 3))
        if len(counts) != len(fan_o) or len(exclude_robots) != len(fan_o):
            raise ValueError("one count and one exclude_robots entry per fan origin")
        if int(np.sum(counts)) != len(d):
            raise ValueError(
                f"counts add up to {int(np.sum(counts))} rays, got {len(d)} directions"
            )
        out, s = np.empty(len(d)), 0
        for origin, n, body in zip(fan_o, counts, exclude_robots, strict=True):
            fan = d[s : s + n]
            out[s : s + n] = self.cast(
                np.broadcast_to(origin, fan.shape), fan, max_range, exclude_robot=body
            )
            s += n
        return out

    def cast(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        max_range: float,
        *,
        exclude_robot: int | None = None,
    ) -> np.ndarray:
        if self.client_id is None:
            raise RuntimeError("call sync(client_id) before cast")
        mask = -1
        if exclude_robot is not None:
            if exclude_robot not in self._bit:
                raise ValueError(f"body {exclude_robot} was not given as a robot to sync")
            mask = ~self._bit[exclude_robot]
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        ends = o + d * max_range
        out = np.full(len(o), np.inf)
        for s in range(0, len(o), self.batch_size):
            e = min(s + self.batch_size, len(o))
            # One rayTestBatch call per chunk; results are (id, link, fraction, pos, normal)
            res = p.rayTestBatch(
                o[s:e].tolist(),
                ends[s:e].tolist(),
                numThreads=self.num_threads,
                collisionFilterMask=mask,
                physicsClientId=self.client_id,
            )
            if len(res) != e - s:
                raise RuntimeError(f"rayTestBatch returned {len(res)} results for {e - s} rays")
            hit = np.fromiter((r[0] >= 0 for r in res), bool, e - s)
            frac = np.fromiter((r[2] for r in res), float, e - s)
            out[s:e] = np.where(hit, frac * max_range, np.inf)
        return out
