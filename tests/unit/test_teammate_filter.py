"""Teammates left out of the map: a robot that sees a teammate maps its body as an obstacle,
unless the radio says a teammate stands there (``agent.mapping.teammate_filter_m``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from robot_agent.mapping import OCCUPIED
from robot_agent.mapping.teammates import TeammateDiscs
from robot_agent.perception import Perception
from tests.unit.test_camera_source import camera_config, drive, perceive
from usar_swarm.base.config import Config
from world_server.sim import Sim

R2_XY = (2.0, 0.0)  # 2 m in front of r1, inside the camera's 5 m map range


def test_discs_grow_with_the_beacons_age_and_drop_old_beacons() -> None:
    beacons = [(9.0, 1.0, 2.0), (10.5, -3.0, 0.0), (6.0, 5.0, 5.0), (9.5, np.nan, 1.0)]
    discs = TeammateDiscs.from_beacons(beacons, 10.0, radius_m=0.5, speed_mps=0.4, max_age_s=2.0)
    # The beacon from 4 s ago is too old, the non-finite one is skipped, a future one is age 0
    assert discs.xy.tolist() == [[1.0, 2.0], [-3.0, 0.0]]
    assert discs.radius == pytest.approx([0.9, 0.5])
    pts = np.array([[1.85, 2.0, 0.1], [1.95, 2.0, 0.1], [-3.45, 0.0, 2.0], [-2.45, 0.0, 0.1]])
    assert discs.contains(pts).tolist() == [True, False, True, False]
    assert len(TeammateDiscs.from_beacons([], 0.0, radius_m=1, speed_mps=1, max_age_s=1)) == 0


def two_robot_config(filter_m: float, sources: list[str]) -> Config:
    """r1 at the origin looking along x, r2 standing 2 m ahead of it, no obstacles."""
    return camera_config(
        sources,
        **{
            "world.obstacles.density": 0.0,
            "robots.count": 2,
            "robots.start": "explicit",
            "robots.poses": [[0.0, 0.0, 0.0], [R2_XY[0], R2_XY[1], 1.57]],
            "agent.mapping.teammate_filter_m": filter_m,
        },
    )


@pytest.fixture(scope="module")
def standing() -> tuple[Sim, list[tuple[str, Any]]]:
    """Two seconds of r1 standing still, looking at r2; r1's messages as they cross Zenoh."""
    cfg = two_robot_config(0.0, ["camera"])
    sim, messages = drive(cfg, 2.0, w=0.0)
    sim.close()
    return sim, messages


def r1_map(filter_m: float, sources: list[str], standing: tuple[Sim, Any]) -> Perception:
    """r1's perception on the messages, with r2's beacon (its true position, 0.5 s old)
    turned into discs as the agent does when the filter is on."""
    cfg = two_robot_config(filter_m, sources)

    def discs(now: float) -> TeammateDiscs | None:
        if filter_m <= 0:
            return None
        beacon = [(now - 0.5, *R2_XY)]
        return TeammateDiscs.from_beacons(
            beacon, now, radius_m=filter_m, speed_mps=0.5, max_age_s=2.0
        )

    return perceive(cfg, *standing, teammates=discs)


def occupied_near_r2(per: Perception) -> int:
    assert per.grid is not None
    state = per.grid.state()
    rows, cols = state.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    xy = per.grid.cell_to_world(np.stack((rr, cc), axis=-1))
    near = np.hypot(xy[..., 0] - R2_XY[0], xy[..., 1] - R2_XY[1]) < 0.6
    return int((state[near] == OCCUPIED).sum())


@pytest.mark.parametrize("sources", [["camera"], ["lidar"]])
def test_a_teammate_in_view_is_mapped_unless_the_radio_places_it(standing, sources) -> None:
    mapped = r1_map(0.0, sources, standing)
    filtered = r1_map(0.6, sources, standing)
    print(
        f"\n{sources}: occupied cells on r2 {occupied_near_r2(mapped)} unfiltered, "
        f"{occupied_near_r2(filtered)} filtered; {filtered.times.teammate_points} points left out"
    )
    assert occupied_near_r2(mapped) >= 4  # r2's body, seen from 2 m
    assert occupied_near_r2(filtered) == 0
    assert mapped.times.teammate_points == 0 and filtered.times.teammate_points > 50
    # Only r2's disc changed: elsewhere both maps hold the same walls
    assert mapped.grid is not None and filtered.grid is not None
    walls_a = mapped.grid.state() == OCCUPIED
    walls_b = filtered.grid.state() == OCCUPIED
    assert walls_a.sum() > 50
    assert (walls_a & ~walls_b).sum() == occupied_near_r2(mapped)
    # The local planner still sees r2 in the lidar's points
    assert filtered.mapped is not None and mapped.mapped is not None
    assert (filtered.mapped.classes == mapped.mapped.classes).all()
