"""Navigation cores: costmap conventions, A* optimality, DWA safety and limits, and the goal
state machine driving a kinematic unicycle through small worlds."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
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
    drop_lone_flags,
)
from robot_agent.nav.dwa import rollout
from robot_agent.nav.obstacle_memory import ObstacleMemory
from usar_swarm.base.config.models import RobotModelConfig

JACKAL_YAML = Path(__file__).resolve().parents[2] / "usar_swarm/assets/robots/jackal/jackal.yaml"
RES = 0.1


@pytest.fixture(scope="module")
def limits() -> RobotLimits:
    model = RobotModelConfig.model_validate(yaml.safe_load(JACKAL_YAML.read_text()))
    return RobotLimits.from_model(model)


# --------------------------------------------------------------------------- costmap


def _pin_distance_transform(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make OpenCV's distance transform write 64-byte aligned arrays: it rounds by one ulp
    differently with the alignment of its output, which would make bitwise comparisons of two
    transforms of the same mask depend on where the allocator put them."""
    transform = cv2.distanceTransform

    def aligned(src: np.ndarray, kind: int, mask: int) -> np.ndarray:
        buf = np.empty(src.size + 16, np.float32)
        start = (-buf.ctypes.data % 64) // 4
        dst = buf[start : start + src.size].reshape(src.shape)
        return transform(src, kind, mask, dst=dst)

    monkeypatch.setattr(cv2, "distanceTransform", aligned)


def test_costmap_and_clearance_come_from_one_distance_transform(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The costmap with its clearance filled in from the same transform is the costmap without
    it, and the clearance is to the bit ``obstacle_distance`` of the lethal mask; an empty
    map's clearance is infinite."""
    from robot_agent.nav.costmap import lethal_mask, obstacle_distance

    _pin_distance_transform(monkeypatch)
    rng = np.random.default_rng(4)
    for case in range(6):
        state = np.full((120, 90), -1, np.int8)
        state[10:110, 5:85] = 0
        for _ in range(25 * (case > 0)):
            r, c = rng.integers(0, 110), rng.integers(0, 80)
            state[r : r + rng.integers(1, 8), c : c + rng.integers(1, 8)] = 1
        trav = rng.random(state.shape) > 0.01  # a few flagged cells
        kwargs = dict(
            resolution=RES, robot_radius=0.33 + 0.01 * case, inflation_radius=0.9,
            cost_scaling=4.0, unknown_cost=None if case % 2 else 60,
        )  # fmt: skip
        clear = np.full(state.shape, -1.0, np.float32)
        cost = build_costmap(state, trav, **kwargs, clearance=clear)
        assert np.array_equal(cost, build_costmap(state, trav, **kwargs)), case
        want = obstacle_distance(lethal_mask(state, trav), resolution=RES)
        assert np.array_equal(clear, want), case
    empty = np.zeros((5, 5), np.float32)
    build_costmap(np.zeros((5, 5), np.int8), np.ones((5, 5), bool), **kwargs, clearance=empty)
    assert np.isinf(empty).all()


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


def _doorway_room() -> np.ndarray:
    """A 6 x 4 m free grid split by a wall at x = 3 m with a 1.2 m doorway at y = 1.4..2.6."""
    state = np.zeros((40, 60), np.int8)
    state[:, 30:32] = 1
    state[14:26, 30:32] = 0
    return state


def test_a_lone_flagged_cell_in_front_of_a_doorway_no_longer_shuts_it() -> None:
    state = _doorway_room()
    trav = np.ones_like(state, bool)
    trav[20, 26] = False  # one bad step cell 0.4 m before the doorway
    kwargs = dict(resolution=RES, robot_radius=0.49, inflation_radius=0.9, cost_scaling=4.0)
    shut = build_costmap(state, trav, unknown_cost=60, **kwargs)
    assert astar_cells(shut, (20, 10), (20, 50)) is None  # the flag's disc closes the door

    cleaned = drop_lone_flags(state, trav)
    assert cleaned[20, 26] and cleaned.sum() == trav.size
    assert astar_cells(build_costmap(state, cleaned, unknown_cost=60, **kwargs), (20, 10), (20, 50))


def test_flags_with_a_flagged_or_occupied_neighbour_are_kept() -> None:
    state = _doorway_room()
    trav = state != 1  # as the mapper gives it: occupied is not traversable
    trav[5, 10:14] = False  # a step edge: a line of cells
    trav[30, 29] = False  # a flag beside the wall
    trav[10, 40] = False  # lone
    state[35, 45] = -1  # an unknown cell stays as the mapper left it
    trav[35, 45] = False
    cleaned = drop_lone_flags(state, trav)
    assert not cleaned[5, 10:14].any() and not cleaned[30, 29] and not cleaned[35, 45]
    assert cleaned[10, 40]
    assert not cleaned[state == 1].any()  # occupied cells are never made traversable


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
    # swept-arc margin on every arc would make this a dead end that recoveries cannot leave)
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
    nav: Navigator,
    state: np.ndarray,
    pose,
    *,
    t_max: float,
    moves: bool = True,
    teammates=None,
    traversable: np.ndarray | None = None,
):
    """Unicycle that tracks the command exactly; the 'lidar' returns occupied cell centres
    within 6 m. Returns (final status, trajectory, min clearance to occupied squares, modes)."""
    trav = np.ones_like(state, bool) if traversable is None else traversable
    grid = NavGrid(state, trav, (0.0, 0.0), RES, version=0)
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


def _two_doors() -> tuple[np.ndarray, np.ndarray]:
    """A 6 x 6 m room split at x = 3 m, doorways at y = 0.8..2.0 (clean) and 4.0..5.2 m, and
    a chain of wrong step flags across the upper doorway's mouth."""
    state = np.zeros((60, 60), np.int8)
    state[:1, :] = state[-1:, :] = state[:, :1] = state[:, -1:] = 1
    state[:, 30:32] = 1
    state[8:20, 30:32] = 0
    state[40:52, 30:32] = 0
    trav = state != 1
    trav[43:49, 29] = False
    trav[45, 28] = False
    return state, trav


