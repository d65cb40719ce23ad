"""``usar-swarm eval slam``: one robot drives a fixed route of 100+ m; ATE and map accuracy.

The route is laid out on the ground truth by the experimenter (two rings through the
clutter); the robot drives it with its own SLAM pose and map through the navigation stack,
with sensor noise on. The world scores the agent's pose estimates and last map.
"""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from usar_swarm.apps.evals.route import ring_route, route_length
from usar_swarm.apps.evals.runner import run_watched
from usar_swarm.apps.launcher import new_run_dir
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.messages import Status
from usar_swarm.base.waypoints import Waypoint, format_waypoints


def prepare(config: Config, run_dir: Path, *, min_length_m: float = 100.0) -> float:
    """Fix the world (saved beside the run) and write the route; returns its length."""
    from world_server.world import start_poses, truth_grid, world_from_config

    model = robot_model(config)
    spec = world_from_config(config.world, seed=config.run.seed, robot_radius_m=model.radius_m)
    world_file = run_dir / "eval_world.json"
    spec.save(world_file)
    config.world.file = world_file
    config.robots.count = 1
    name = config.robots.robot_names()[0]
    x, y, _ = start_poses(config.robots, spec, robot_radius_m=model.radius_m)[0]
    truth = truth_grid(spec, resolution=0.1, robot=model)
    blocked = truth.occupied | ~truth.traversable
    insets = [3.0, 6.5, 10.0]
    route = ring_route(
        blocked,
        origin=truth.origin,
        resolution=truth.resolution,
        size_m=spec.size,
        insets_m=insets[:2],
        start_xy=(x, y),
    )
    if route_length(route, (x, y)) < min_length_m:
        route = ring_route(
            blocked,
            origin=truth.origin,
            resolution=truth.resolution,
            size_m=spec.size,
            insets_m=insets,
            start_xy=(x, y),
        )
    length = route_length(route, (x, y))
    wps = [Waypoint(px, py, float("nan"), 0.0) for px, py in route]
    (run_dir / "route.txt").write_text(format_waypoints({name: wps}))
    config.agent.behaviour = "waypoints"
    config.agent.waypoints = {name: [(w.x, w.y, w.yaw, w.hold_s) for w in wps]}
    return length


def _route_done(statuses: dict[str, Status]) -> bool:
    for st in statuses.values():
        route = st.detail.get("route") if isinstance(st.detail, dict) else None
        if not route or route["visited"] < route["waypoints"]:
            return False
    return True


def _describe(statuses: dict[str, Status]) -> str:
    parts = []
    for name, st in sorted(statuses.items()):
        route = st.detail.get("route", {}) if isinstance(st.detail, dict) else {}
        parts.append(f"{name} wp {route.get('visited', 0)}/{route.get('waypoints', '?')}")
    return " ".join(parts)


def run_slam_eval(config: Config, *, console: Console) -> dict:
    run_dir = new_run_dir(config)
    length = prepare(config, run_dir)
    console.print(f"route: {length:.1f} m of waypoints ({run_dir / 'route.txt'})")
    summary, codes = run_watched(
        config, run_dir=run_dir, console=console, finished=_route_done, describe=_describe
    )
    if not summary:
        raise RuntimeError(f"the world wrote no summary; see {run_dir / 'logs'}")
    robot = next(iter(summary["robots"].values()))
    slam, mp, agent = robot.get("slam", {}), robot.get("map", {}), robot.get("agent", {})
    times = agent.get("slam", {})
    route = agent.get("route", {})
    return {
        "run_dir": str(run_dir),
        "exit_codes": codes,
        "sim_time_s": summary["sim_time_s"],
        "rtf": summary["rtf"],
        "route_waypoints": route.get("waypoints"),
        "route_visited": route.get("visited"),
        "route_outcomes": {
            o: route.get("outcomes", []).count(o) for o in set(route.get("outcomes", []))
        },
        "distance_m": slam.get("distance_m"),
        "ate_rmse_m": slam.get("ate_rmse_m"),
        "ate_pct": slam.get("ate_pct"),
        "rpe_1s_m": slam.get("rpe_1s_m"),
        "wheel_fallbacks": slam.get("wheel_fallbacks"),
        "map_accuracy": mp.get("accuracy"),
        "map_accuracy_strict": mp.get("accuracy_strict"),
        "occupied_precision": mp.get("occupied_precision"),
        "occupied_recall": mp.get("occupied_recall"),
        "steep_cells_seen": mp.get("steep_cells_truth_seen"),
        "steep_cells_marked": mp.get("steep_cells_marked"),
        "icp_ms_per_scan": times.get("icp_ms_per_scan"),
        "mapping_ms_per_scan": times.get("mapping_ms_per_scan"),
        "icp_cpu_ms_per_scan": times.get("icp_cpu_ms_per_scan"),
        "mapping_cpu_ms_per_scan": times.get("mapping_cpu_ms_per_scan"),
        "collisions": robot.get("collisions"),
    }
