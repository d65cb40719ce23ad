"""Triangle soups of PyBullet's collision primitives, for mesh-based ray casters.

Every function returns float64 triangles ``(T, 3, 3)`` in the shape's own frame, with Bullet's
conventions: boxes by half extents, cylinders and capsules along local z and centred, heightfields
centred on the middle of their height range. Curved surfaces are faceted so that the surface
error stays below ``tolerance`` metres: vertices are pushed slightly outside the true surface so
that the facets straddle it, which halves the error for the same number of facets.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection

_MIN_SEGMENTS = 8


def segments_for(radius: float, tolerance: float) -> int:
    """Facets around a circle of ``radius`` so the straddling polygon stays within ``tolerance``.

    A polygon with vertices at ``s * r`` (``s = 2 / (1 + cos(pi / n))``) deviates from the circle
    by ``r (1 - cos(pi/n)) / (1 + cos(pi/n))`` at most, inside and outside alike.
    """
    if radius <= 0.0:
        return _MIN_SEGMENTS
    n = _MIN_SEGMENTS
    while radius * (1 - math.cos(math.pi / n)) / (1 + math.cos(math.pi / n)) > tolerance:
        n = int(math.ceil(n * 1.25))
    return n


def _straddle(n: int) -> float:
    return 2.0 / (1.0 + math.cos(math.pi / n))


def box_triangles(half_extents: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """12 triangles of an axis-aligned box centred on the origin."""
    h = np.asarray(half_extents, float)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * h
    # Corner index = 4*ix + 2*iy + iz; two triangles per face
    faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],  # x-
            [4, 6, 7],
            [4, 7, 5],  # x+
            [0, 4, 5],
            [0, 5, 1],  # y-
            [2, 3, 7],
            [2, 7, 6],  # y+
            [0, 2, 6],
            [0, 6, 4],  # z-
            [1, 5, 7],
            [1, 7, 3],  # z+
        ]
    )
    return corners[faces]


def lathe_triangles(profile: np.ndarray, n: int) -> np.ndarray:
    """Revolve a profile of (radius, z) points about z with ``n`` segments.

    Points with radius 0 collapse to the axis; the degenerate triangles they would make are
    dropped. The radial coordinate is scaled to straddle the true surface.
    """
    prof = np.asarray(profile, float)
    phi = np.arange(n) * (2 * math.pi / n)
    r = prof[:, 0:1] * _straddle(n)
    z = np.broadcast_to(prof[:, 1:2], (len(prof), n))
    ring = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    a, b = ring[:-1], ring[1:]
    a1, b1 = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    tris = np.concatenate(
        [np.stack([a, a1, b1], axis=2), np.stack([a, b1, b], axis=2)], axis=1
    ).reshape(-1, 3, 3)
    # Drop zero-area triangles at the poles
    area2 = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    return tris[area2 > 1e-14]


def cylinder_triangles(radius: float, height: float, *, tolerance: float) -> np.ndarray:
    """Closed cylinder along z, centred on the origin (Bullet's ``GEOM_CYLINDER``)."""
    n = segments_for(radius, tolerance)
    z = height / 2
    return lathe_triangles(np.array([[0, -z], [radius, -z], [radius, z], [0, z]]), n)


def _arc(radius: float, z0: float, n_lat: int, *, upper: bool) -> np.ndarray:
    """Quarter arc of a sphere profile from the equator to a pole, straddling the surface."""
    theta = np.linspace(0.0, math.pi / 2, n_lat + 1)
    if not upper:
        theta = -theta[::-1]
    rr = radius * _straddle(2 * n_lat * 2)
    return np.stack([rr * np.cos(theta), z0 + rr * np.sin(theta)], -1)


def sphere_triangles(radius: float, *, tolerance: float) -> np.ndarray:
    """UV sphere centred on the origin (Bullet's ``GEOM_SPHERE``)."""
    n = segments_for(radius, tolerance / 2)
    n_lat = max(2, n // 4)
    lower = _arc(radius, 0.0, n_lat, upper=False)
    upper = _arc(radius, 0.0, n_lat, upper=True)
    return lathe_triangles(np.concatenate([lower, upper[1:]]), n)


def capsule_triangles(radius: float, length: float, *, tolerance: float) -> np.ndarray:
    """Capsule along z: a cylinder of ``length`` with hemispherical caps (``GEOM_CAPSULE``)."""
    n = segments_for(radius, tolerance / 2)
    n_lat = max(2, n // 4)
    lower = _arc(radius, -length / 2, n_lat, upper=False)
    upper = _arc(radius, length / 2, n_lat, upper=True)
    return lathe_triangles(np.concatenate([lower, upper]), n)


def plane_triangles(
    normal: np.ndarray | tuple[float, float, float], *, half_size: float
) -> np.ndarray:
    """A square of ``2 * half_size`` through the origin standing in for an infinite plane."""
    nrm = np.asarray(normal, float)
    nrm = nrm / np.linalg.norm(nrm)
    helper = np.array([1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(nrm, helper)
    u /= np.linalg.norm(u)
    v = np.cross(nrm, u)
    c = half_size * np.array([u + v, -u + v, -u - v, u - v])
    return np.array([[c[0], c[1], c[2]], [c[0], c[2], c[3]]])


def heightfield_triangles(
    data: np.ndarray,
    num_rows: int,
    num_cols: int,
    mesh_scale: np.ndarray | tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> np.ndarray:
    """Bullet's triangulation of a ``GEOM_HEIGHTFIELD`` in its collision frame.

    Arguments are those given to ``p.createCollisionShape``: ``data[j * num_rows + i]`` is the
    height at x index ``i`` (``num_rows`` samples along x) and y index ``j`` (``num_cols`` along
    y). Bullet centres the grid on x and y and on the middle of the height range, and splits each
    cell along its (i+1, j)-(i, j+1) diagonal (checked against ``rayTestBatch``).
    """
    sx, sy, sz = (float(s) for s in mesh_scale)
    h = np.asarray(data, float).reshape(num_cols, num_rows)
    xs = (np.arange(num_rows) - (num_rows - 1) / 2) * sx
    ys = (np.arange(num_cols) - (num_cols - 1) / 2) * sy
    gx, gy = np.meshgrid(xs, ys)
    gz = (h - (h.max() + h.min()) / 2) * sz
    v = np.stack([gx, gy, gz], -1)
    v00, v10, v01, v11 = v[:-1, :-1], v[:-1, 1:], v[1:, :-1], v[1:, 1:]
    first = np.stack([v00, v10, v01], axis=-2).reshape(-1, 3, 3)
    second = np.stack([v10, v11, v01], axis=-2).reshape(-1, 3, 3)
    return np.concatenate([first, second])


def convex_hull_triangles(vertices: np.ndarray, *, offset: float = 0.0) -> np.ndarray:
    """Hull of a point set, its faces moved ``offset`` outwards: what Bullet collides with for a
    convex ``GEOM_MESH`` (the hull grown by its collision margin)."""
    pts = np.asarray(vertices, float)
    hull = ConvexHull(pts)
    if offset > 0.0:
        # Shift every face plane out, then take the hull of the planes' intersection
        planes = hull.equations.copy()
        planes[:, 3] -= offset
        inner = pts[hull.vertices].mean(axis=0)
        pts = HalfspaceIntersection(planes, inner).intersections
        hull = ConvexHull(pts)
    return pts[hull.simplices]


def _icosphere_directions(subdivisions: int = 1) -> np.ndarray:
    """Unit vertices of an icosahedron subdivided ``subdivisions`` times (42 for one)."""
    g = (1 + math.sqrt(5)) / 2
    v = [[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g]]
    v += [[0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]]
    pts = np.asarray(v, float)
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    for _ in range(subdivisions):
        hull = ConvexHull(pts)
        edges = np.concatenate(
            [hull.simplices[:, [0, 1]], hull.simplices[:, [1, 2]], hull.simplices[:, [2, 0]]]
        )
        edges = np.unique(np.sort(edges, axis=1), axis=0)
        mid = pts[edges[:, 0]] + pts[edges[:, 1]]
        pts = np.concatenate([pts, mid / np.linalg.norm(mid, axis=1, keepdims=True)])
    return pts


def rounded_hull_triangles(core: np.ndarray, *, radius: float) -> np.ndarray:
    """``hull(core)`` grown by a ball of ``radius``: how Bullet's GJK sees a convex shape.

    Bullet collides with a convex shape as its core hull plus a ball of its collision margin:
    rounded edges, not face planes pushed out, whose sharp corners would reach ~1.4 margins
    further and catch rays that Bullet lets pass. The ball is a once-subdivided icosahedron
    (42 directions) plus the core's face normals, so flat faces sit exactly ``radius`` out and
    the rounding stays within 1.6 % of ``radius`` of the sphere.
    """
    pts = np.asarray(core, float)
    hull = ConvexHull(pts)
    if radius <= 0.0:
        return pts[hull.simplices]
    normals = np.unique(np.round(hull.equations[:, :3], 12), axis=0)
    dirs = np.concatenate([_icosphere_directions(1), normals])
    grown = (pts[hull.vertices][:, None, :] + radius * dirs[None]).reshape(-1, 3)
    return grown[ConvexHull(grown).simplices]