def test_flagged_ground_is_avoided_while_another_way_exists(limits: RobotLimits) -> None:
    state, trav = _two_doors()
    nav = Navigator(NavConfig(), limits)
    nav.set_goal(5.0, 4.6)
    _, results, track, _, _ = _simulate(nav, state, (1.0, 4.6, 0.0), t_max=60.0, traversable=trav)
    assert [r.outcome for r in results] == [Outcome.REACHED], results
    crossing = track[np.abs(track[:, 0] - 3.1) < 0.2]
    assert len(crossing) and crossing[:, 1].max() < 2.2  # through the clean lower doorway


def test_flags_that_shut_the_only_doorway_are_driven_over(limits: RobotLimits) -> None:
    state, trav = _two_doors()
    state[8:20, 30:32] = 1  # the clean doorway is walled up
    kwargs = dict(resolution=RES, robot_radius=0.49, inflation_radius=0.9, cost_scaling=4.0)
    assert (
        astar_cells(build_costmap(state, trav, unknown_cost=60, **kwargs), (46, 10), (46, 50))
        is None
    )
    nav = Navigator(NavConfig(), limits)
    nav.set_goal(5.0, 4.6)
    _, results, track, min_clear, _ = _simulate(
        nav, state, (1.0, 4.6, 0.0), t_max=60.0, traversable=trav
    )
    assert [r.outcome for r in results] == [Outcome.REACHED], results
    assert min_clear >= limits.radius_m - 0.05  # walls are still walls
    # Occupied cells stay lethal when flags are ignored: a walled-up room stays unreachable
    state[40:52, 30:32] = 1
    nav = Navigator(NavConfig(max_recoveries=0), limits)
    nav.set_goal(5.0, 4.6)
    _, results, _, _, _ = _simulate(nav, state, (1.0, 4.6, 0.0), t_max=20.0, traversable=trav)
    assert [r.outcome for r in results] == [Outcome.UNREACHABLE], results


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


# --------------------------------------------------------------------------- teammates, time limit


def test_a_parked_teammate_on_the_path_is_driven_around(limits: RobotLimits) -> None:
    # An open room; the teammate stands on the straight line and the 'lidar' does not see it,
    # so only the radio position keeps the robot off it
    state = np.zeros((60, 100), np.int8)
    state[0, :] = state[-1, :] = state[:, 0] = state[:, -1] = 1
    mate = np.array([[5.0, 3.0]])
    cfg = NavConfig()
    need = limits.radius_m + cfg.footprint_padding_m + cfg.teammate_radius_m

    def run(teammates):
        nav = Navigator(cfg, limits)
        nav.set_goal(8.5, 3.0)
        _, results, track, _, _ = _simulate(
            nav, state, (1.5, 3.0, 0.0), t_max=60.0, teammates=teammates
        )
        return results, np.linalg.norm(track[:, :2] - mate, axis=1).min()

    results, closest = run(mate)
    assert [r.outcome for r in results] == [Outcome.REACHED]
    assert closest >= need - 1e-6
    _, closest_blind = run(None)
    assert closest_blind < need  # without the teammate it would have driven through


def test_navdriver_passes_only_fresh_teammates(limits: RobotLimits) -> None:
    from robot_agent.behaviours.navigate import NavDriver
    from robot_agent.behaviours.team import Teammate

    class Team:
        def teammates(self):
            return {
                "r2": Teammate(9.0, (1.0, 2.0, 0.0), None, None),
                "r3": Teammate(5.0, (3.0, 4.0, 0.0), None, None),  # 5 s old at t = 10
                "r4": Teammate(8.5, (5.0, 6.0, 1.0), (0.0, 0.0), None),
            }

    model = RobotModelConfig.model_validate(yaml.safe_load(JACKAL_YAML.read_text()))
    cfg = NavConfig(teammate_timeout_s=2.0)
    driver = NavDriver(cfg, model, team=Team())
    assert driver.teammates_xy(10.0).tolist() == [[1.0, 2.0], [5.0, 6.0]]
    assert driver.teammates_xy(20.0).shape == (0, 2)
    assert NavDriver(cfg, model).teammates_xy(10.0).shape == (0, 2)


def test_goal_past_its_time_limit_is_aborted(limits: RobotLimits) -> None:
    state = np.zeros((60, 60), np.int8)
    state[-1, :] = 1
    cfg = NavConfig(goal_timeout_s=3.0, goal_timeout_per_m=0.5)
    nav = Navigator(cfg, limits)
    nav.set_goal(5.0, 1.0)
    # The robot does not move: the limit is 3 + 0.5 * 4 m = 5 s after the goal started
    _, results, _, _, _ = _simulate(nav, state, (1.0, 1.0, 0.0), t_max=30.0, moves=False)
    assert [(r.outcome, r.message) for r in results] == [(Outcome.ABORTED, "timeout")]
    assert results[0].time_s == pytest.approx(5.0, abs=0.11)
    assert results[0].start_xy == (1.0, 1.0) and results[0].straight_m == pytest.approx(4.0)
    assert results[0].t_start == 0.0


