"""Which bodies a robot touches, for collision counting."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import pybullet as p

if TYPE_CHECKING:
    from world_server.robot.robot import Robot


def contacts(robot: Robot, exclude_body_ids: Iterable[int] = ()) -> list[int]:
    """Sorted ids of the bodies in contact with ``robot`` now, except itself and the excluded.

    Reads the contact points of the last physics step; pass the ground (and terrain) ids in
    ``exclude_body_ids`` so that driving on the floor is not a collision.
    """
    excluded = set(exclude_body_ids) | {robot.body_id}
    points = p.getContactPoints(bodyA=robot.body_id, physicsClientId=robot.client_id)
    return sorted({pt[2] for pt in points} - excluded)
