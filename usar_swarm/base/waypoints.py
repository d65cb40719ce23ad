"""Waypoint files in the seed thesis' format (§4.3.3, its Figure 18).

A robot's name on a line of its own, then one waypoint per line::

    jackal1
    12 13 0 0 0 3.14 1
    10 12 0 0 0 3.14 1

with ``x y z roll pitch yaw hold_s`` (metres, radians, seconds to hold at the waypoint; a yaw
of ``nan`` means "arrive with any heading", an extension of ours). Lines
that are neither (free text, as in the thesis' own header) are errors naming the line, except
comment lines starting with ``#``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Waypoint:
    x: float
    y: float
    yaw: float
    hold_s: float
    z: float = 0.0


class WaypointError(ValueError):
    pass


def parse_waypoints(text: str, *, source: str = "<waypoints>") -> dict[str, list[Waypoint]]:
    routes: dict[str, list[Waypoint]] = {}
    current: str | None = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) == 1 and not _is_number(fields[0]):
            current = fields[0]
            routes.setdefault(current, [])
            continue
        if len(fields) != 7 or not all(_is_number(f) for f in fields):
            raise WaypointError(
                f"{source}:{lineno}: expected a robot name or 'x y z roll pitch yaw hold_s', "
                f"got {line!r}"
            )
        if current is None:
            raise WaypointError(f"{source}:{lineno}: a waypoint before any robot name")
        x, y, z, _, _, yaw, hold = (float(f) for f in fields)
        if hold < 0:
            raise WaypointError(f"{source}:{lineno}: hold time {hold} is negative")
        routes[current].append(Waypoint(x, y, yaw, hold, z))
    return routes


def load_waypoints(path: Path) -> dict[str, list[Waypoint]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise WaypointError(f"{path}: cannot read: {exc.strerror}") from exc
    return parse_waypoints(text, source=str(path))


def format_waypoints(routes: dict[str, list[Waypoint]]) -> str:
    lines = []
    for robot, wps in routes.items():
        lines.append(robot)
        lines += [f"{w.x:.3f} {w.y:.3f} {w.z:.3f} 0 0 {w.yaw:.4f} {w.hold_s:g}" for w in wps]
    return "\n".join(lines) + "\n"


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