def _flicker_run(cfg: NavConfig, limits: RobotLimits, *, t_max: float = 90.0):
    """A wall across a 12 x 10 m room, open above y = 8 m, with two gaps 4 m apart on either
    side of the straight line, each with a post that the 'map' holds only while the robot is
    within 2 m of it: narrow passages at the map's resolution look open from afar and close
    up close. Returns (results, trajectory)."""
    base = np.zeros((100, 120), np.int8)
    base[0, :] = base[-1, :] = base[:, 0] = base[:, -1] = 1
    base[:80, 60:62] = 1  # the wall, open above y = 8 m
    posts = []
    for y0 in (1.4, 5.4):  # two 1.2 m gaps, each with a 0.4 m post in the middle
        r0 = int(round(y0 / RES))
        base[r0 : r0 + 12, 60:62] = 0
        posts.append((slice(r0 + 4, r0 + 8), slice(58, 64), np.array([6.1, y0 + 0.6])))
    nav = Navigator(cfg, limits)
    nav.set_goal(10.5, 4.0)
    pose, vel, track, results = np.array([1.5, 4.0, 0.0]), (0.0, 0.0), [], []
    dt = cfg.control_dt_s
    for i in range(int(t_max / dt)):
        state = base.copy()
        for rs, cs, centre in posts:
            if np.hypot(*(pose[:2] - centre)) < 2.0:
                state[rs, cs] = 1
        grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES, version=None)
        centres = _occupied_centres(state)
        scan = centres[np.linalg.norm(centres - pose[:2], axis=1) < 6.0]
        v, w, status = nav.step(i * dt, pose, vel, grid, scan)
        results.extend(status.results)
        if results:
            break
        pose = rollout(pose, np.array([v]), np.array([w]), np.array([dt]))[0, 0]
        vel = (v, w)
        track.append(pose.copy())
    return results, np.array(track)


def test_passages_that_close_up_close_are_remembered(limits: RobotLimits) -> None:
    # The memory of where the path turned lethal sends the robot over the top
    results, track = _flicker_run(NavConfig(), limits)
    assert [r.outcome for r in results] == [Outcome.REACHED], results
    assert track[:, 1].max() > 8.0
    # Without it the robot drives between the two gaps for as long as it is let
    results, track = _flicker_run(NavConfig(blocked_memory_m=0.0), limits, t_max=45.0)
    assert results == [], results
    assert track[:, 0].max() < 6.0


def test_navigator_times_its_planners(limits: RobotLimits) -> None:
    nav = Navigator(NavConfig(), limits)
    nav.set_goal(11.0, 1.0)
    _simulate(nav, _maze(), (1.0, 1.0, 0.0), t_max=5.0)
    times = nav.times.as_dict()
    assert times["plans"] >= 1 and times["local_steps"] >= 40 and times["costmaps"] == 1
    assert times["plan_ms"] > 0 and times["local_ms"] > 0


# --------------------------------------------------------------------------- known-map prior


def test_prior_map_loads_into_the_grid(tmp_path: Path) -> None:
    from robot_agent.mapping import OccupancyGrid
    from robot_agent.mapping.export import save_map_server
    from robot_agent.mapping.grid import GridGeometry
    from robot_agent.perception import apply_prior_map
    from usar_swarm.base.config.mapping import MappingConfig

    rng = np.random.default_rng(3)
    truth = rng.choice(np.array([-1, 0, 1], np.int8), size=(40, 60), p=[0.2, 0.6, 0.2])

    class Map:
        geometry = GridGeometry((-3.0, -2.0), RES, truth.shape)

        def state(self):
            return truth

    _, yml = save_map_server(Map(), tmp_path / "prior")
    # A fixed grid on the same lattice: the state comes back exactly
    fixed = OccupancyGrid(MappingConfig(bounds=(-3.0, -2.0, 3.0, 2.0), prior_map=yml))
    assert apply_prior_map(fixed, yml) == int((truth != -1).sum())
    assert np.array_equal(fixed.state(), truth)
    # A growing grid smaller than the map grows to hold it; the map's cells land in place
    grow = OccupancyGrid(MappingConfig(initial_size_m=2.0, chunk_m=1.0))
    apply_prior_map(grow, yml)
    r0, c0 = grow.world_to_cell((-3.0 + RES / 2, -2.0 + RES / 2))
    assert np.array_equal(grow.state()[r0 : r0 + 40, c0 : c0 + 60], truth)
    assert (grow.state() != -1).sum() == (truth != -1).sum()
    # Evidence at the clamps: a free cell needs several hits to turn occupied
    cfg = fixed.config
    assert fixed.log_odds[truth == 0].max() == pytest.approx(cfg.l_min)
    assert fixed.log_odds[truth == 1].min() == pytest.approx(cfg.l_max)


def test_stamp_discs_blocks_cells_within_the_radius() -> None:
    from robot_agent.nav.costmap import stamp_discs

    cost = np.zeros((50, 50), np.uint8)
    cost[0, 0] = LETHAL
    out = stamp_discs(
        cost, np.array([[2.0, 3.0], [0.05, 0.05]]), radius=0.5, origin=(0.0, 0.0), resolution=RES
    )
    rr, cc = np.mgrid[0:50, 0:50]
    d = np.hypot((cc + 0.5) * RES - 2.0, (rr + 0.5) * RES - 3.0)
    assert (out[d <= 0.5] == INSCRIBED).all() and (out[(d > 0.5) & (rr > 10)] == 0).all()
    assert out[0, 0] == LETHAL and cost.max() == LETHAL and (cost[1:] == 0).all()  # a copy


# --------------------------------------------------------------------------- eval nav design


@pytest.fixture(scope="module")
def eval_world():
    """The eval's world (a generated cluttered 30 x 30 m one), its truth and goal space."""
    from usar_swarm.apps.evals.nav import free_space
    from usar_swarm.base.config import load_config, robot_model
    from world_server.world import truth_grid, world_from_config

    cfg = load_config(Path(__file__).resolve().parents[2] / "configs/eval_nav.yaml")
    model = robot_model(cfg)
    spec = world_from_config(cfg.world, seed=cfg.run.seed, robot_radius_m=model.radius_m)
    truth = truth_grid(spec, resolution=RES, robot=model)
    blocked = truth.occupied | ~truth.traversable
    space = free_space(
        blocked, origin=truth.origin, resolution=RES, clearance_m=0.9, passable_m=0.6
    )
    return truth, blocked, space


