"""Finding a robot's URDF file and its named joints and links inside PyBullet."""

from __future__ import annotations

import difflib
from pathlib import Path

import pybullet as p
import pybullet_data

PYBULLET_DATA_PREFIX = "pybullet_data:"


class RobotModelError(ValueError):
    """A robot model that does not fit its URDF (missing file, joint or link)."""


def resolve_urdf(ref: str) -> Path:
    """An absolute URDF path from ``ref``: a path, or ``pybullet_data:<relpath>``."""
    if ref.startswith(PYBULLET_DATA_PREFIX):
        path = Path(pybullet_data.getDataPath()) / ref[len(PYBULLET_DATA_PREFIX) :]
    else:
        path = Path(ref).expanduser()
    if not path.is_file():
        raise RobotModelError(f"urdf: file not found: {path}")
    return path.resolve()


def joint_indices(body: int, client: int) -> dict[str, int]:
    """Joint name -> joint index."""
    return {
        p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
        for j in range(p.getNumJoints(body, physicsClientId=client))
    }


def link_indices(body: int, client: int) -> dict[str, int]:
    """Link name -> link index; the base link is -1."""
    links = {p.getBodyInfo(body, physicsClientId=client)[0].decode(): -1}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        links[p.getJointInfo(body, j, physicsClientId=client)[12].decode()] = j
    return links


def lookup(names: dict[str, int], wanted: str, *, kind: str, urdf: Path) -> int:
    """Index of ``wanted``; a clear error naming it, a close match and all available names."""
    if wanted in names:
        return names[wanted]
    close = difflib.get_close_matches(wanted, list(names), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise RobotModelError(
        f"{urdf.name}: {kind} '{wanted}' not found{hint}; available {kind}s: {', '.join(names)}"
    )
