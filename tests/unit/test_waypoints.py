"""Waypoint files in the seed's format."""

from __future__ import annotations

import math

import pytest

from usar_swarm.base.waypoints import Waypoint, WaypointError, format_waypoints, parse_waypoints

SEED_EXAMPLE = """jackal1
12 13 0 0 0 3.14 1
10 12 0 0 0 3.14 1
jackal2
-11 -14 0 0 0 0 1
-9 -12 0 0 0 0 1.5
"""


def test_parses_the_seed_example() -> None:
    routes = parse_waypoints(SEED_EXAMPLE)
    assert list(routes) == ["jackal1", "jackal2"]
    assert routes["jackal1"][0] == Waypoint(12.0, 13.0, 3.14, 1.0, 0.0)
    assert routes["jackal2"][1].hold_s == 1.5


def test_round_trip_and_nan_heading() -> None:
    routes = {"r1": [Waypoint(1.5, -2.0, float("nan"), 0.0), Waypoint(0.0, 0.0, 1.0, 2.0)]}
    again = parse_waypoints(format_waypoints(routes))
    assert math.isnan(again["r1"][0].yaw) and again["r1"][1] == routes["r1"][1]


def test_bad_line_names_source_and_line() -> None:
    with pytest.raises(WaypointError, match=r"route\.txt:3: expected a robot name or"):
        parse_waypoints("r1\n1 2 0 0 0 0 1\n1 2 3\n", source="route.txt")
    with pytest.raises(WaypointError, match=r"x:1: a waypoint before any robot name"):
        parse_waypoints("1 2 0 0 0 0 1\n", source="x")