def _truth_path_exists(blocked: np.ndarray, origin, a, b, limits: RobotLimits) -> bool:
    cfg = NavConfig()
    cost = build_costmap(
        blocked.astype(np.int8),
        ~blocked,
        resolution=RES,
        robot_radius=limits.radius_m + cfg.footprint_padding_m,
        inflation_radius=cfg.inflation_radius_m,
        cost_scaling=cfg.cost_scaling_factor,
        unknown_cost=None,
    )
    plan = AStarPlanner(snap_radius_m=0.0).plan(
        cost, origin=origin, resolution=RES, start_xy=a, goal_xy=b
    )
    return plan is not None


def test_sequential_legs_are_long_free_and_reachable(eval_world, limits: RobotLimits) -> None:
    from usar_swarm.apps.evals.nav import sequential_legs

    truth, blocked, space = eval_world
    start = tuple(space.centres()[0])
    goals = sequential_legs(
        space, np.random.default_rng(1), start_xy=start, n=12, min_leg_m=8.0, max_leg_m=14.0
    )
    assert goals == sequential_legs(
        space, np.random.default_rng(1), start_xy=start, n=12, min_leg_m=8.0, max_leg_m=14.0
    )  # seeded
    points = [start, *goals]
    for a, b in zip(points[:-1], points[1:], strict=True):
        assert 8.0 <= math.dist(a, b) <= 14.0
        r, c = int((b[1] - truth.origin[1]) / RES), int((b[0] - truth.origin[0]) / RES)
        assert space.ok[r, c] and space.clearance[r, c] >= 0.9
        assert _truth_path_exists(blocked, truth.origin, a, b, limits)


def test_crossing_trials_swap_through_an_open_centre(eval_world) -> None:
    from usar_swarm.apps.evals.nav import crossing_trial

    _, _, space = eval_world
    rng = np.random.default_rng(2)
    for _ in range(5):
        tr = crossing_trial(space, rng, robots=4, min_leg_m=8.0, max_leg_m=12.0)
        starts = np.array([s[:2] for s in tr.starts])
        goals = np.array(tr.goals)
        legs = np.hypot(*(goals - starts).T)
        assert (legs >= 8.0).all() and (legs <= 12.0 + 4 * 0.8).all()
        # Each straight line passes close to the centre, and each goal is another's start
        mid = 0.5 * (starts + goals)
        assert np.hypot(*(mid - np.array(tr.centre)).T).max() <= 0.8
        assert sorted(map(tuple, goals)) == sorted(map(tuple, starts))
        # Facing its goal at the start
        for (x, y, yaw), g in zip(tr.starts, tr.goals, strict=True):
            assert abs(math.remainder(math.atan2(g[1] - y, g[0] - x) - yaw, 2 * math.pi)) < 1e-3


def test_scoring_assigns_contacts_to_legs_and_counts_robot_contacts_once(tmp_path) -> None:
    from usar_swarm.apps.evals.nav import Leg, Trial, cell_figures, score_trial

    legs = [Leg("r1", (5.0, 0.0), 5.0), Leg("r1", (5.0, 5.0), 5.0), Leg("r2", (0.0, 5.0), 4.0)]
    trial = Trial("known", 4, tmp_path, legs)
    rep = {
        "r1": [
            {
                "outcome": "reached",
                "time_s": 10.0,
                "distance_m": 6.0,
                "t_start": 0.1,
                "t_end": 10.1,
            },
            {
                "outcome": "unreachable",
                "time_s": 5.0,
                "distance_m": 1.0,
                "t_start": 10.2,
                "t_end": 15.2,
            },
        ],
        "r2": [
            {"outcome": "reached", "time_s": 8.0, "distance_m": 5.0, "t_start": 0.1, "t_end": 8.1}
        ],
    }
    summary = {
        "sim_time_s": 16.0,
        "robots": {
            n: {
                "agent": {
                    "route": {
                        "legs": v,
                        "nav_ms": {"plans": 2, "plan_ms": 3.0, "local_steps": 10, "local_ms": 1.0},
                    }
                }
            }
            for n, v in rep.items()
        },
    }
    events = [
        {"t": 3.0, "event": "collision", "robot": "r1", "kind": "robot", "other": "r2"},
        {"t": 3.0, "event": "collision", "robot": "r2", "kind": "robot", "other": "r1"},
        {"t": 12.0, "event": "collision", "robot": "r1", "kind": "obstacle", "other": "crate"},
        {"t": 1.0, "event": "spawn", "robot": "r1"},
    ]
    score_trial(trial, summary, events)
    assert [leg.outcome for leg in legs] == ["reached", "unreachable", "reached"]
    assert trial.robot_contacts == 1 and trial.obstacle_contacts == 1
    assert (legs[0].robot_hits, legs[1].obstacle_hits, legs[2].robot_hits) == (1, 1, 0)
    fig = cell_figures([trial])
    assert (fig.pairs, fig.reached, fig.clean_trials, fig.trials) == (3, 2, 0, 1)
    assert fig.path_ratio == pytest.approx((6.0 / 5.0 + 5.0 / 4.0) / 2)
    assert fig.plan_ms == pytest.approx(3.0) and fig.dwa_ms == pytest.approx(1.0)


