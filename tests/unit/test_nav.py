"""Navigation cores: costmap conventions, A* optimality, DWA safety and limits, and the goal
state machine driving a kinematic unicycle through small worlds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from robot_agent.nav import (
    INSCRIBED,
    LETHAL,
    NO_INFORMATION,
    AStarPlanner,
    DWAPlanner,
    NavConfig,
    NavGrid,
    Navigator,
    NavState,
    Outcome,
    RobotLimits,
    astar_cells,
    build_costmap,
)
from robot_agent.nav.dwa import rollout
from usar_swarm.config.models import RobotModelConfig

JACKAL_YAML = Path(__file__).resolve().parents[2] / "usar_swarm/assets/robots/jackal/jackal.yaml"
RES = 0.1


@pytest.fixture(scope="module")
def limits() -> RobotLimits:
    model = RobotModelConfig.model_validate(yaml.safe_load(JACKAL_YAML.read_text()))
    return RobotLimits.from_model(model)


# --------------------------------------------------------------------------- costmap


def test_inflation_around_one_obstacle_cell() -> None:
    n, c = 41, 20
    state = np.zeros((n, n), np.int8)
    state[c, c] = 1
    r_robot, r_infl, k = 0.33, 0.9, 4.0
    cost = build_costmap(
        state,
        np.ones_like(state, bool),
        resolution=RES,
        robot_radius=r_robot,
        inflation_radius=r_infl,
        cost_scaling=k,
        unknown_cost=None,
    )
    rr, cc = np.mgrid[0:n, 0:n]
    d = RES * np.hypot(rr - c, cc - c)
    assert cost.dtype == np.uint8
    assert (cost == LETHAL).sum() == 1 and cost[c, c] == LETHAL
    np.testing.assert_array_equal(cost == INSCRIBED, (d > 0) & (d <= r_robot + 1e-9))
    np.testing.assert_array_equal(cost > 0, d <= r_infl + 1e-9)
    band = (d > r_robot + 1e-9) & (d <= r_infl + 1e-9)
    expected = np.floor(252 * np.exp(-k * (d[band] - r_robot)))
    np.testing.assert_allclose(cost[band], expected, atol=1)
    order = np.argsort(d.ravel(), kind="stable")
    assert np.all(np.diff(cost.ravel()[order].astype(int)) <= 1)  # non-increasing (+ rounding)


def test_unknown_cells_blocked_or_allowed_at_a_cost() -> None:
    state = np.zeros((30, 60), np.int8)
    state[:, 28:32] = -1  # an unknown band splits the map in two
    trav = np.ones_like(state, bool)
    trav[:, 28:32] = False  # no evidence there: must not make them lethal
    kwargs = dict(resolution=RES, robot_radius=0.2, inflation_radius=0.5, cost_scaling=4.0)
    blocked = build_costmap(state, trav, unknown_cost=None, **kwargs)
    assert (blocked[:, 28:32] == NO_INFORMATION).all()
    assert astar_cells(blocked, (15, 5), (15, 55)) is None

    allowed = build_costmap(state, trav, unknown_cost=50, **kwargs)
    assert (allowed[:, 28:32] == 50).all()
    found = astar_cells(allowed, (15, 5), (15, 55))
    assert found is not None
    cells = found[0]
    assert ((cells[:, 1] >= 28) & (cells[:, 1] < 32)).any()

    # A known but non-traversable cell (steep) is lethal
    trav2 = np.ones_like(state, bool)
    trav2[10, 10] = False
    steep = build_costmap(state, trav2, unknown_cost=50, **kwargs)
    assert steep[10, 10] == LETHAL


# --------------------------------------------------------------------------- A*

_STEPS = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


def _reference_dijkstra(cost: np.ndarray, start, goal, *, threshold: int, weight: float) -> float:
    """Brute-force shortest path with the same move rules, via scipy's Dijkstra."""
    rows, cols = cost.shape
    src, dst, wts = [], [], []
    for r in range(rows):
        for c in range(cols):
            if cost[r, c] >= threshold:
                continue
            for dr, dc in _STEPS:
                nr, nc = r + dr, c + dc
                if not (0 <= nr < rows and 0 <= nc < cols) or cost[nr, nc] >= threshold:
                    continue
                if dr and dc and (cost[nr, c] >= threshold or cost[r, nc] >= threshold):
                    continue
                src.append(r * cols + c)
                dst.append(nr * cols + nc)
                wts.append(math.hypot(dr, dc) * (1 + weight * cost[nr, nc] / 252))
    graph = coo_matrix((wts, (src, dst)), shape=(rows * cols, rows * cols)).tocsr()
    dist = dijkstra(graph, indices=start[0] * cols + start[1])
    return float(dist[goal[0] * cols + goal[1]])


