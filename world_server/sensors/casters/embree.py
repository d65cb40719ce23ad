"""The fast caster: the PyBullet scene mirrored into Embree 4 (the library ``embreex`` ships).

Static bodies (mass 0 everywhere, not a robot) are triangulated once, in world coordinates, into
one Embree scene. Moving bodies are not rebuilt per step (a BVH build each step would cost more
than the step's rays; ``embreex``'s meshes also copy about 2 us per triangle in Python), so every
moving link instead gets its own small scene in its inertial frame, built once, and rays are
carried into that frame (instancing by hand).
Each cast first goes through the static scene, then a bounding-sphere test picks, per moving
body and then per link, the rays that can still reach it before their current hit (a cone test
on the directions when all rays share one origin, as a lidar batch does; a numba loop otherwise);
those that also cross the link's box in its frame are cast against that link, shortening the
hit distance as they go. ``cast_fans`` does all robots' lidar columns of a physics step in
one such pass (one static query, one query per reachable link), with the same distances.
Excluding a robot is skipping its links, so a robot's own body can never return to its own
sensor. Queries go through a scene API (``scenes.py``): by default Embree's C API called from
numba, every query and all of a cast's link queries one compiled loop each; ``api="embreex"``
(also the fallback when the direct path cannot load) is the binding's own ``EmbreeScene.run``.

Curved primitives are faceted to ``facet_tolerance_m`` (0.2 mm by default), well below the 1 cm
at which the tests hold this backend to ``rayTestBatch``. Convex shapes are mirrored as Bullet's
GJK sees them: a convex mesh (a URDF cylinder is one in PyBullet: the 32-gon hull that
``getMeshData`` reports, unless loaded with ``URDF_USE_IMPLICIT_CYLINDER``) is its hull plus a
ball of the link's collision margin (1 mm from URDFs) with rounded edges, not face planes pushed
out, whose sharp corners would catch rays Bullet lets pass. Bullet's ray test against a convex shape
is a conservative-advancement GJK cast (``btGjkConvexCast``) that stops once within 1 mm of the
surface: it hits rays passing up to 1 mm outside a shape, and reports hits up to 1 mm (times
1/sin of the grazing angle) early. Checked against the analytic shapes on the bench world, both
happen on robots' boxes and hulls. So on moving bodies, boxes and convex meshes get a further
rounded shell of ``gjk_radius_m`` (0.5 mm, the middle of that band: 96 disagreements in
172,800 rays on the bench world against 193 with none and 350 with the full 1 mm). Static
bodies are left exact: Bullet converges onto a large face (the ground) exactly, and a shell
there would put grazing floor returns centimetres early. Implicit cylinders are grown by
``gjk_slack_m``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence

import numba
import numpy as np
import pybullet as p

from .base import register_caster
from .bullet_scene import (
    HasBodyId,
    Heightfield,
    LinkTriangles,
    all_bodies,
    body_ids,
    has_extent,
    heightfield_link_triangles,
    is_static,
    link_indices,
    link_triangles,
    relative_inertial_pose,
    rigid_links,
    world_triangles,
)
from .scenes import make_scenes

_F32 = np.float32


@numba.njit(cache=True, inline="always")
def _reaches(ox, oy, oz, dx, dy, dz, tmax, cx, cy, cz, r) -> bool:
    """Does the segment o + t d, t in [0, tmax], pass within r of c?"""
    t = (cx - ox) * dx + (cy - oy) * dy + (cz - oz) * dz
    t = min(max(t, 0.0), tmax)
    x, y, z = ox + t * dx - cx, oy + t * dy - cy, oz + t * dz - cz
    return x * x + y * y + z * z <= r * r


@numba.njit(cache=True)
def _cull(o, d, tmax, body_c, body_r, body_start, link_c, link_r, excluded):
    """Rays that may hit each moving link, grouped by link: (offsets (L+1,), ray indices)."""
    n, nb, nl = o.shape[0], body_c.shape[0], link_c.shape[0]
    offsets = np.zeros(nl + 1, np.int64)
    for rep in range(2):  # count the (ray, link) candidates, then fill them in the same order
        if rep == 1:
            for j in range(nl):
                offsets[j + 1] += offsets[j]
            rays = np.empty(offsets[nl], np.int64)
            fill = offsets[:-1].copy()
        for i in range(n):
            ox, oy, oz = np.float64(o[i, 0]), np.float64(o[i, 1]), np.float64(o[i, 2])
            dx, dy, dz = np.float64(d[i, 0]), np.float64(d[i, 1]), np.float64(d[i, 2])
            tm = np.float64(tmax[i])
            for b in range(nb):
                # Body sphere first, then the spheres of its links
                if b == excluded or not _reaches(
                    ox, oy, oz, dx, dy, dz, tm, body_c[b, 0], body_c[b, 1], body_c[b, 2], body_r[b]
                ):
                    continue
                for j in range(body_start[b], body_start[b + 1]):
                    if _reaches(
                        ox,
                        oy,
                        oz,
                        dx,
                        dy,
                        dz,
                        tm,
                        link_c[j, 0],
                        link_c[j, 1],
                        link_c[j, 2],
                        link_r[j],
                    ):
                        if rep == 0:
                            offsets[j + 1] += 1
                        else:
                            rays[fill[j]] = i
                            fill[j] += 1
    return offsets, rays


@numba.njit(cache=True)
def _shared_origin(o) -> bool:
    for i in range(1, o.shape[0]):
        if o[i, 0] != o[0, 0] or o[i, 1] != o[0, 1] or o[i, 2] != o[0, 2]:
            return False
    return True


@numba.njit(cache=True)
def _cones(origin, centres, radii):
    """Unit directions to spheres, cosines of their half-angles (-2 if the origin is inside)
    and the distance to their near side, as seen from ``origin``."""
    k = centres.shape[0]
    u = np.empty((k, 3))
    cos = np.empty(k)
    near = np.empty(k)
    for j in range(k):
        vx, vy, vz = centres[j, 0] - origin[0], centres[j, 1] - origin[1], centres[j, 2] - origin[2]
        dist = math.sqrt(vx * vx + vy * vy + vz * vz)
        near[j] = dist - radii[j]
        if dist <= radii[j]:
            u[j, 0], u[j, 1], u[j, 2], cos[j] = 1.0, 0.0, 0.0, -2.0
        else:
            u[j, 0], u[j, 1], u[j, 2] = vx / dist, vy / dist, vz / dist
            cos[j] = math.sqrt(1.0 - (radii[j] / dist) ** 2)
    return u, cos, near


@numba.njit(cache=True)
def _active_bodies(origin, d, tmax, bu, bcos, bnear, excluded):
    """Bodies a fan of rays from ``origin`` can reach: those inside the fan's own cone of
    directions (a few columns span a narrow one) and nearer than its longest ray."""
    n, nb = d.shape[0], bu.shape[0]
    # The fan's cone: mean direction and the widest angle from it
    ax, ay, az, tfar = 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        ax += d[i, 0]
        ay += d[i, 1]
        az += d[i, 2]
        tfar = max(tfar, tmax[i])
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    half = math.pi
    if norm > 1e-3 * n:
        ax, ay, az = ax / norm, ay / norm, az / norm
        lo = 1.0
        for i in range(n):
            lo = min(lo, d[i, 0] * ax + d[i, 1] * ay + d[i, 2] * az)
        half = math.acos(max(-1.0, lo))
    active = np.zeros(nb, np.bool_)
    for b in range(nb):
        if b == excluded or bnear[b] > tfar:
            continue
        if bcos[b] < -1.0 or half >= math.pi:
            active[b] = True
            continue
        c = min(1.0, max(-1.0, bu[b, 0] * ax + bu[b, 1] * ay + bu[b, 2] * az))
        active[b] = math.acos(c) - math.acos(bcos[b]) <= half + 1e-6
    return active


@numba.njit(cache=True)
def _cull_fans(fan_o, d, tmax, starts, body_c, body_r, body_start, link_c, link_r, excluded):
    """``_cull`` for fans of rays, each sharing one origin (a lidar's step): sphere tests
    become cone tests. Fan ``g`` is rays ``starts[g]:starts[g + 1]`` from ``fan_o[g]``, blind
    to body ``excluded[g]``. Candidates are grouped by link, and within a link by fan and ray,
    so the result is the same whether fans are culled together or one at a time.
    """
    nf, nl = fan_o.shape[0], link_c.shape[0]
    offsets = np.zeros(nl + 1, np.int64)
    rays = np.empty(0, np.int64)
    fill = np.zeros(nl, np.int64)
    for rep in range(2):  # count the (ray, link) candidates, then fill them in the same order
        if rep == 1:
            for j in range(nl):
                offsets[j + 1] += offsets[j]
            rays = np.empty(offsets[nl], np.int64)
            fill[:] = offsets[:-1]
        for g in range(nf):
            s, e = starts[g], starts[g + 1]
            if e == s:
                continue
            origin = fan_o[g].astype(np.float64)
            bu, bcos, bnear = _cones(origin, body_c, body_r)
            lu, lcos, lnear = _cones(origin, link_c, link_r)
            active = _active_bodies(origin, d[s:e], tmax[s:e], bu, bcos, bnear, excluded[g])
            # Per ray: body cone, then its links' cones
            for b in range(body_c.shape[0]):
                if not active[b]:
                    continue
                for i in range(s, e):
                    dx, dy, dz, tm = d[i, 0], d[i, 1], d[i, 2], tmax[i]
                    if tm < bnear[b] or dx * bu[b, 0] + dy * bu[b, 1] + dz * bu[b, 2] < bcos[b]:
                        continue
                    for j in range(body_start[b], body_start[b + 1]):
                        if tm >= lnear[j] and (
                            dx * lu[j, 0] + dy * lu[j, 1] + dz * lu[j, 2] >= lcos[j]
                        ):
                            if rep == 0:
                                offsets[j + 1] += 1
                            else:
                                rays[fill[j]] = i
                                fill[j] += 1
    return offsets, rays


@numba.njit(cache=True)
def _to_local(o, d, tmax, rays, offsets, rot, pos, box_lo, box_hi):
    """Candidate rays carried into their link's inertial frame, grouped as ``rays`` is, less
    those that miss the link's box there (its triangles' bounds: an exact test, cheaper than
    a query). Returns the kept (offsets, rays, local origins, local directions)."""
    lo = np.empty((rays.size, 3), np.float32)
    ld = np.empty((rays.size, 3), np.float32)
    kept = np.empty(rays.size, np.int64)
    out = np.zeros(offsets.size, np.int64)
    w = 0
    for j in range(offsets.size - 1):
        for k in range(offsets[j], offsets[j + 1]):
            i = rays[k]
            x, y, z = o[i, 0] - pos[j, 0], o[i, 1] - pos[j, 1], o[i, 2] - pos[j, 2]
            for a in range(3):  # R^T v: column a of R
                lo[w, a] = x * rot[j, 0, a] + y * rot[j, 1, a] + z * rot[j, 2, a]
                ld[w, a] = d[i, 0] * rot[j, 0, a] + d[i, 1] * rot[j, 1, a] + d[i, 2] * rot[j, 2, a]
            # Slab test of the segment [0, tmax] against the box
            t0, t1 = 0.0, np.float64(tmax[i])
            for a in range(3):
                oa, da = np.float64(lo[w, a]), np.float64(ld[w, a])
                if abs(da) < 1e-12:
                    if oa < box_lo[j, a] or oa > box_hi[j, a]:
                        t0, t1 = 1.0, 0.0
                else:
                    ta, tb = (box_lo[j, a] - oa) / da, (box_hi[j, a] - oa) / da
                    t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 <= t1:
                kept[w] = i
                w += 1
        out[j + 1] = w
    return out, kept[:w], lo[:w], ld[:w]


@numba.njit(cache=True)
def _dynamic_candidates(
    o, d, tmax, body_c, body_r, body_start, link_c, link_r, rot, pos, box_lo, box_hi, excluded
):
    """One compiled call per cast of rays with their own origins: cull (as one fan when they
    share an origin), then carry the candidates into their links' frames. Returns (offsets,
    rays, local origins, local directions)."""
    if _shared_origin(o):
        starts = np.array([0, o.shape[0]], np.int64)
        fan_excluded = np.array([excluded], np.int64)
        offsets, rays = _cull_fans(
            o[:1], d, tmax, starts, body_c, body_r, body_start, link_c, link_r, fan_excluded
        )
    else:
        offsets, rays = _cull(o, d, tmax, body_c, body_r, body_start, link_c, link_r, excluded)
    return _to_local(o, d, tmax, rays, offsets, rot, pos, box_lo, box_hi)


@numba.njit(cache=True)
def _fan_candidates(
    fan_o,
    o,
    d,
    tmax,
    starts,
    body_c,
    body_r,
    body_start,
    link_c,
    link_r,
    rot,
    pos,
    box_lo,
    box_hi,
    excluded,
):
    """``_dynamic_candidates`` for fans of rays (``EmbreeCaster.cast_fans``)."""
    offsets, rays = _cull_fans(
        fan_o, d, tmax, starts, body_c, body_r, body_start, link_c, link_r, excluded
    )
    return _to_local(o, d, tmax, rays, offsets, rot, pos, box_lo, box_hi)


@numba.njit(cache=True)
def _fan_origins(fan_o, starts):
    """Each ray's origin, its fan's (``np.repeat``'s result at a quarter of its cost here)."""
    o = np.empty((starts[-1], 3), fan_o.dtype)
    for g in range(fan_o.shape[0]):
        for i in range(starts[g], starts[g + 1]):
            o[i, 0], o[i, 1], o[i, 2] = fan_o[g, 0], fan_o[g, 1], fan_o[g, 2]
    return o


@numba.njit(cache=True)
def _distances(best, far):
    """float64 distances of float32 ones, ``inf`` where nothing was nearer than ``far``."""
    out = np.empty(best.size)
    for i in range(best.size):
        out[i] = np.inf if best[i] >= far else best[i]
    return out


@numba.njit(cache=True)
def _bounding_spheres(rot, pos, local_c, link_r, body_start):
    """World centres of the links' spheres, and each body's sphere around its links'."""
    nl, nb = rot.shape[0], body_start.shape[0] - 1
    link_c = np.empty((nl, 3))
    for j in range(nl):
        for a in range(3):
            link_c[j, a] = pos[j, a] + (
                rot[j, a, 0] * local_c[j, 0]
                + rot[j, a, 1] * local_c[j, 1]
                + rot[j, a, 2] * local_c[j, 2]
            )
    body_c = np.zeros((nb, 3))
    body_r = np.zeros(nb)
    for b in range(nb):
        s, e = body_start[b], body_start[b + 1]
        for j in range(s, e):
            body_c[b] += link_c[j]
        body_c[b] /= max(e - s, 1)
        for j in range(s, e):
            dx = link_c[j, 0] - body_c[b, 0]
            dy = link_c[j, 1] - body_c[b, 1]
            dz = link_c[j, 2] - body_c[b, 2]
            body_r[b] = max(body_r[b], math.sqrt(dx * dx + dy * dy + dz * dz) + link_r[j])
    return link_c, body_c, body_r


@numba.njit(cache=True)
def _quat_matrices(quat):
    """Rotation matrices (L, 3, 3) of (x, y, z, w) quaternions, as Bullet forms them."""
    n = quat.shape[0]
    rot = np.empty((n, 3, 3))
    for j in range(n):
        x, y, z, w = quat[j, 0], quat[j, 1], quat[j, 2], quat[j, 3]
        norm2 = x * x + y * y + z * z + w * w
        s = 2.0 / norm2 if norm2 > 1e-300 else 0.0  # a zero quaternion: no turn
        xs, ys, zs = x * s, y * s, z * s
        wx, wy, wz = w * xs, w * ys, w * zs
        xx, xy, xz = x * xs, x * ys, x * zs
        yy, yz, zz = y * ys, y * zs, z * zs
        rot[j, 0, 0], rot[j, 0, 1], rot[j, 0, 2] = 1.0 - (yy + zz), xy - wz, xz + wy
        rot[j, 1, 0], rot[j, 1, 1], rot[j, 1, 2] = xy + wz, 1.0 - (xx + zz), yz - wx
        rot[j, 2, 0], rot[j, 2, 1], rot[j, 2, 2] = xz - wy, yz + wx, 1.0 - (xx + yy)
    return rot


@register_caster("embree")
class EmbreeCaster:
    name = "embree"

    def __init__(
        self,
        *,
        num_threads: int = 1,
        facet_tolerance_m: float = 2e-4,
        gjk_slack_m: float = 5e-4,
        gjk_radius_m: float = 5e-4,
        plane_half_size_m: float = 500.0,
        heightfields: Sequence[Heightfield] = (),
        triangles: Sequence[LinkTriangles] = (),
        api: str = "direct",
        robust: bool = False,
        build_quality: str = "high",
    ) -> None:
        """``heightfields`` and ``triangles`` supply what PyBullet cannot report (heightfields,
        concave vertex-list meshes). ``num_threads`` threads share the static part of a cast
        (the bulk of it; ``scenes.DirectScenes``), the rest runs on the calling thread. ``api``
        names the scene API
        (``scenes.SCENE_APIS``; ``self.api`` is the one in use after any fallback), ``robust``
        and ``build_quality`` how it builds scenes (``scenes.py`` weighs them)."""
        self.tolerance = facet_tolerance_m
        self.cylinder_inflation = gjk_slack_m
        self.convex_shell = gjk_radius_m
        self.plane_half_size = plane_half_size_m
        self._supplied: dict[tuple[int, int], np.ndarray] = {}
        self._supply(heightfields, triangles)
        self._scene_api = make_scenes(
            api, robust=robust, quality=build_quality, threads=num_threads
        )
        self.api = self._scene_api.name
        self.client_id: int | None = None
        self._static: object | None = None
        self.static_triangles = 0
        self._clear_dynamic()

    def _supply(self, heightfields: Sequence[Heightfield], triangles: Sequence[LinkTriangles]):
        for hf in heightfields:
            self._supplied[(hf.body, hf.link)] = heightfield_link_triangles(hf)
        for lt in triangles:
            self._supplied[(lt.body, lt.link)] = np.asarray(lt.triangles, float)

    def _clear_dynamic(self) -> None:
        self._bodies: list[int] = []
        self._body_links: list[list[int]] = []
        self._robots: set[int] = set()
        self._body_index: dict[int, int] = {}
        self._body_start = np.zeros(1, np.int64)
        self._scenes: list[object] = []
        self._link_scenes: object = self._scene_api.group([])
        self._local_c = np.zeros((0, 3))
        self._link_r = np.zeros(0)
        self._box_lo = np.zeros((0, 3))
        self._box_hi = np.zeros((0, 3))
        self._rot = np.zeros((0, 3, 3))
        self._pos = np.zeros((0, 3))
        self._link_c = np.zeros((0, 3))
        self._body_c = np.zeros((0, 3))
        self._body_r = np.zeros(0)

    def _link_triangles(self, body: int, link: int, *, dynamic: bool) -> np.ndarray | None:
        assert self.client_id is not None
        tris = link_triangles(
            self.client_id,
            body,
            link,
            tolerance=self.tolerance,
            plane_half_size=self.plane_half_size,
            supplied=self._supplied,
            cylinder_inflation=self.cylinder_inflation,
            convex_shell=self.convex_shell if dynamic else 0.0,
        )
        if tris is None and has_extent(self.client_id, body, link):
            warnings.warn(
                f"body {body} link {link} has a collider the embree caster cannot read "
                "(a heightfield?); supply it",
                stacklevel=3,
            )
        return tris

    def sync(self, client_id: int, *, robots: Iterable[int | HasBodyId] | None = None) -> None:
        self.client_id = client_id
        forced = set(body_ids(robots) or [])
        self._clear_dynamic()
        local_c, link_r, box_lo, box_hi, starts = [], [], [], [], [0]
        static_bodies = []
        for body in all_bodies(client_id):
            if body not in forced and is_static(client_id, body):
                static_bodies.append(body)
                continue
            links_with_geometry = []
            for link, tris in self._moving_parts(body):
                # A moving link: its own scene in its inertial frame plus a bounding sphere
                verts = tris.reshape(-1, 3)
                centre = (verts.min(0) + verts.max(0)) / 2
                self._scenes.append(self._scene_api.build(tris))
                local_c.append(centre)
                link_r.append(float(np.linalg.norm(verts - centre, axis=1).max()) + 1e-4)
                box_lo.append(verts.min(0) - 1e-4)  # padded: float32 rays, never too tight
                box_hi.append(verts.max(0) + 1e-4)
                links_with_geometry.append(link)
            if links_with_geometry:
                self._bodies.append(body)
                self._body_links.append(links_with_geometry)
                starts.append(starts[-1] + len(links_with_geometry))
        self._link_scenes = self._scene_api.group(self._scenes)
        self._robots = forced | set(self._bodies)
        self._body_index = {b: i for i, b in enumerate(self._bodies)}
        self._body_start = np.asarray(starts, np.int64)
        self._local_c = np.asarray(local_c, float).reshape(-1, 3)
        self._link_r = np.asarray(link_r, float)
        self._box_lo = np.asarray(box_lo, float).reshape(-1, 3)
        self._box_hi = np.asarray(box_hi, float).reshape(-1, 3)
        self._build_static(static_bodies)
        self.update_dynamic()

    def _moving_parts(self, body: int) -> list[tuple[int, np.ndarray]]:
        """(link, triangles in its inertial frame) of a moving body, one per link that moves
        on its own: the base carries every rigid link (``rigid_links``: sensor mounts, wheels
        spinning on their axles) posed in its frame, so that a Jackal is one scene, one pose
        to read per step and one culling sphere instead of six."""
        assert self.client_id is not None
        rigid = set(rigid_links(self.client_id, body))
        base: list[np.ndarray] = []
        parts: list[tuple[int, np.ndarray]] = []
        for link in link_indices(self.client_id, body):
            tris = self._link_triangles(body, link, dynamic=True)
            if tris is None:
                continue
            if link < 0:
                base.append(tris)
            elif link in rigid:
                rot, pos = relative_inertial_pose(self.client_id, body, link)
                base.append(tris @ rot.T + pos)
            else:
                parts.append((link, tris))
        return ([(-1, np.concatenate(base))] if base else []) + parts

    def sync_static(
        self,
        *,
        heightfields: Sequence[Heightfield] = (),
        triangles: Sequence[LinkTriangles] = (),
    ) -> None:
        """Re-read only the static bodies, keeping the moving ones' meshes: what a world reset
        needs (new scene, same robots), without the 0.3 to 0.5 s of rebuilding the robots'
        links. ``heightfields`` and ``triangles`` supply the new scene's unreadable parts.
        Falls back to a full ``sync`` if the client's moving bodies are not the ones synced."""
        if self.client_id is None:
            raise RuntimeError("call sync(client_id) before sync_static")
        client = self.client_id
        kept = set(self._bodies)
        # What was supplied for bodies that are gone goes with them
        self._supplied = {k: v for k, v in self._supplied.items() if k[0] in kept}
        self._supply(heightfields, triangles)
        bodies = all_bodies(client)
        static_bodies = [b for b in bodies if b not in self._robots and is_static(client, b)]
        moving = set(bodies) - set(static_bodies)
        if not moving <= self._robots or not kept <= moving:
            self.sync(client, robots=self._robots & moving)
            return
        self._build_static(static_bodies)
        self.update_dynamic()

    def _build_static(self, bodies: list[int]) -> None:
        """Static bodies (mass 0, not robots): one scene of world-frame triangles."""
        assert self.client_id is not None
        parts = []
        for body in bodies:
            for link in link_indices(self.client_id, body):
                tris = self._link_triangles(body, link, dynamic=False)
                if tris is not None:
                    parts.append(world_triangles(self.client_id, body, link, tris))
        if parts:
            tris = np.concatenate(parts)
            self.static_triangles = len(tris)
            self._static = self._scene_api.build(tris)
        else:
            self._static, self.static_triangles = None, 0

    def update_dynamic(self) -> None:
        if self.client_id is None:
            raise RuntimeError("call sync(client_id) before update_dynamic")
        c = self.client_id
        # Inertial frames of the moving links: base first, then the links, in sync order
        frames: list[float] = []
        for body, links in zip(self._bodies, self._body_links, strict=True):
            if links[0] < 0:
                xyz, quat = p.getBasePositionAndOrientation(body, physicsClientId=c)
                frames += (*xyz, *quat)
            moving = links[1:] if links[0] < 0 else links
            if moving:
                for state in p.getLinkStates(
                    body, moving, computeForwardKinematics=1, physicsClientId=c
                ):
                    frames += (*state[0], *state[1])
        poses = np.asarray(frames, float).reshape(-1, 7)
        self._pos = poses[:, :3]
        self._rot = _quat_matrices(poses[:, 3:])
        # Bounding spheres in the world: links, then each body around its links
        self._link_c, self._body_c, self._body_r = _bounding_spheres(
            self._rot, self._pos, self._local_c, self._link_r, self._body_start
        )

    def _excluded_index(self, exclude_robot: int | None) -> int:
        if exclude_robot is None:
            return -1
        if exclude_robot not in self._robots:
            raise ValueError(f"body {exclude_robot} was not given as a robot to sync")
        return self._body_index.get(exclude_robot, -1)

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
        excluded = self._excluded_index(exclude_robot)
        o = np.ascontiguousarray(np.reshape(origins, (-1, 3)), dtype=_F32)
        d = np.ascontiguousarray(np.reshape(directions, (-1, 3)), dtype=_F32)
        best = self._cast_static(o, d, max_range)
        if self._scenes and len(o):
            self._cast_links(
                best,
                *_dynamic_candidates(
                    o,
                    d,
                    best,
                    *self._moving_state(),
                    excluded,
                ),
            )
        return self._distances(best, max_range)

    def cast_fans(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        counts: Sequence[int] | np.ndarray,
        max_range: float,
        *,
        exclude_robots: Sequence[int | None],
    ) -> np.ndarray:
        """Several lidars' rays in one call: the same distances as one ``cast`` per fan, with
        one static query and one query per reachable link for all of them (per-call costs
        are most of a step's small batches)."""
        if self.client_id is None:
            raise RuntimeError("call sync(client_id) before cast_fans")
        fan_o = np.ascontiguousarray(np.reshape(origins, (-1, 3)), dtype=_F32)
        counts = np.asarray(counts, np.int64)
        if len(counts) != len(fan_o) or len(exclude_robots) != len(fan_o):
            raise ValueError("one count and one exclude_robots entry per fan origin")
        excluded = np.array([self._excluded_index(b) for b in exclude_robots], np.int64)
        d = np.ascontiguousarray(np.reshape(directions, (-1, 3)), dtype=_F32)
        if counts.sum() != len(d):
            raise ValueError(f"counts add up to {counts.sum()} rays, got {len(d)} directions")
        starts = np.zeros(len(counts) + 1, np.int64)
        np.cumsum(counts, out=starts[1:])
        o = _fan_origins(fan_o, starts)
        best = self._cast_static(o, d, max_range)
        if self._scenes and len(o):
            self._cast_links(
                best,
                *_fan_candidates(
                    fan_o,
                    o,
                    d,
                    best,
                    starts,
                    *self._moving_state(),
                    excluded,
                ),
            )
        return self._distances(best, max_range)

    def _moving_state(self) -> tuple[np.ndarray, ...]:
        """The moving links' bounding spheres, poses and boxes, as the culling kernels take
        them (after ``update_dynamic``)."""
        return (
            self._body_c, self._body_r, self._body_start, self._link_c, self._link_r,
            self._rot, self._pos, self._box_lo, self._box_hi,
        )  # fmt: skip

    def _cast_static(self, o: np.ndarray, d: np.ndarray, max_range: float) -> np.ndarray:
        """Static world: one query for every ray; float32 distances, ``max_range`` for none."""
        best = np.full(len(o), max_range, _F32)
        if self._static is not None and len(o):
            self._scene_api.intersect(self._static, o, d, best)
        return best

    def _cast_links(
        self,
        best: np.ndarray,
        offsets: np.ndarray,
        rays: np.ndarray,
        lo: np.ndarray,
        ld: np.ndarray,
    ) -> None:
        """Moving links: the culled candidates, in each link's frame, against its scene;
        shortens ``best`` in place."""
        if rays.size:
            self._scene_api.intersect_groups(self._link_scenes, offsets, rays, lo, ld, best)

    @staticmethod
    def _distances(best: np.ndarray, max_range: float) -> np.ndarray:
        return _distances(best, _F32(max_range))