def test_robot_slows_down_near_a_teammate(limits: RobotLimits) -> None:
    state = np.zeros((60, 100), np.int8)
    state[0, :] = 1
    cfg = NavConfig()

    def top_speed(teammates) -> float:
        nav = Navigator(cfg, limits)
        nav.set_goal(9.0, 3.0)
        pose, vel, top = np.array([1.0, 3.0, 0.0]), (0.0, 0.0), 0.0
        grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES, version=0)
        for i in range(40):
            v, w, _ = nav.step(i * 0.1, pose, vel, grid, None, teammates)
            pose = rollout(pose, np.array([v]), np.array([w]), np.array([0.1]))[0, 0]
            vel, top = (v, w), max(top, v)
        return top

    ahead = np.array([[3.0, 4.2]])  # beside the path ahead, within the slow radius all along
    assert top_speed(ahead) <= cfg.teammate_slow_speed_mps + 1e-9
    assert top_speed(None) > 2 * cfg.teammate_slow_speed_mps
    behind = np.array([[-0.5, 3.5]])  # 1.6 m away, but the robot drives away from it
    assert top_speed(behind) > 2 * cfg.teammate_slow_speed_mps


def test_robot_turning_away_from_a_teammate_beside_it_drives_off_uncapped(
    limits: RobotLimits,
) -> None:
    """A team's start: the path leads back past a teammate standing beside the robot. The
    robot turns on the spot (its heading sweeps past the teammate, so the slow-down comes on
    and goes off again) and must then drive off at full speed while still within the slow
    radius: the teammate is beside and then behind it, never ahead of where it drives."""
    state = np.zeros((60, 100), np.int8)
    state[0, :] = 1
    cfg = NavConfig()
    mate = np.array([[5.0, 4.5]])  # 1.5 m to the robot's left
    nav = Navigator(cfg, limits)
    nav.set_goal(0.5, 3.0)  # 4.5 m behind the robot
    pose, vel = np.array([5.0, 3.0, 0.0]), (0.0, 0.0)
    grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES, version=0)
    modes, top_near = [], 0.0
    for i in range(60):
        v, w, status = nav.step(i * 0.1, pose, vel, grid, None, mate)
        modes.append(status.mode)
        if np.hypot(*(pose[:2] - mate[0])) < cfg.teammate_slow_radius_m:
            top_near = max(top_near, v)
        pose = rollout(pose, np.array([v]), np.array([w]), np.array([0.1]))[0, 0]
        vel = (v, w)
    assert "rotate" in modes[:5]  # it did turn on the spot first
    assert top_near > 2 * cfg.teammate_slow_speed_mps
    assert np.hypot(*(pose[:2] - mate[0])) > cfg.teammate_slow_radius_m + 1.0  # no stall


# --------------------------------------------------------------------------- rules of the road


def _team_run(
    cfg: NavConfig,
    limits: RobotLimits,
    starts,
    goals,
    *,
    t_max: float = 40.0,
    parked=(),
    state: np.ndarray | None = None,
):
    """Robots r1, r2, ... each with its own real Navigator in an open 12 x 8 m room, stepped
    together on exact unicycles. Each sees the others as a TeamState (pose, velocity, right of
    way by name: r1 first) and in its 'lidar' as a ring of body points; ``parked`` robots
    stand still without a goal. Returns (outcomes with messages, closest centre distance, the
    modes each navigating robot used). ``state``: another 12 x 8 m grid."""
    from robot_agent.nav import TeamState

    if state is None:
        state = np.zeros((80, 120), np.int8)
        state[0, :] = state[-1, :] = state[:, 0] = state[:, -1] = 1
    grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES, version=0)
    walls = _occupied_centres(state)
    ring = 0.25 * np.c_[np.cos(np.linspace(0, 6.28, 24)), np.sin(np.linspace(0, 6.28, 24))]
    poses = [np.asarray(p, float) for p in [*starts, *parked]]
    vels = [(0.0, 0.0)] * len(poses)
    navs = [Navigator(cfg, limits) for _ in starts]
    for nav, g in zip(navs, goals, strict=True):
        nav.set_goal(*g)
    outcomes: list = [None] * len(navs)
    modes: list[set[str]] = [set() for _ in navs]
    closest = np.inf
    dt = cfg.control_dt_s
    for i in range(int(t_max / dt)):
        cmds = [(0.0, 0.0)] * len(poses)
        for k, nav in enumerate(navs):
            if outcomes[k] is not None:
                continue
            others = [j for j in range(len(poses)) if j != k]
            team = TeamState(
                np.array([poses[j][:2] for j in others]),
                np.array([poses[j][2] for j in others]),
                np.array(
                    [
                        vels[j][0] * np.array([math.cos(poses[j][2]), math.sin(poses[j][2])])
                        for j in others
                    ]
                ),
                np.array([j < k for j in others]),
            )
            near = walls[np.linalg.norm(walls - poses[k][:2], axis=1) < 6.0]
            scan = np.concatenate([near, *(poses[j][:2] + ring for j in others)])
            v, w, status = nav.step(i * dt, poses[k], vels[k], grid, scan, team)
            modes[k].add(status.mode)
            if status.results:
                outcomes[k] = (status.result.outcome, status.result.message)
            cmds[k] = (v, w)
        for k, (v, w) in enumerate(cmds):
            poses[k] = rollout(poses[k], np.array([v]), np.array([w]), np.array([dt]))[0, 0]
            vels[k] = (v, w)
        closest = min(
            closest,
            min(
                float(np.hypot(*(a[:2] - b[:2])))
                for j, a in enumerate(poses)
                for b in poses[j + 1 :]
            ),
        )
        if all(o is not None for o in outcomes):
            break
    return outcomes, closest, modes


