"""The ``explore`` behaviour on hand-made maps: team-map merge, teammates, plan rate, done."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robot_agent.behaviours import REGISTRY, Observation
from robot_agent.behaviours.explore import Explore, merge_maps
from robot_agent.behaviours.team import Teammate, TeamSnapshot
from tests.unit.handmade_maps import ORIGIN, RES, F, U, X
from tests.unit.handmade_maps import HandMadeGrid as FakeGrid
from tests.unit.handmade_maps import HandMadePerception as FakePerception
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.geometry import planar_pose_matrix


@dataclass
class FakeTeam:
    snapshot: TeamSnapshot | None = None
    mates: dict[str, Teammate] = field(default_factory=dict)

    def team_map(self) -> TeamSnapshot | None:
        return self.snapshot

    def teammates(self) -> dict[str, Teammate]:
        return self.mates


def _room(known_cols: int) -> np.ndarray:
    """A 10x10 m walled room whose columns beyond ``known_cols`` are unknown."""
    m = np.full((100, 100), F, np.int8)
    m[:2, :] = m[-2:, :] = X
    m[:, :2] = m[:, -2:] = X
    m[:, known_cols:] = U
    return m


def _behaviour(team: FakeTeam | None = None) -> Explore:
    cfg = Config()
    return Explore(
        nav_cfg=cfg.agent.nav, model=robot_model(cfg), explore_cfg=cfg.agent.explore, team=team
    )


def _obs(t: float, per: FakePerception) -> Observation:
    return Observation(t, None, None, None, per)


def test_explore_is_registered_and_the_default():
    assert REGISTRY["explore"] is Explore
    assert Config().agent.behaviour == "explore"


def test_merge_prefers_own_knowledge_and_fills_in_from_the_team():
    own = np.array([[U, F, X], [U, U, F]], np.int8)
    trav = np.array([[-1, 1, 0], [-1, -1, 0]], np.int8)  # (1, 2): free but too steep
    team = np.array([[F, X, F], [X, U, F]], np.int8)
    state, ok = merge_maps(own, trav, team)
    np.testing.assert_array_equal(state, [[F, F, X], [X, U, F]])
    np.testing.assert_array_equal(ok, [[True, True, False], [False, False, False]])
    state, ok = merge_maps(own, trav, None)
    np.testing.assert_array_equal(state, own)


def test_team_map_closes_frontiers_the_robot_has_not_seen():
    """Own map knows the left third; the team map knows all but the far right strip: the goal
    lies at the team's frontier, not the robot's own."""
    per = FakePerception(FakeGrid(_room(30)), planar_pose_matrix(-4.0, 0.0, 0.0))
    alone = _behaviour()
    alone.step(_obs(0.1, per))
    team = FakeTeam(TeamSnapshot(_room(85), ORIGIN, RES))
    shared = _behaviour(team)
    shared.step(_obs(0.1, per))
    assert alone.goal is not None and shared.goal is not None
    assert alone.goal.xy[0] < -1.5  # own frontier at x = -2
    assert shared.goal.xy[0] > 2.5  # team frontier at x = 3.5
    assert shared.announced_goals() == (shared.goal.xy, None)


def test_a_teammates_announced_goal_pushes_the_goal_away():
    # Unknown strips at both ends of the room, robot in the middle: two equal frontiers
    grid = _room(100)
    grid[2:-2, 2:12] = U
    grid[2:-2, 88:98] = U
    per = FakePerception(FakeGrid(grid), planar_pose_matrix(0.3, 0.0, 0.0))
    free = _behaviour()
    free.step(_obs(0.1, per))
    assert free.goal is not None
    side = np.sign(free.goal.xy[0])
    mate = Teammate(0.0, (free.goal.xy[0], free.goal.xy[1], 0.0), free.goal.xy, None)
    polite = _behaviour(FakeTeam(mates={"r2": mate}))
    polite.step(_obs(0.1, per))
    assert polite.goal is not None and np.sign(polite.goal.xy[0]) == -side
    # A beacon older than peer_timeout_s no longer steers
    stale = _behaviour(FakeTeam(mates={"r2": mate}))
    stale.step(_obs(0.1 + stale.cfg.peer_timeout_s + 1.0, per))
    assert stale.goal is not None and np.sign(stale.goal.xy[0]) == side


def test_frontier_search_runs_at_the_plan_rate_not_every_tick():
    per = FakePerception(FakeGrid(_room(50)), planar_pose_matrix(-3.0, 0.0, 0.0))
    b = _behaviour()
    for k in range(1, 31):  # 3 s of 0.1 s ticks
        b.step(_obs(0.1 * k, per))
    assert 3 <= b.plans <= 4, b.plans


def test_fully_known_room_is_done_and_the_robot_holds_still():
    per = FakePerception(FakeGrid(_room(100)), planar_pose_matrix(0.0, 0.0, 0.0))
    b = _behaviour()
    v, w = b.step(_obs(0.1, per))
    assert b.done and (v, w) == (0.0, 0.0)
    detail = b.status_detail()["explore"]
    assert detail["done"] is True and detail["done_at"] == 0.1
    assert "no frontier" in detail["reason"]
    assert b.announced_goals() == (None, None)


def _grid_takes(b: Explore, per: FakePerception, ticks: int, dt: float) -> list[float]:
    """Sim times at which the navigator took a new grid; the map changes every tick."""
    taken, version = [], None
    for k in range(1, ticks + 1):
        per.map_version = k
        b.step(_obs(dt * k, per))
        grid = b.driver._grid
        if grid is not None and grid.version != version:
            version = grid.version
            taken.append(round(dt * k, 6))
    return taken


def test_the_navigator_takes_the_grid_at_each_search_when_told_to():
    """nav_grid_on_plan: the grid is taken at each frontier search (the map's layers are fresh
    then) and nowhere else, whatever nav.grid_period_s says; without it the grid follows its
    own period, and mostly at other ticks than the searches."""
    cfg = Config()
    cfg.agent.nav.grid_period_s = 0.5
    cfg.agent.explore.nav_grid_on_plan = True

    def behaviour() -> Explore:
        return Explore(nav_cfg=cfg.agent.nav, model=robot_model(cfg), explore_cfg=cfg.agent.explore)

    per = FakePerception(FakeGrid(_room(50)), planar_pose_matrix(-3.0, 0.0, 0.0))
    aligned = behaviour()
    taken = _grid_takes(aligned, per, ticks=30, dt=0.2)
    assert aligned.plans >= 5
    assert taken == [round(0.2 + k * cfg.agent.explore.plan_period_s, 6) for k in range(len(taken))]
    assert len(taken) == aligned.plans
    cfg.agent.explore.nav_grid_on_plan = False
    own = _grid_takes(behaviour(), FakePerception(per.grid, per.pose), ticks=30, dt=0.2)
    assert own == [round(0.2 + 0.6 * k, 6) for k in range(len(own))] and len(own) == 10


def test_the_explorer_picks_no_goal_behind_a_gap_the_planner_will_not_take():
    """A wall across the room with a 0.8 m gap, unknown beyond: wide enough for the robot's
    0.33 m radius, too narrow for the planner's lethal radius (0.49 m). Matched to the
    planner, the explorer finds nothing it can reach; with its own radius it sends the robot
    at the gap."""
    m = _room(60)
    m[:, 40:42] = X
    m[46:54, 40:42] = F  # 8 cells at 0.1 m
    per = FakePerception(FakeGrid(m), planar_pose_matrix(-3.0, 0.0, 0.0))
    cfg = Config()

    def explore(match: bool) -> Explore:
        update = {"match_navigator": match}
        behaviour = Explore(
            nav_cfg=cfg.agent.nav,
            model=robot_model(cfg),
            explore_cfg=cfg.agent.explore.model_copy(update=update),
        )
        behaviour.step(_obs(0.1, per))
        return behaviour

    matched, own = explore(True), explore(False)
    nav = matched.driver.navigator
    lethal = nav.robot_radius + nav.local.lethal_margin(RES)
    assert nav.lethal_radius(RES) == lethal
    assert matched.explorer.cfg.robot_radius_m == lethal and 0.45 < lethal < 0.5
    assert own.explorer.cfg.robot_radius_m == cfg.agent.explore.robot_radius_m
    assert own.goal is not None and own.goal.xy[0] > -0.8  # beyond the wall (x -1.0 to -0.8)
    assert matched.goal is None and matched.explorer.done
