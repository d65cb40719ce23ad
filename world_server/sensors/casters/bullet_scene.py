"""Read a PyBullet client's collision geometry as triangles, for mirroring it into other casters.

Frames, as PyBullet reports them (checked in the tests): ``getCollisionShapeData`` gives each
shape's frame relative to its link's centre-of-mass (inertial) frame; ``getMeshData`` gives a
convex mesh's vertices already in that inertial frame, scaled; ``getBasePositionAndOrientation``
and ``getLinkState(...)[0:2]`` give the inertial frames in the world. So a link's triangles are
stored once in its inertial frame and posed by that frame.

PyBullet cannot report heightfields or concave triangle meshes built from vertex lists; the world
that built them passes their data in (``Heightfield``, ``LinkTriangles``).
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pybullet as p

from . import tessellate


class HasBodyId(Protocol):
    body_id: int


@dataclass(frozen=True)
class Heightfield:
    """The arguments a ``GEOM_HEIGHTFIELD`` was created with (``heightfieldData`` etc.).

    ``frame_pos``/``frame_orn`` is the shape's frame relative to the link's inertial frame: the
    identity for a heightfield made the usual way (a mass-0 body with default frames).
    """

    body: int
    data: np.ndarray
    num_rows: int
    num_cols: int
    mesh_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    link: int = -1
    frame_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame_orn: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class LinkTriangles:
    """Triangles ``(T, 3, 3)`` of one link in its inertial frame, supplied by the caller."""

    body: int
    link: int
    triangles: np.ndarray


def body_ids(robots: Iterable[int | HasBodyId] | None) -> list[int] | None:
    """Accept body ids or objects with a ``body_id`` (e.g. the world's ``Robot``)."""
    if robots is None:
        return None
    return [r if isinstance(r, int) else int(r.body_id) for r in robots]


def all_bodies(client_id: int) -> list[int]:
    n = p.getNumBodies(physicsClientId=client_id)
    return [p.getBodyUniqueId(i, physicsClientId=client_id) for i in range(n)]


def link_indices(client_id: int, body: int) -> list[int]:
    """-1 (the base) followed by every link of the body."""
    return [-1, *range(p.getNumJoints(body, physicsClientId=client_id))]


def is_static(client_id: int, body: int) -> bool:
    """A body no physics can move: mass 0 for its base and every link."""
    return all(
        p.getDynamicsInfo(body, link, physicsClientId=client_id)[0] == 0.0
        for link in link_indices(client_id, body)
    )


def _rotation(quat: tuple[float, ...]) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)


def _posed(triangles: np.ndarray, pos: tuple[float, ...], orn: tuple[float, ...]) -> np.ndarray:
    return triangles @ _rotation(orn).T + np.asarray(pos, float)


def collision_margin(client_id: int, body: int, link: int) -> float:
    """The link's collision margin (``getDynamicsInfo``); URDF shapes get 1 mm."""
    return float(p.getDynamicsInfo(body, link, physicsClientId=client_id)[-1])