def test_face_to_face_deadlock_resolved_by_giving_way(limits: RobotLimits) -> None:
    # Two robots nose to nose, each going where the other is: r2 has no right of way
    starts, goals = [(5.0, 4.0, 0.0), (5.75, 4.0, math.pi)], [(9.0, 4.0), (1.0, 4.0)]
    outcomes, closest, modes = _team_run(NavConfig(), limits, starts, goals)
    assert [o[0] for o in outcomes] == [Outcome.REACHED, Outcome.REACHED], outcomes
    assert "give_way" in modes[1] and "give_way" not in modes[0]  # only the lower priority
    assert closest >= 0.7  # never closer than where they started: no contact
    # Without the rules both stand nose to nose until their recoveries run out
    outcomes, _, _ = _team_run(NavConfig(give_way=False, keep_right=False), limits, starts, goals)
    assert [o[0] for o in outcomes] == [Outcome.UNREACHABLE, Outcome.UNREACHABLE], outcomes


def test_side_by_side_robots_drive_apart(limits: RobotLimits) -> None:
    # Closer than the teammate discs allow (the eval's stuck pair): no turn is safe, driving on
    # is tangential; the escape rule lets each drive on while the gap does not shrink
    starts, goals = [(6.0, 4.0, 0.0), (6.0, 4.58, 0.0)], [(1.0, 4.6), (11.0, 4.0)]
    outcomes, closest, _ = _team_run(NavConfig(), limits, starts, goals)
    assert [o[0] for o in outcomes] == [Outcome.REACHED, Outcome.REACHED], outcomes
    assert closest >= 0.58 - NavConfig().escape_tolerance_m - 1e-6
    off = NavConfig(give_way=False, escape_tolerance_m=0.0, escape_gain_m=10.0)
    outcomes, _, _ = _team_run(off, limits, starts, goals)
    assert [o[0] for o in outcomes] == [Outcome.UNREACHABLE, Outcome.UNREACHABLE], outcomes


def test_head_on_robots_keep_right(limits: RobotLimits) -> None:
    starts, goals = [(1.0, 4.0, 0.0), (11.0, 4.0, math.pi)], [(11.0, 4.0), (1.0, 4.0)]
    outcomes, closest, _ = _team_run(NavConfig(), limits, starts, goals)
    assert [o[0] for o in outcomes] == [Outcome.REACHED, Outcome.REACHED], outcomes
    _, closest_off, _ = _team_run(NavConfig(keep_right=False), limits, starts, goals)
    assert closest > closest_off + 0.05  # swerving apart early leaves more room


def _doorway() -> np.ndarray:
    """12 x 8 m, split at x = 6 m by a 0.2 m wall with a 1.4 m doorway at y = 3.3..4.7 m."""
    state = np.zeros((80, 120), np.int8)
    state[0, :] = state[-1, :] = state[:, 0] = state[:, -1] = 1
    state[:, 59:61] = 1
    state[33:47, 59:61] = 0
    return state


def test_a_path_through_a_doorway_finds_the_passage() -> None:
    from robot_agent.nav.social import next_passage

    path = np.stack([np.linspace(3.0, 9.0, 61), np.full(61, 4.0)], axis=1)
    clear = np.minimum(np.abs(path[:, 0] - 6.0), 1.0) + 0.6  # 0.6 m at the door, 1.6 m away
    door = next_passage(path, clear, half_width_m=0.8, lookahead_m=4.0)
    assert door is not None and door.distance_m == pytest.approx(2.8) and door.xy[0] > 5.7
    assert next_passage(path, clear, half_width_m=0.8, lookahead_m=2.0) is None
    assert next_passage(path, clear, half_width_m=0.0, lookahead_m=4.0) is None


def test_passage_rules_slow_a_robot_through_a_doorway(limits: RobotLimits) -> None:
    """Through a doorway at most passage_speed_mps; off (the default), at full speed."""
    speeds = {}
    for cfg in (NavConfig(passage_half_width_m=0.8), NavConfig()):
        nav = Navigator(cfg, limits)
        nav.set_goal(10.0, 4.0)
        state = _doorway()
        status, results, track, min_clear, _ = _simulate(nav, state, (3.0, 4.0, 0.0), t_max=30)
        assert results and results[-1].outcome == Outcome.REACHED
        at_door = np.abs(track[:, 0] - 6.0) < 0.2
        step = np.hypot(*np.diff(track, axis=0)[:, :2].T) / cfg.control_dt_s
        speeds[cfg.passage_half_width_m] = float(step[at_door[1:]].max())
    assert speeds[0.8] <= NavConfig().passage_speed_mps + 1e-6 < speeds[0.0]


def test_keep_right_band_is_on_the_left_of_an_oncoming_teammate() -> None:
    from robot_agent.nav import TeamState
    from robot_agent.nav.social import keep_right_cost, oncoming

    pose = np.array([1.0, 4.0, 0.0])
    team = TeamState(
        np.array([[5.0, 4.0], [5.0, 1.0]]),
        np.array([math.pi, math.pi]),
        np.zeros((2, 2)),
        np.zeros(2, bool),
    )
    assert oncoming(pose, team, range_m=4.5, facing_rad=1.3).tolist() == [True, False]
    cost = keep_right_cost(
        np.zeros((80, 120), np.uint8),
        pose,
        team.xy[:1],
        radius=0.8,
        band_m=1.5,
        value=240,
        origin=(0.0, 0.0),
        resolution=RES,
    )
    assert cost[int(5.5 / RES), 50] == 240 and cost[int(2.5 / RES), 50] == 0  # left, not right


def test_goal_occupied_by_a_parked_teammate_ends_unreachable(limits: RobotLimits) -> None:
    cfg = NavConfig()
    outcomes, closest, modes = _team_run(
        cfg, limits, [(2.0, 4.0, 0.0)], [(8.0, 4.0)], parked=[(8.0, 4.0, 0.0)], t_max=60.0
    )
    assert outcomes == [(Outcome.UNREACHABLE, "goal occupied by a teammate")]
    assert not modes[0] & set(cfg.recovery_sequence)  # waiting, not recovering
    assert closest >= limits.radius_m + cfg.teammate_radius_m