def _path_cost(cost: np.ndarray, cells: np.ndarray, weight: float) -> float:
    steps = np.diff(cells, axis=0)
    length = np.hypot(steps[:, 0], steps[:, 1])
    return float((length * (1 + weight * cost[cells[1:, 0], cells[1:, 1]] / 252)).sum())


@pytest.mark.parametrize("seed", range(6))
def test_astar_cost_equals_dijkstra(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cost = rng.integers(0, 253, size=(14, 17)).astype(np.uint8)
    cost[rng.random(cost.shape) < 0.25] = LETHAL
    free = np.argwhere(cost < 253)
    weight = float(rng.uniform(0.5, 5.0))
    for _ in range(8):
        s, g = (tuple(free[i]) for i in rng.choice(len(free), 2, replace=False))
        ref = _reference_dijkstra(cost, s, g, threshold=253, weight=weight)
        found = astar_cells(cost, s, g, cost_weight=weight)
        if not np.isfinite(ref):
            assert found is None
            continue
        assert found is not None
        cells, total, _ = found
        assert total == pytest.approx(ref, rel=1e-9)
        # The returned path is a valid 8-connected walk with exactly that cost, no lethal cell
        assert tuple(cells[0]) == s and tuple(cells[-1]) == g
        assert (np.abs(np.diff(cells, axis=0)).max(axis=1) == 1).all()
        assert (cost[cells[:, 0], cells[:, 1]] < 253).all()
        assert _path_cost(cost, cells, weight) == pytest.approx(total, rel=1e-9)
        # Weighted A* stays within its bound
        loose = astar_cells(cost, s, g, cost_weight=weight, heuristic_weight=2.0)
        assert loose is not None and ref - 1e-9 <= loose[1] <= 2.0 * ref + 1e-9


def test_astar_never_crosses_a_wall_and_snaps() -> None:
    cost = np.zeros((40, 40), np.uint8)
    cost[:, 20] = LETHAL  # a full wall: no way across
    assert astar_cells(cost, (5, 5), (5, 35)) is None
    cost[30, 20] = 0  # one gap
    cells, _, _ = astar_cells(cost, (5, 5), (5, 35))
    crossing = cells[cells[:, 1] == 20]
    assert (crossing == [30, 20]).all()

    # Goal inside an obstacle snaps to the nearest free cell within the radius, else None
    planner = AStarPlanner(snap_radius_m=0.3)
    plan = planner.plan(
        cost, origin=(0.0, 0.0), resolution=RES, start_xy=(0.5, 0.5), goal_xy=(2.05, 0.55)
    )
    assert plan is not None and plan.goal_snapped
    assert abs(plan.goal_xy[0] - 2.05) <= 0.11 and cost[tuple(plan.cells[-1])] < 253
    cost[:, 15:26] = LETHAL
    cost[30, 15:26] = 0
    plan = planner.plan(
        cost, origin=(0.0, 0.0), resolution=RES, start_xy=(0.5, 0.5), goal_xy=(2.05, 0.55)
    )
    assert plan is None


# --------------------------------------------------------------------------- DWA


def _exact_clearance(xy: np.ndarray, points: np.ndarray, mates: np.ndarray, mate_r: float):
    d = np.linalg.norm(xy[:, None] - points[None], axis=-1).min(axis=1)
    if len(mates):
        d = np.minimum(d, np.linalg.norm(xy[:, None] - mates[None], axis=-1).min(axis=1) - mate_r)
    return d


def _square_points(cells: np.ndarray, res: float, k: int = 6) -> np.ndarray:
    """Dense samples over lethal cell squares (for an exact-enough distance check)."""
    u = (np.arange(k) + 0.5) / k
    offs = np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2)
    xy = cells[:, ::-1][:, None, :] + offs[None]
    return (xy * res).reshape(-1, 2)


