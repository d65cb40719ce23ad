"""The fast caster: the PyBullet scene mirrored into Embree 4 (``embreex``).

Static bodies (mass 0 everywhere, not a robot) are triangulated once, in world coordinates, into
one Embree scene. Moving bodies are not rebuilt per step: building an ``embreex`` mesh costs about
2 us per triangle in its Python-level copy, so every moving link instead gets its own small scene
in its inertial frame, built once, and rays are carried into that frame (instancing by hand).
Each cast first goes through the static scene, then a bounding-sphere test (compiled with numba)
picks, per moving link, the rays that can still reach it before their current hit; only those are
cast against that link, shortening the hit distance as they go. Excluding a robot is skipping its
links, so a robot's own body can never return to its own sensor.

Curved primitives are faceted to ``facet_tolerance_m`` (0.2 mm by default), well below the 1 cm
at which the tests hold this backend to ``rayTestBatch``. Bullet's ray test against a cylinder is
iterative (GJK) and stops within about a millimetre of the surface, so grazing rays hit it early
or hit where the exact cylinder is missed; growing cylinders by ``cylinder_inflation_m`` (0.5 mm)
halves the disagreement on grazing rays at no cost elsewhere. Set it to 0 for the exact shape.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence

import numba
import numpy as np
from embreex.mesh_construction import TriangleMesh
from embreex.rtcore import EmbreeDevice
from embreex.rtcore_scene import EmbreeScene

from .base import register_caster
from .bullet_scene import (
    HasBodyId,
    Heightfield,
    LinkTriangles,
    all_bodies,
    body_ids,
    has_extent,
    heightfield_link_triangles,
    inertial_poses,
    is_static,
    link_indices,
    link_triangles,
    world_triangles,
)

_F32 = np.float32


@numba.njit(cache=True, inline="always")
def _reaches(o: np.ndarray, d: np.ndarray, tmax: float, c: np.ndarray, r: float) -> bool:
    """Does the segment o + t d, t in [0, tmax], pass within r of c?"""
    t = (c[0] - o[0]) * d[0] + (c[1] - o[1]) * d[1] + (c[2] - o[2]) * d[2]
    t = min(max(t, 0.0), tmax)
    x = o[0] + t * d[0] - c[0]
    y = o[1] + t * d[1] - c[1]
    z = o[2] + t * d[2] - c[2]
    return x * x + y * y + z * z <= r * r


@numba.njit(cache=True)
def _cull(o, d, tmax, body_c, body_r, body_start, link_c, link_r, excluded):
    """Rays that may hit each moving link, grouped by link: (offsets (L+1,), ray indices)."""
    n, nb, nl = o.shape[0], body_c.shape[0], link_c.shape[0]
    offsets = np.zeros(nl + 1, np.int64)
    # Count the (ray, link) candidates: body sphere first, then its links' spheres
    for i in range(n):
        for b in range(nb):
            if b == excluded or not _reaches(o[i], d[i], tmax[i], body_c[b], body_r[b]):
                continue
            for j in range(body_start[b], body_start[b + 1]):
                if _reaches(o[i], d[i], tmax[i], link_c[j], link_r[j]):
                    offsets[j + 1] += 1
    for j in range(nl):
        offsets[j + 1] += offsets[j]
    # Fill the ray indices in the same order
    rays = np.empty(offsets[nl], np.int64)
    fill = offsets[:-1].copy()
    for i in range(n):
        for b in range(nb):
            if b == excluded or not _reaches(o[i], d[i], tmax[i], body_c[b], body_r[b]):
                continue
            for j in range(body_start[b], body_start[b + 1]):
                if _reaches(o[i], d[i], tmax[i], link_c[j], link_r[j]):
                    rays[fill[j]] = i
                    fill[j] += 1
    return offsets, rays


def _scene(device: EmbreeDevice, triangles: np.ndarray) -> EmbreeScene:
    scene = EmbreeScene(device)
    TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=_F32))
    return scene


@register_caster("embree")
class EmbreeCaster:
    name = "embree"

    def __init__(
        self,
        *,
        num_threads: int = 1,
        facet_tolerance_m: float = 2e-4,
        cylinder_inflation_m: float = 5e-4,
        plane_half_size_m: float = 500.0,
        heightfields: Sequence[Heightfield] = (),
        triangles: Sequence[LinkTriangles] = (),
    ) -> None:
        """``heightfields`` and ``triangles`` supply what PyBullet cannot report (heightfields,
        concave vertex-list meshes). Queries run on the calling thread: ``num_threads`` must be 1
        (each world process already has its share of the cores)."""
        if num_threads != 1:
            raise ValueError("the embree caster casts on the calling thread; num_threads=1")
        self.tolerance = facet_tolerance_m
        self.cylinder_inflation = cylinder_inflation_m
        self.plane_half_size = plane_half_size_m
        self._supplied: dict[tuple[int, int], np.ndarray] = {}
        for hf in heightfields:
            self._supplied[(hf.body, hf.link)] = heightfield_link_triangles(hf)
        for lt in triangles:
            self._supplied[(lt.body, lt.link)] = np.asarray(lt.triangles, float)
        self._device = EmbreeDevice()
        self.client_id: int | None = None
        self._static: EmbreeScene | None = None
        self.static_triangles = 0
        self._clear_dynamic()

    def _clear_dynamic(self) -> None:
        self._bodies: list[int] = []
        self._body_links: list[list[int]] = []
        self._body_start = np.zeros(1, np.int64)
        self._scenes: list[EmbreeScene] = []
        self._local_c = np.zeros((0, 3))
        self._link_r = np.zeros(0)
        self._rot = np.zeros((0, 3, 3))
        self._pos = np.zeros((0, 3))
        self._link_c = np.zeros((0, 3))
        self._body_c = np.zeros((0, 3))
        self._body_r = np.zeros(0)

    def sync(self, client_id: int, *, robots: Iterable[int | HasBodyId] | None = None) -> None:
        self.client_id = client_id
        forced = set(body_ids(robots) or [])
        static_parts: list[np.ndarray] = []
        self._clear_dynamic()
        local_c, link_r, starts = [], [], [0]
        for body in all_bodies(client_id):
            dynamic = body in forced or not is_static(client_id, body)
            links_with_geometry = []
            for link in link_indices(client_id, body):
                tris = link_triangles(
                    client_id, body, link, tolerance=self.tolerance,
                    plane_half_size=self.plane_half_size, supplied=self._supplied,
                    cylinder_inflation=self.cylinder_inflation,
                )
                if tris is None:
                    if has_extent(client_id, body, link):
                        warnings.warn(f"body {body} link {link} has a collider the embree "
                                      "caster cannot read (a heightfield?); supply it",
                                      stacklevel=2)
                    continue
                if not dynamic:
                    static_parts.append(world_triangles(client_id, body, link, tris))
                    continue
                # A moving link: its own scene in its inertial frame plus a bounding sphere
                verts = tris.reshape(-1, 3)
                centre = (verts.min(0) + verts.max(0)) / 2
                self._scenes.append(_scene(self._device, tris))
                local_c.append(centre)
                link_r.append(float(np.linalg.norm(verts - centre, axis=1).max()) + 1e-4)
                links_with_geometry.append(link)
            if dynamic and links_with_geometry:
                self._bodies.append(body)
                self._body_links.append(links_with_geometry)
                starts.append(starts[-1] + len(links_with_geometry))
        self._robots = forced | set(self._bodies)
        self._body_index = {b: i for i, b in enumerate(self._bodies)}
        self._body_start = np.asarray(starts, np.int64)
        self._local_c = np.asarray(local_c, float).reshape(-1, 3)
        self._link_r = np.asarray(link_r, float)
        if static_parts:
            tris = np.concatenate(static_parts)
            self.static_triangles = len(tris)
            self._static = _scene(self._device, tris)
        else:
            self._static, self.static_triangles = None, 0
        self.update_dynamic()

    def update_dynamic(self) -> None:
        if self.client_id is None:
            raise RuntimeError("call sync(client_id) before update_dynamic")
        nl = len(self._scenes)
        self._rot = np.empty((nl, 3, 3))
        self._pos = np.empty((nl, 3))
        for b, (body, links) in enumerate(zip(self._bodies, self._body_links, strict=True)):
            s, e = self._body_start[b], self._body_start[b + 1]
            self._rot[s:e], self._pos[s:e] = inertial_poses(self.client_id, body, links)
        # Bounding spheres in the world: links, then each body around its links
        self._link_c = self._pos + np.einsum("lij,lj->li", self._rot, self._local_c)
        nb = len(self._bodies)
        self._body_c = np.empty((nb, 3))
        self._body_r = np.empty(nb)
        for b in range(nb):
            s, e = self._body_start[b], self._body_start[b + 1]
            c = self._link_c[s:e].mean(0)
            self._body_c[b] = c
            self._body_r[b] = (np.linalg.norm(self._link_c[s:e] - c, axis=1)
                               + self._link_r[s:e]).max()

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
        excluded = -1
        if exclude_robot is not None:
            if exclude_robot not in self._robots:
                raise ValueError(f"body {exclude_robot} was not given as a robot to sync")
            excluded = self._body_index.get(exclude_robot, -1)
        o = np.ascontiguousarray(np.reshape(origins, (-1, 3)), dtype=_F32)
        d = np.ascontiguousarray(np.reshape(directions, (-1, 3)), dtype=_F32)
        best = np.full(len(o), max_range, _F32)

        # Static world: one query for every ray
        if self._static is not None and len(o):
            best = self._static.run(o, d, dists=best, query="DISTANCE")

        # Moving links: only the rays whose segment reaches the link's bounding sphere
        if self._scenes and len(o):
            offsets, rays = _cull(o, d, best, self._body_c, self._body_r, self._body_start,
                                  self._link_c, self._link_r, excluded)
            for j in np.flatnonzero(np.diff(offsets)):
                idx = rays[offsets[j]:offsets[j + 1]]
                rot, pos = self._rot[j], self._pos[j]
                lo = np.ascontiguousarray((o[idx] - pos) @ rot, dtype=_F32)
                ld = np.ascontiguousarray(d[idx] @ rot, dtype=_F32)
                best[idx] = self._scenes[j].run(lo, ld, dists=best[idx], query="DISTANCE")

        out = best.astype(np.float64)
        out[best >= _F32(max_range)] = np.inf
        return out