def test_navdriver_extrapolates_teammates_and_gives_right_of_way_by_name(limits) -> None:
    from robot_agent.behaviours.navigate import NavDriver
    from robot_agent.behaviours.team import Teammate

    beacons = {
        "r1": Teammate(1.0, (1.0, 2.0, 0.0), None, None),
        "r3": Teammate(1.0, (4.0, 4.0, 0.0), None, None),
    }

    class Team:
        def teammates(self):
            return beacons

    model = RobotModelConfig.model_validate(yaml.safe_load(JACKAL_YAML.read_text()))
    cfg = NavConfig(teammate_extrapolate_s=1.0, teammate_timeout_s=5.0)
    driver = NavDriver(cfg, model, team=Team(), robot="r2")
    first = driver.team_state(1.2)
    assert first.xy.tolist() == [[1.0, 2.0], [4.0, 4.0]]  # one beacon: no velocity yet
    assert first.right_of_way.tolist() == [True, False]
    beacons["r1"] = Teammate(2.0, (1.5, 2.0, 0.0), None, None)  # 0.5 m/s along x
    later = driver.team_state(2.4)
    assert later.velocity[0] == pytest.approx([0.5, 0.0])
    assert later.xy[0] == pytest.approx([1.5 + 0.5 * 0.4, 2.0])
    assert driver.team_state(5.0).xy[0] == pytest.approx([2.0, 2.0])  # at most 1 s ahead


def test_robot_slows_down_for_lidar_points_its_map_does_not_hold(limits: RobotLimits) -> None:
    """Scan points on mapped walls, or a cell or two in front of them, leave the speed alone;
    points of a body standing on ground the map holds as free and clear (a teammate with the
    radio down) cap it, ahead of the robot only."""
    state = np.zeros((60, 100), np.int8)
    state[0, :] = state[59, :] = 1  # walls along y = 0 and y = 6
    wall_pts = np.c_[np.arange(0.0, 10.0, 0.05), np.full(200, 0.05)]
    wall_pts = np.vstack([wall_pts, wall_pts + [0.0, 0.17], wall_pts + [0.0, 5.9]])
    cfg = NavConfig()

    def top_speed(extra: np.ndarray | None) -> float:
        nav = Navigator(cfg, limits)
        nav.set_goal(9.0, 3.0)
        pose, vel, top = np.array([1.0, 3.0, 0.0]), (0.0, 0.0), 0.0
        grid = NavGrid(state, np.ones_like(state, bool), (0.0, 0.0), RES, version=0)
        for i in range(40):
            scan = wall_pts if extra is None else np.vstack([wall_pts, extra])
            v, w, _ = nav.step(i * 0.1, pose, vel, grid, scan, None)
            pose = rollout(pose, np.array([v]), np.array([w]), np.array([0.1]))[0, 0]
            vel, top = (v, w), max(top, v)
        return top

    body = np.c_[np.full(9, 3.0), np.linspace(4.0, 4.4, 9)]  # beside the path ahead
    assert top_speed(None) > 2 * cfg.teammate_slow_speed_mps
    assert top_speed(body) <= cfg.teammate_slow_speed_mps + 1e-9
    assert top_speed(body - [2.5, 0.0]) > 2 * cfg.teammate_slow_speed_mps  # behind it


def _footprint(pose: np.ndarray, half_l: float, half_w: float) -> np.ndarray:
    """[4, 2] corners of the robot's rectangle at ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    local = np.array([[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    return pose[:2] + local @ np.array([[c, s], [-s, c]])


def _rectangles_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals [4, 2]."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def _lidar_sees(pose: np.ndarray, other: np.ndarray, half_l: float, half_w: float) -> np.ndarray:
    """The other robot's outline as a lidar at (0.12, 0) on ``pose`` returns it: points every
    2 cm, none inside the VLP-16's 0.4 m minimum range."""
    corners = _footprint(other, half_l, half_w)
    pts = np.concatenate([np.linspace(corners[i], corners[(i + 1) % 4], 14) for i in range(4)])
    sensor = pose[:2] + 0.12 * np.array([math.cos(pose[2]), math.sin(pose[2])])
    return pts[np.hypot(*(pts - sensor).T) >= 0.4]


