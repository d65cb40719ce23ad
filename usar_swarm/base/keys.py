"""Zenoh key expressions: every key of one world lives under ``usar/<world>/``."""

from __future__ import annotations

PREFIX = "usar"


def world(w: str) -> str:
    return f"{PREFIX}/{w}"


def clock(w: str) -> str:
    return f"{PREFIX}/{w}/clock"


def config(w: str) -> str:
    """Queryable: the world's effective config as YAML (agents fetch it at start)."""
    return f"{PREFIX}/{w}/config"


def robot(w: str, name: str, topic: str) -> str:
    """``topic`` is one of scan, odom, imu, camera/stereo, camera/depth, thermal, cmd_vel,
    status, obs, goal, victims, frames."""
    return f"{PREFIX}/{w}/robot/{name}/{topic}"


def robot_any(w: str, topic: str) -> str:
    return f"{PREFIX}/{w}/robot/*/{topic}"


def robot_name_of(key: str) -> str:
    """The robot name in ``usar/<w>/robot/<name>/...``."""
    parts = key.split("/")
    return parts[3] if len(parts) > 3 and parts[2] == "robot" else ""


def alive(w: str, name: str) -> str:
    """Liveliness token each agent holds while it runs."""
    return f"{PREFIX}/{w}/alive/{name}"


def world_alive(w: str) -> str:
    """Liveliness token the world server holds while it runs (agents notice it going)."""
    return f"{PREFIX}/{w}/world/alive"


def alive_any(w: str) -> str:
    return f"{PREFIX}/{w}/alive/*"


def ctl(w: str, command: str) -> str:
    return f"{PREFIX}/{w}/ctl/{command}"


def truth(w: str, what: str) -> str:
    return f"{PREFIX}/{w}/truth/{what}"


def metrics(w: str) -> str:
    return f"{PREFIX}/{w}/metrics"


def comm_links(w: str) -> str:
    return f"{PREFIX}/{w}/comm/links"


def radio(w: str, src: str, what: str) -> str:
    return f"{PREFIX}/{w}/radio/{src}/{what}"


def policy_obs(w: str, name: str) -> str:
    """Decision requests of robot ``name`` (behaviour ``policy``): ``policy_obs`` messages."""
    return robot(w, name, "obs")


def policy_goal(w: str, name: str) -> str:
    """Where a policy answers robot ``name``'s decision requests: ``policy_goal`` messages."""
    return robot(w, name, "goal")