def test_dwa_never_picks_a_colliding_trajectory(limits: RobotLimits) -> None:
    cfg = NavConfig()
    dwa = DWAPlanner(cfg, limits)
    rng = np.random.default_rng(7)
    radius = dwa.radius
    feasible = 0
    for _ in range(40):
        # A random scene: a cloud of scan points, a few lethal cells and two teammates, none of
        # them within the robot radius of the start pose
        pose = np.array([5.0, 5.0, rng.uniform(-np.pi, np.pi)])
        pts = rng.uniform(1.0, 9.0, size=(rng.integers(10, 200), 2))
        pts = pts[np.linalg.norm(pts - pose[:2], axis=1) > radius + 0.01]
        lethal = np.zeros((100, 100), bool)
        lethal[tuple(rng.integers(20, 80, size=(2, 15)))] = True
        for cell in np.argwhere(lethal):
            sq = _square_points(cell[None], RES)
            if np.linalg.norm(sq - pose[:2], axis=1).min() <= radius + 0.01:
                lethal[tuple(cell)] = False
        mates = rng.uniform(3.0, 7.0, size=(2, 2))
        mates = mates[np.linalg.norm(mates - pose[:2], axis=1) > radius + 0.36]
        obstacles = np.vstack([pts, _square_points(np.argwhere(lethal), RES)])
        assert _exact_clearance(pose[None, :2], obstacles, mates, 0.35)[0] > radius
        v0 = rng.uniform(0.0, dwa.v_max)
        w0 = rng.uniform(-2.0, 2.0)
        goal = pose[:2] + rng.uniform(-4, 4, size=2)
        path = np.linspace(pose[:2], goal, 40)
        field = dwa.local_field(
            pose[:2],
            scan_xy=pts,
            teammates_xy=mates,
            lethal=lethal,
            origin=(0.0, 0.0),
            resolution=RES,
        )
        res = dwa.plan(pose=pose, velocity=(v0, w0), path_xy=path, field=field)

        # Limits: inside the dynamic window and the absolute bounds
        dv, dw = limits.max_accel_mps2 * cfg.control_dt_s, limits.max_yaw_accel_rps2 * 0.1
        assert v0 - dv - 1e-9 <= res.v <= v0 + dv + 1e-9
        assert w0 - dw - 1e-9 <= res.w <= w0 + dw + 1e-9
        assert cfg.min_speed_mps - 1e-9 <= res.v <= dwa.v_max + 1e-9
        assert abs(res.w) <= limits.max_yaw_rate_rps + 1e-9
        if not res.feasible:
            continue
        feasible += 1
        # The chosen arc, densely re-simulated, keeps the robot radius from everything
        t = np.linspace(0.0, cfg.sim_time_s, 600)
        arc = rollout(pose, np.array([res.v]), np.array([res.w]), t)[0]
        clear = _exact_clearance(arc[:, :2], obstacles, mates, cfg.teammate_radius_m)
        assert clear.min() >= radius, (res, clear.min())
    assert feasible >= 15  # the check above is not vacuous


def test_dwa_turns_in_place_when_path_is_behind(limits: RobotLimits) -> None:
    cfg = NavConfig()
    dwa = DWAPlanner(cfg, limits)
    pose = np.array([0.0, 0.0, 0.0])
    path = np.linspace([0.0, 0.0], [-4.0, -0.5], 30)  # straight behind the robot
    field = dwa.local_field(
        pose[:2],
        scan_xy=None,
        teammates_xy=None,
        lethal=None,
        origin=(-10.0, -10.0),
        resolution=RES,
    )
    res = dwa.plan(pose=pose, velocity=(0.0, 0.0), path_xy=path, field=field)
    assert res.mode == "rotate"
    assert res.v == 0.0 and res.w != 0.0
    assert abs(res.w) <= cfg.rotate_speed_rps + 1e-9


def test_dwa_turns_on_the_spot_right_beside_a_wall(limits: RobotLimits) -> None:
    # The robot stands inside its padding from a wall ahead and the path lies behind it: a turn
    # on the spot sweeps only the bare circumscribed circle, so it must stay allowed (a fixed
    # swept-arc margin on every arc made this a dead end that recoveries could not leave)
    cfg = NavConfig()
    dwa = DWAPlanner(cfg, limits)
    assert dwa.radius > dwa.turn_radius == limits.radius_m
    pose = np.array([0.0, 0.0, 0.0])

    def wall_at(d: float):
        wall = np.column_stack([np.full(80, d), np.linspace(-1.0, 1.0, 80)])
        return dwa.local_field(
            pose[:2],
            scan_xy=wall,
            teammates_xy=None,
            lethal=None,
            origin=(-10, -10),
            resolution=RES,
        )

    field = wall_at(0.5 * (dwa.radius + dwa.turn_radius) + math.sqrt(2) * cfg.local_resolution_m)
    assert dwa.turn_radius < field.clearance(pose[None, :2])[0] < dwa.radius
    path = np.linspace([0.0, 0.0], [-4.0, 0.3], 30)
    res = dwa.plan(pose=pose, velocity=(0.0, 0.0), path_xy=path, field=field)
    assert res.mode == "rotate" and res.v == 0.0 and res.w != 0.0
    assert dwa.is_safe(field, pose, 0.0, cfg.rotate_speed_rps)
    assert not dwa.is_safe(field, pose, 0.3, 0.0)  # ... while driving on into the wall is not
    # Pushed closer than the circumscribed radius, a corner would hit: no turning any more
    field = wall_at(dwa.turn_radius)
    assert not dwa.is_safe(field, pose, 0.0, cfg.rotate_speed_rps)
    assert dwa.plan(pose=pose, velocity=(0.0, 0.0), path_xy=path, field=field).mode != "rotate"