def _free_rays(sensor_xy: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Ends of the beams that hit nothing within 4 m: one a degree, but none within 2 degrees
    of a point ``seen`` (those beams end on the other robot)."""
    bearings = np.radians(np.arange(360.0))
    if len(seen):
        hit = np.arctan2(*(seen - sensor_xy).T[::-1])
        gap = np.abs((bearings[:, None] - hit[None] + np.pi) % (2 * np.pi) - np.pi)
        bearings = bearings[gap.min(axis=1) > np.radians(2.0)]
    return sensor_xy + 4.0 * np.c_[np.cos(bearings), np.sin(bearings)]


@pytest.mark.parametrize("cap_on", [True, False])
def test_robots_crossing_with_the_radio_down_do_not_touch(limits: RobotLimits, cap_on) -> None:
    """Two robots whose paths cross at right angles, with no radio: each knows the other only
    as lidar points on ground its map holds as free. (In building_30x30's whole-run blackout
    two such crossings, at 1-1.2 m/s each, ended in contact: DWA takes the points for standing
    still, and braking from full speed took longer than the other needed to arrive.) With the
    slow-down for unmapped bodies they do not touch; without it (the old behaviour) they do."""
    state = np.zeros((140, 140), np.int8)  # 14 x 14 m, all known free
    grid = NavGrid(state, np.ones_like(state, bool), (-2.0, -2.0), RES, version=0)
    cfg = NavConfig(unmapped_slow_radius_m=2.5 if cap_on else 0.0)
    half_l, half_w = 0.254, 0.215
    navs = [Navigator(cfg, limits), Navigator(cfg, limits)]
    memories = [
        ObstacleMemory(
            max_age_s=cfg.obstacle_memory_s,
            voxel_m=cfg.obstacle_memory_voxel_m,
            blind_m=cfg.obstacle_memory_blind_m,
            keep_radius_m=navs[0].local.window_radius,
            body_half_length_m=half_l,
            body_half_width_m=half_w,
        )
        for _ in navs
    ]
    poses = [np.array([0.0, 5.0, 0.0]), np.array([5.0, -0.1, math.pi / 2])]
    navs[0].set_goal(11.0, 5.0)
    navs[1].set_goal(5.0, 11.0)
    vels = [(0.0, 0.0), (0.0, 0.0)]
    touched, closest, top = False, np.inf, 0.0
    for i in range(120):
        cmds = []
        for k in (0, 1):
            seen = _lidar_sees(poses[k], poses[1 - k], half_l, half_w)
            sensor = np.r_[
                poses[k][:2] + 0.12 * np.array([np.cos(poses[k][2]), np.sin(poses[k][2])]), 0.3
            ]
            free = _free_rays(sensor[:2], seen)
            memories[k].update(
                i * 0.1,
                map_from_odom=np.eye(4),
                robot_pose=poses[k],
                sensor=sensor,
                points=np.c_[np.vstack([seen, free]), np.full(len(seen) + len(free), 0.15)],
                mark=np.r_[np.ones(len(seen), bool), np.zeros(len(free), bool)],
                rays=np.ones(len(seen) + len(free), bool),
            )
            held = memories[k].obstacle_xy(
                np.eye(4),
                sensor[:2],
                margin_m=cfg.obstacle_memory_margin_m,
                step_m=cfg.local_resolution_m,
            )
            scan = np.vstack([seen, held])
            v, w, _ = navs[k].step(i * 0.1, poses[k], vels[k], grid, scan, None)
            cmds.append((v, w))
        for k in (0, 1):
            v, w = cmds[k]
            poses[k] = rollout(poses[k], np.array([v]), np.array([w]), np.array([0.1]))[0, 0]
            vels[k] = (v, w)
            top = max(top, v)
        a, b = (_footprint(p, half_l, half_w) for p in poses)
        touched |= _rectangles_overlap(a, b)
        closest = min(closest, float(np.hypot(*(poses[0][:2] - poses[1][:2]))))
    assert top > 1.0  # both drove at speed where nothing was near
    if cap_on:
        assert not touched, closest
        assert closest < 1.0  # and both came up to the crossing (neither stopped far off)
    else:
        assert touched, closest  # the old behaviour: they run into each other


def _reference_local_field(
    dwa: DWAPlanner, position: np.ndarray, scan_xy: np.ndarray, lethal: np.ndarray
) -> np.ndarray:
    """The local field's distances written plainly: lethal cells as k x k blocks by
    ``np.repeat``, then scan points, then the transform framed by a ring of inf."""
    k = max(1, round(RES / dwa.cfg.local_resolution_m))
    r = dwa.window_radius
    c0 = int(math.floor((position[0] - r) / RES))
    r0 = int(math.floor((position[1] - r) / RES))
    ncell = int(math.ceil(2 * r / RES)) + 1
    obst = np.zeros((ncell * k, ncell * k), dtype=bool)
    rows, cols = lethal.shape
    gr0, gr1, gc0, gc1 = max(r0, 0), min(r0 + ncell, rows), max(c0, 0), min(c0 + ncell, cols)
    if gr0 < gr1 and gc0 < gc1:
        block = np.repeat(np.repeat(lethal[gr0:gr1, gc0:gc1], k, axis=0), k, axis=1)
        obst[(gr0 - r0) * k : (gr1 - r0) * k, (gc0 - c0) * k : (gc1 - c0) * k] = block
    ij = np.floor((scan_xy - np.array([c0 * RES, r0 * RES])) / (RES / k)).astype(np.int64)
    ok = ((ij >= 0) & (ij < obst.shape[0])).all(axis=1)
    obst[ij[ok, 1], ij[ok, 0]] = True
    dist = np.full((obst.shape[0] + 2, obst.shape[1] + 2), np.inf, dtype=np.float32)
    dt = cv2.distanceTransform((~obst).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    dist[1:-1, 1:-1] = dt * np.float32(RES / k)
    return dist


def test_local_field_is_the_plain_raster_to_the_bit(
    limits: RobotLimits, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The local field's distances equal the plain raster's, near the map's corners (windows
    cut by the grid's border) and inside it, with and without lethal cells in reach."""
    _pin_distance_transform(monkeypatch)
    dwa = DWAPlanner(NavConfig(), limits)
    rng = np.random.default_rng(12)
    for case in range(12):
        lethal = rng.random((90, 70)) < (0.0 if case == 0 else 0.03)
        position = rng.uniform([-1.0, -1.0], [8.0, 10.0])
        scan = position + rng.uniform(-3.5, 3.5, (200, 2))
        field = dwa.local_field(
            position, scan_xy=scan, teammates_xy=None, lethal=lethal, origin=(0.0, 0.0),
            resolution=RES,
        )  # fmt: skip
        want = _reference_local_field(dwa, position, scan, lethal)
        assert np.array_equal(field.dist, want), case


def test_rays_are_the_scan_points_not_of_the_no_ray_classes() -> None:
    from robot_agent.behaviours.navigate import _NO_RAY, _rays
    from robot_agent.mapping import PointClass

    classes = np.random.default_rng(1).integers(0, len(PointClass), 5000).astype(np.uint8)
    rays = _rays(classes)
    assert np.array_equal(rays, ~np.isin(classes, _NO_RAY))
    assert rays.any() and not rays.all()