def _box_corners(half_extents: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * (
        half_extents
    )


def _mesh_part(
    client_id: int,
    body: int,
    link: int,
    shape_index: int,
    shape: tuple,
    n_shapes: int,
    *,
    grow: float,
) -> np.ndarray | None:
    """Convex mesh from ``getMeshData`` (the vertices Bullet really uses, e.g. the 32-gon hull
    of a URDF cylinder) grown by a ball of ``grow``; else the mesh file through trimesh
    (concave, not grown)."""
    idx = shape_index if n_shapes > 1 else -1
    n, verts = p.getMeshData(body, link, collisionShapeIndex=idx, physicsClientId=client_id)
    if n >= 4:
        return tessellate.rounded_hull_triangles(np.asarray(verts, float), radius=grow)
    filename = shape[4].decode() if isinstance(shape[4], bytes) else str(shape[4])
    if not os.path.isfile(filename):
        return None
    import trimesh

    mesh = trimesh.load(filename, force="mesh")
    tris = np.asarray(mesh.triangles, float) * np.asarray(shape[3], float)
    return _posed(tris, shape[5], shape[6])


def link_triangles(
    client_id: int,
    body: int,
    link: int,
    *,
    tolerance: float,
    plane_half_size: float,
    supplied: Mapping[tuple[int, int], np.ndarray],
    cylinder_inflation: float = 0.0,
    convex_shell: float = 0.0,
) -> np.ndarray | None:
    """All collision triangles of one link in its inertial frame, or None if it has none.

    Convex meshes are mirrored as Bullet's GJK sees them: the hull ``getMeshData`` reports,
    grown by a ball of the link's collision margin (rounded, see
    ``tessellate.rounded_hull_triangles``). ``convex_shell`` grows boxes and convex meshes by a
    further rounded shell (a box keeps its extents, its core being them less the margin; with
    no shell it is its plain 12 triangles). ``cylinder_inflation`` grows implicit cylinders.
    """
    if (body, link) in supplied:
        return supplied[(body, link)]
    shapes = p.getCollisionShapeData(body, link, physicsClientId=client_id)
    margin = collision_margin(client_id, body, link) if shapes else 0.0
    parts: list[np.ndarray] = []
    for k, shape in enumerate(shapes):
        geom, dims = shape[2], shape[3]
        # Primitive in its shape frame, then into the link's inertial frame
        if geom == p.GEOM_BOX and convex_shell > 0.0:
            half = np.asarray(dims, float) / 2
            core = _box_corners(np.maximum(half - margin, 0.0))
            tris = tessellate.rounded_hull_triangles(core, radius=margin + convex_shell)
        elif geom == p.GEOM_BOX:
            tris = tessellate.box_triangles(np.asarray(dims, float) / 2)
        elif geom == p.GEOM_CYLINDER:
            grow = cylinder_inflation
            tris = tessellate.cylinder_triangles(
                dims[1] + grow, dims[0] + 2 * grow, tolerance=tolerance
            )
        elif geom == p.GEOM_SPHERE:
            tris = tessellate.sphere_triangles(dims[0], tolerance=tolerance)
        elif geom == p.GEOM_CAPSULE:
            tris = tessellate.capsule_triangles(dims[1], dims[0], tolerance=tolerance)
        elif geom == p.GEOM_PLANE:
            tris = tessellate.plane_triangles(dims, half_size=plane_half_size)
        elif geom == p.GEOM_MESH:
            mesh = _mesh_part(
                client_id, body, link, k, shape, len(shapes), grow=margin + convex_shell
            )
            if mesh is None:
                warnings.warn(
                    f"body {body} link {link}: mesh without readable vertices is "
                    "not mirrored; pass it as LinkTriangles",
                    stacklevel=3,
                )
            else:
                parts.append(mesh)  # already in the inertial frame
            continue
        else:
            warnings.warn(
                f"body {body} link {link}: collision shape type {geom} is not mirrored",
                stacklevel=3,
            )
            continue
        parts.append(_posed(tris, shape[5], shape[6]))
    return np.concatenate(parts) if parts else None


_REVOLVED = (p.GEOM_CYLINDER, p.GEOM_CAPSULE, p.GEOM_SPHERE)  # their z axis is the symmetry axis
SPIN_TOLERANCE_M = 1e-3  # how far a spinning polygon (a URDF wheel's hull) may stray when folded


def _polygon_sagitta(points: np.ndarray, axis: np.ndarray) -> float:
    """How far a convex hull of ``points`` (link frame) turned about ``axis`` may stray from
    itself: per axial level of vertices, the spread of their distances to the axis plus the
    sagitta of the widest gap between two neighbouring ones."""
    z = points @ axis
    radial = points - np.outer(z, axis)
    r = np.linalg.norm(radial, axis=1)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    worst = 0.0
    for level in np.unique(np.round(z, 6)):
        on = np.abs(z - level) < 1e-6
        rr = r[on]
        if rr.max() < 1e-9:
            continue  # a vertex on the axis
        angles = np.sort(np.arctan2(radial[on] @ v, radial[on] @ u))
        gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * math.pi]))
        sagitta = rr.max() * (1.0 - math.cos(gaps.max() / 2))
        worst = max(worst, float(rr.max() - rr.min() + sagitta))
    return worst


