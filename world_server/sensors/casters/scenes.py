"""How the embree caster builds its Embree scenes and sends rays to them, by API name.

Both APIs build the same triangles (three unshared vertices each, on the one ``libembree4``
that ``embreex`` ships) and return the same distances; they differ in what a query costs and in
what they let a scene be built with. ``direct`` (the default) calls the C API from numba
(``rtcore.py``): one compiled loop per query and one for all the moving links of a cast, on
BVHs of any ``RTCBuildQuality``. ``embreex`` is the binding's ``EmbreeScene.run``, a Python
call per scene queried, on medium-quality BVHs only; it is the fallback where the direct path
cannot load (``make_scenes`` logs why).

``robust`` is Embree's ``RTC_SCENE_FLAG_ROBUST`` (watertight edge tests, conservative box
tests), which ``embreex`` sets by default. It costs a fifth of the static queries' time and
keeps the BVH builder from the spatial splits of ``quality="high"``; without it, high quality
casts 1.35 to 1.45 times as fast here (bench/bench_lidar.py). Non-robust edge tests can let a
ray through the seam between two triangles, or graze an edge that robust tests miss: against
robust scenes of bench_lidar.py's worlds (heightfield and flat), 2 of 9.8 million rays differed
by more than 0.1 mm (one through a seam, one on an edge): under a thousandth as many as the
rays on which the caster and ``rayTestBatch`` disagree anyway. tests/unit/test_casters.py holds
both scene kinds to that.
The caster's default is the fast pair (``robust=False``, ``quality="high"``); ``robust=True``
with ``quality="medium"`` gives ``embreex``'s scenes exactly.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import ClassVar, Protocol, TypeVar

import numpy as np

log = logging.getLogger(__name__)

_F32 = np.float32


class SceneAPI(Protocol):
    """Scenes of (T, 3, 3) triangles and float32 distance queries against them."""

    name: ClassVar[str]

    def build(self, triangles: np.ndarray) -> object:
        """A committed scene of world- or link-frame triangles."""
        ...

    def intersect(self, scene: object, o: np.ndarray, d: np.ndarray, tfar: np.ndarray) -> None:
        """Shorten ``tfar`` (N,) float32 in place to each ray's first hit, rays from 0."""
        ...

    def group(self, scenes: Sequence[object]) -> object:
        """``scenes`` as ``intersect_groups`` takes them (made once, when they are built)."""
        ...

    def intersect_groups(
        self,
        scenes: object,
        offsets: np.ndarray,
        rays: np.ndarray,
        lo: np.ndarray,
        ld: np.ndarray,
        best: np.ndarray,
    ) -> None:
        """Group ``j``, rows ``offsets[j]:offsets[j + 1]`` of ``lo``/``ld`` (rays in the
        frame of scene ``j`` of ``group(...)``), against that scene: ``best[rays[k]]``
        shortened in place."""
        ...


SCENE_APIS: dict[str, Callable[..., SceneAPI]] = {}


S = TypeVar("S", bound=type)


def register_scene_api(name: str) -> Callable[[S], S]:
    def add(cls: S) -> S:
        cls.name = name  # type: ignore[attr-defined]
        SCENE_APIS[name] = cls
        return cls

    return add