def test_dwa_turns_away_beside_an_obstacle_when_no_arc_makes_headway(limits: RobotLimits) -> None:
    # Taken from the eval: the robot stands just outside its radius from an obstacle ahead-left
    # (lethal map cells) and faces the lookahead, while its path first drops away to the right.
    # Every arc towards the lookahead grazes the obstacle first, so plain DWA stood still for
    # good; turning towards the path's next stretch frees it
    cells = [(6, 6), (6, 7), (7, 5), (7, 6), (7, 7), (7, 8), (8, 4), (8, 5), (8, 6), (9, 3), (9, 4)]
    lethal = np.zeros((40, 60), bool)
    lethal[tuple(np.array(cells).T)] = True  # (row, col); centres at ((col, row) + 0.5) * RES
    path = np.array(
        [[0.35, 0.25], [0.35, 0.15], [0.45, 0.05]] + [[0.55 + 0.1 * k, 0.05] for k in range(20)]
    )
    origin = (0.0, 0.0)

    def drive(cfg: NavConfig) -> tuple[np.ndarray, float]:
        dwa = DWAPlanner(cfg, limits)
        pose, vel = np.array([0.34, 0.28, -0.38]), (0.0, 0.0)
        first = None
        for _ in range(100):
            field = dwa.local_field(
                pose[:2],
                scan_xy=None,
                teammates_xy=None,
                lethal=lethal,
                origin=origin,
                resolution=RES,
            )
            clear = float(field.clearance(pose[None, :2])[0])
            first = clear if first is None else first
            assert clear >= min(dwa.turn_radius, first) - 1e-9
            res = dwa.plan(pose=pose, velocity=vel, path_xy=path, field=field)
            step = rollout(pose, np.array([res.v]), np.array([res.w]), np.array([cfg.control_dt_s]))
            pose, vel = step[0, 0], (res.v, res.w)
        return pose, first

    pose, first = drive(NavConfig())
    assert DWAPlanner(NavConfig(), limits).radius < first < 0.45  # the situation described
    assert pose[0] > 1.5 and abs(pose[1] - 0.05) < 0.3
    stuck, _ = drive(NavConfig(creep_speed_mps=0.0))  # without the turn it never gets going
    assert stuck[0] < 0.5


# --------------------------------------------------------------------------- navigator


def _occupied_centres(state: np.ndarray) -> np.ndarray:
    return (np.argwhere(state == 1)[:, ::-1] + 0.5) * RES


def _simulate(
    nav: Navigator, state: np.ndarray, pose, *, t_max: float, moves: bool = True, teammates=None
):
    """Unicycle that tracks the command exactly; the 'lidar' returns occupied cell centres
    within 6 m. Returns (final status, trajectory, min clearance to occupied squares, modes)."""
    grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES, version=0)
    cells = np.argwhere(state == 1)
    walls = _square_points(cells, RES, k=4)
    centres = _occupied_centres(state)
    pose = np.asarray(pose, float)
    vel = (0.0, 0.0)
    track, modes, results = [pose.copy()], [], []
    min_clear = np.inf
    dt = nav.cfg.control_dt_s
    for i in range(int(t_max / dt)):
        scan = centres[np.linalg.norm(centres - pose[:2], axis=1) < 6.0]
        v, w, status = nav.step(i * dt, pose, vel, grid, scan, teammates)
        modes.append(status.mode)
        results.extend(status.results)
        if results:
            return status, results, np.array(track), min_clear, modes
        if moves:
            pose = rollout(pose, np.array([v]), np.array([w]), np.array([dt]))[0, 0]
            vel = (v, w)
        track.append(pose.copy())
        min_clear = min(min_clear, float(np.linalg.norm(walls - pose[:2], axis=1).min()))
    return status, results, np.array(track), min_clear, modes