def _spins_in_place(
    client_id: int, body: int, joint: int, axis: np.ndarray, tolerance: float
) -> bool:
    """Whether turning revolute ``joint`` leaves its link's collision geometry where it was,
    within ``tolerance``: every shape is a solid of revolution centred on the joint's axis, or
    a convex hull that is one turned polygon about it (a URDF cylinder's 32-gon: 0.5 mm for a
    Jackal wheel). PyBullet gives the axis, the shapes' frames and the hull's vertices in the
    link's inertial frame; the axis goes through the joint, the link frame's origin."""
    shapes = p.getCollisionShapeData(body, joint, physicsClientId=client_id)
    norm = float(np.linalg.norm(axis))
    if not shapes or norm == 0.0:
        return False
    a = axis / norm
    info = p.getDynamicsInfo(body, joint, physicsClientId=client_id)
    origin = -(_rotation(info[4]).T @ np.asarray(info[3], float))  # the joint, inertial frame
    for k, shape in enumerate(shapes):
        if shape[2] == p.GEOM_MESH:
            idx = k if len(shapes) > 1 else -1
            n, verts = p.getMeshData(
                body, joint, collisionShapeIndex=idx, physicsClientId=client_id
            )
            if n < 4 or _polygon_sagitta(np.asarray(verts, float) - origin, a) > tolerance:
                return False
            continue
        if shape[2] not in _REVOLVED:
            return False
        centre = np.asarray(shape[5], float) - origin
        if np.linalg.norm(centre - (centre @ a) * a) > 1e-6:  # off the axle
            return False
        sym = _rotation(shape[6])[:, 2]
        if shape[2] != p.GEOM_SPHERE and np.linalg.norm(np.cross(sym, a)) > 1e-6:
            return False
    return True


def rigid_links(client_id: int, body: int, *, tolerance: float = SPIN_TOLERANCE_M) -> list[int]:
    """Links whose collision geometry moves with the base as one rigid piece, to be cast as
    part of it: links on fixed joints, and links on revolute joints that spin a solid of
    revolution about its own axis (wheels), each through a parent that is the base or rigid
    itself. The wheel's angle then changes which way its facets face, by at most
    ``tolerance``, and nothing else."""
    rigid, out = {-1}, []
    for joint in range(p.getNumJoints(body, physicsClientId=client_id)):
        info = p.getJointInfo(body, joint, physicsClientId=client_id)
        kind, axis, parent = info[2], np.asarray(info[13], float), info[16]
        if parent not in rigid:
            continue
        if kind == p.JOINT_FIXED or (
            kind == p.JOINT_REVOLUTE and _spins_in_place(client_id, body, joint, axis, tolerance)
        ):
            rigid.add(joint)
            out.append(joint)
    return out


def relative_inertial_pose(client_id: int, body: int, link: int) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, position) of a link's inertial frame in its base's inertial frame, now."""
    rots, pos = inertial_poses(client_id, body, [-1, link])
    return rots[0].T @ rots[1], rots[0].T @ (pos[1] - pos[0])


def heightfield_link_triangles(hf: Heightfield) -> np.ndarray:
    tris = tessellate.heightfield_triangles(hf.data, hf.num_rows, hf.num_cols, hf.mesh_scale)
    return _posed(tris, hf.frame_pos, hf.frame_orn)


def inertial_poses(client_id: int, body: int, links: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the given links' inertial frames: rotations (L, 3, 3), positions (L, 3)."""
    rots = np.empty((len(links), 3, 3))
    pos = np.empty((len(links), 3))
    moving = [lk for lk in links if lk >= 0]
    states = (
        p.getLinkStates(body, moving, computeForwardKinematics=1, physicsClientId=client_id)
        if moving
        else []
    )
    by_link = dict(zip(moving, states, strict=True))
    for i, lk in enumerate(links):
        if lk < 0:
            xyz, quat = p.getBasePositionAndOrientation(body, physicsClientId=client_id)
        else:
            xyz, quat = by_link[lk][0], by_link[lk][1]
        pos[i] = xyz
        rots[i] = _rotation(quat)
    return rots, pos


def world_triangles(client_id: int, body: int, link: int, local: np.ndarray) -> np.ndarray:
    """Pose a link's inertial-frame triangles into the world."""
    rots, pos = inertial_poses(client_id, body, [link])
    return local @ rots[0].T + pos[0]


def has_extent(client_id: int, body: int, link: int) -> bool:
    """Whether the link has a collider with a non-empty bounding box.

    A link without collision shapes (a sensor frame) still gets a small AABB from PyBullet, so
    the shape list is checked first.
    """
    if not p.getCollisionShapeData(body, link, physicsClientId=client_id):
        return False
    lo, hi = p.getAABB(body, link, physicsClientId=client_id)
    return bool(np.all(np.asarray(hi) - np.asarray(lo) > 1e-6))