@register_scene_api("direct")
class DirectScenes:
    """Embree's C API from numba; ``RTCoreUnavailable`` from the constructor if it cannot.

    With ``threads`` > 1, a static query of at least ``MIN_SPLIT_RAYS`` rays per thread is
    split into that many contiguous parts cast at once (the kernel runs without the GIL): in
    ``fast`` mode the world server's casting is its largest cost and the agents leave a core
    partly idle. Each ray's distance is the same whatever the split.
    """

    MIN_SPLIT_RAYS = 1024

    def __init__(self, *, robust: bool, quality: str, threads: int = 1) -> None:
        from . import rtcore

        if quality not in rtcore.BUILD_QUALITIES:
            raise ValueError(f"build quality {quality!r} not in {sorted(rtcore.BUILD_QUALITIES)}")
        if threads < 1:
            raise ValueError(f"threads must be at least 1, got {threads}")
        self._rtc = rtcore
        self.core = rtcore.load()
        self.robust, self.quality, self.threads = robust, quality, threads
        self._pool = ThreadPoolExecutor(threads - 1, "embree") if threads > 1 else None

    def build(self, triangles: np.ndarray) -> object:
        return self.core.new_scene(triangles, robust=self.robust, quality=self.quality)

    def intersect(self, scene, o, d, tfar) -> None:
        fn, handle, cast = self.core.intersect1, scene.handle, self._rtc.intersect_distances
        if self.core.intersect8:  # packets of 8 (checked on the library at load)
            fn, cast = self.core.intersect8, self._rtc.intersect8_distances
        parts = min(self.threads, len(o) // self.MIN_SPLIT_RAYS)
        if self._pool is None or parts < 2:
            cast(fn, handle, o, d, tfar)
            return
        # The first part on this thread, the others on the pool's
        cuts = np.linspace(0, len(o), parts + 1).astype(np.int64)
        jobs = [
            self._pool.submit(cast, fn, handle, o[a:b], d[a:b], tfar[a:b])
            for a, b in zip(cuts[1:-1], cuts[2:], strict=True)
        ]
        cast(fn, handle, o[: cuts[1]], d[: cuts[1]], tfar[: cuts[1]])
        for job in jobs:
            job.result()

    def group(self, scenes):
        # The handles for numba; the scenes, which own them, ride along
        return np.array([s.handle for s in scenes], np.int64), list(scenes)

    def intersect_groups(self, scenes, offsets, rays, lo, ld, best) -> None:
        self._rtc.intersect_groups(self.core.intersect1, scenes[0], offsets, rays, lo, ld, best)


@register_scene_api("embreex")
class EmbreexScenes:
    """``embreex``'s ``EmbreeScene`` and ``TriangleMesh`` (medium quality whatever asked)."""

    name: ClassVar[str]

    def __init__(self, *, robust: bool, quality: str, threads: int = 1) -> None:
        from embreex.rtcore import EmbreeDevice

        self._device = EmbreeDevice()
        self.robust, self.quality = robust, "medium"

    def build(self, triangles: np.ndarray) -> object:
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        scene = EmbreeScene(self._device, robust=self.robust)
        TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=_F32))
        return scene

    def intersect(self, scene, o, d, tfar) -> None:
        tfar[:] = scene.run(o, d, dists=tfar, query="DISTANCE")

    def group(self, scenes):
        return list(scenes)

    def intersect_groups(self, scenes, offsets, rays, lo, ld, best) -> None:
        for j in np.flatnonzero(offsets[1:] > offsets[:-1]):
            s, e = offsets[j], offsets[j + 1]
            idx = rays[s:e]
            best[idx] = scenes[j].run(lo[s:e], ld[s:e], dists=best[idx], query="DISTANCE")


def make_scenes(
    name: str, *, robust: bool = True, quality: str = "medium", threads: int = 1
) -> SceneAPI:
    """The scene API ``name`` building scenes with ``robust`` and ``quality`` (see the module
    docstring), casting static queries on ``threads`` threads (``direct`` only; ``embreex``
    casts on the calling thread); ``direct`` falls back to ``embreex``, with the reason logged,
    where Embree's library cannot be called directly (missing, another version, a ray layout
    other than embree 4's)."""
    from .rtcore import RTCoreUnavailable

    try:
        cls = SCENE_APIS[name]
    except KeyError:
        raise ValueError(
            f"unknown embree scene API {name!r}; known: {sorted(SCENE_APIS)}"
        ) from None
    try:
        return cls(robust=robust, quality=quality, threads=threads)
    except RTCoreUnavailable as err:
        log.warning("embree caster: direct Embree calls unavailable (%s); using embreex", err)
        return EmbreexScenes(robust=robust, quality=quality)