def _maze() -> np.ndarray:
    state = np.zeros((80, 120), np.int8)  # 12 x 8 m
    state[:2, :] = state[-2:, :] = state[:, :2] = state[:, -2:] = 1
    state[:62, 40:42] = 1  # wall from the bottom, gap at the top
    state[18:, 80:82] = 1  # wall from the top, gap at the bottom
    return state


def test_navigator_drives_through_a_maze(limits: RobotLimits) -> None:
    nav = Navigator(NavConfig(), limits)
    nav.set_goal(11.0, 1.0, yaw=math.pi / 2, hold_s=1.0)
    status, results, track, min_clear, modes = _simulate(nav, _maze(), (1.0, 1.0, 0.0), t_max=120.0)
    assert [r.outcome for r in results] == [Outcome.REACHED], (status, results)
    assert status.state == NavState.DONE
    end = track[-1]
    assert np.hypot(end[0] - 11.0, end[1] - 1.0) <= nav.cfg.goal_tolerance_m
    assert abs(math.remainder(end[2] - math.pi / 2, 2 * math.pi)) <= nav.cfg.yaw_tolerance_rad
    assert "hold" in modes
    # It went around both walls (over the top gap, then under the bottom one) without hitting
    assert track[:, 1].max() > 6.2 and results[0].distance_m > 10.0 * 1.5
    assert results[0].distance_m == pytest.approx(
        np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1).sum(), rel=0.02
    )
    assert min_clear >= limits.radius_m - 0.05


def test_goal_in_a_closed_box_is_unreachable(limits: RobotLimits) -> None:
    state = np.zeros((80, 80), np.int8)
    state[50:70, 50:52] = state[50:70, 68:70] = 1
    state[50:52, 50:70] = state[68:70, 50:70] = 1
    cfg = NavConfig(max_recoveries=2, rotate_recovery_rad=3.2)
    nav = Navigator(cfg, limits)
    nav.set_goal(6.0, 6.0)
    status, results, _, _, modes = _simulate(nav, state, (1.5, 1.5, 0.0), t_max=60.0)
    assert [r.outcome for r in results] == [Outcome.UNREACHABLE]
    assert results[0].recoveries == 2
    assert results[0].time_s < 30.0
    assert status.state == NavState.DONE


def test_stuck_robot_runs_recoveries_then_gives_up(limits: RobotLimits) -> None:
    cfg = NavConfig(
        stuck_time_s=2.0,
        recovery_timeout_s=2.0,
        max_recoveries=3,
        recovery_sequence=["rotate", "back_off", "clear_and_replan"],
    )
    nav = Navigator(cfg, limits)
    state = np.zeros((60, 60), np.int8)
    state[0, :] = 1
    nav.set_goal(5.0, 3.0)
    _, results, _, _, modes = _simulate(nav, state, (1.0, 3.0, 0.0), t_max=60.0, moves=False)
    assert [r.outcome for r in results] == [Outcome.UNREACHABLE]
    assert results[0].recoveries == 3
    seen = [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]
    assert [m for m in seen if m in cfg.recovery_sequence] == cfg.recovery_sequence


def test_preempt_and_cancel(limits: RobotLimits) -> None:
    nav = Navigator(NavConfig(), limits)
    state = np.zeros((60, 60), np.int8)
    grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES)
    first = nav.set_goal(5.0, 5.0)
    for i in range(5):
        _, _, status = nav.step(i * 0.1, (1.0, 1.0, 0.0), (0.0, 0.0), grid)
    assert status.state == NavState.DRIVING and status.goal_id == first
    second = nav.set_goal(2.0, 5.0, now=0.6)
    _, _, status = nav.step(0.6, (1.0, 1.0, 0.0), (0.0, 0.0), grid)
    assert status.outcome == Outcome.PREEMPTED and status.result.goal_id == first
    assert status.result.time_s == pytest.approx(0.6)
    assert status.goal_id == second and status.state != NavState.DONE
    cancelled = nav.cancel(now=1.0)
    assert cancelled.outcome == Outcome.ABORTED and cancelled.goal_id == second
    v, w, status = nav.step(1.0, (1.0, 1.0, 0.0), (0.5, 0.0), grid)
    assert status.outcome == Outcome.ABORTED and status.state == NavState.DONE
    assert 0.0 <= v < 0.5 and w == 0.0  # braking within the acceleration limit
    _, _, status = nav.step(1.1, (1.0, 1.0, 0.0), (0.0, 0.0), grid)
    assert status.results == () and nav.cancel() is None
