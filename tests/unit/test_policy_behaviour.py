"""The ``policy`` behaviour on hand-made maps: requests, goals, stale answers, macro ends."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robot_agent.behaviours import REGISTRY, Observation
from robot_agent.behaviours.explore import Explore
from robot_agent.behaviours.policy import Policy
from robot_agent.behaviours.team import Teammate
from tests.unit.handmade_maps import F, U, X
from tests.unit.handmade_maps import HandMadeGrid as FakeGrid
from tests.unit.handmade_maps import HandMadePerception as FakePerception
from usar_swarm.apps.policy.spaces import TEAMMATE_FIELDS, to_observation
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.config.policy import PolicyConfig
from usar_swarm.base.geometry import planar_pose_matrix
from usar_swarm.base.messages import PolicyGoal, PolicyObs


@dataclass
class FakeTeam:
    """A team without a shared frame: ``mates`` are the aligned teammates heard from,
    ``frames`` further teammates whose frame is known (through a third robot)."""

    mates: dict[str, Teammate] = field(default_factory=dict)
    frames: set[str] = field(default_factory=set)

    def team_map(self):
        return None

    def teammates(self) -> dict[str, Teammate]:
        return self.mates

    def aligned(self, name: str) -> bool:
        return name in self.mates or name in self.frames


def _room() -> np.ndarray:
    """A 10x10 m walled room, its right half unknown: frontiers along x = 0."""
    m = np.full((100, 100), F, np.int8)
    m[:2, :] = m[-2:, :] = X
    m[:, :2] = m[:, -2:] = X
    m[:, 50:] = U
    return m


def _setup(**policy):
    cfg = Config()
    sent: list[PolicyObs] = []
    team = FakeTeam()
    beh = Policy(
        nav_cfg=cfg.agent.nav, model=robot_model(cfg), explore_cfg=cfg.agent.explore,
        policy_cfg=PolicyConfig(**policy), team=team, robot="r1", team_names=["r1", "r2"],
        world_size=(10.0, 10.0), publish=lambda m: sent.append(decode(encode(m), PolicyObs)),
    )  # fmt: skip
    per = FakePerception(FakeGrid(_room()), planar_pose_matrix(-3.0, -3.0, 0.0))
    return beh, per, sent, team


def _obs(t: float, per: FakePerception) -> Observation:
    return Observation(t, None, None, None, per)


def _answer(beh: Policy, req: PolicyObs, **kw) -> PolicyGoal:
    args = {
        "robot": "r1",
        "episode": req.episode,
        "decision": req.decision,
        "candidate": 0,
        "x": 0.0,
        "y": 0.0,
        "yaw": None,
        "hold_s": 0.0,
    } | kw
    return PolicyGoal(**args)


def test_policy_is_registered():
    assert REGISTRY["policy"] is Policy


def test_start_request_candidates_channels_and_hold_still():
    beh, per, sent, _ = _setup(candidates=3)
    assert beh.step(_obs(0.1, per)) == (0.0, 0.0)
    assert len(sent) == 1 and beh.awaiting_decision()
    req = sent[0]
    assert (req.reason, req.decision, req.episode, req.robot) == ("start", 1, 0, "r1")
    assert req.channels.shape == (4, 10, 10) and req.cell_m == 1.0
    assert 1 <= req.n_candidates <= 3 and req.candidates.shape == (3, 4)
    valid = req.candidates[: req.n_candidates]
    assert (np.abs(valid[:, 0]) < 1.0).all()  # every candidate looks at the x = 0 frontier
    assert (valid[:, 3] > 0).all() and np.isfinite(valid[:, 3]).all()
    assert (req.channels[0][:, :5] == 255).all() and (req.channels[0][:, 5:] == 0).all()
    assert req.channels[2][2, 2] == 255  # the robot's own cell
    assert req.teammates == [
        {
            "robot": "r2",
            "known": False,
            "aligned": False,
            "pose": None,
            "goal": None,
            "prev_goal": None,
            "age_s": None,
            "detected": False,
        }
    ]
    # Still waiting: holds still, no second request
    assert beh.step(_obs(0.2, per)) == (0.0, 0.0) and len(sent) == 1


def test_stale_goal_is_dropped_and_a_valid_one_starts_the_macro_action():
    beh, per, sent, _ = _setup()
    beh.step(_obs(0.1, per))
    req = sent[0]
    beh.on_goal(_answer(beh, req, decision=req.decision + 5))
    beh.on_goal(_answer(beh, req, episode=3))
    assert beh.awaiting_decision() and beh.counts["stale_goals"] == 2
    beh.on_goal(_answer(beh, req, candidate=1 if req.n_candidates > 1 else 0))
    assert not beh.awaiting_decision()
    assert beh.driver.navigator.active
    k = 1 if req.n_candidates > 1 else 0
    np.testing.assert_allclose(beh.announced_goals()[0], req.candidates[k, :2], atol=1e-6)
    beh.step(_obs(0.2, per))
    assert len(sent) == 1  # the macro action runs: no new request
    assert beh.status_detail()["policy"]["stale_goals"] == 2


def test_point_goal_and_invalid_candidate_then_idle_request():
    beh, per, sent, _ = _setup(idle_hold_s=1.0)
    beh.step(_obs(0.1, per))
    beh.on_goal(_answer(beh, sent[0], candidate=-1, x=-2.0, y=-1.0, yaw=0.5))
    assert beh.driver.navigator.active and beh.goal.xy == (-2.0, -1.0)
    # A new decision (a timeout ends it) and an invalid index: hold still, then "idle"
    beh, per, sent, _ = _setup(idle_hold_s=1.0)
    beh.step(_obs(0.1, per))
    beh.on_goal(_answer(beh, sent[0], candidate=40))
    assert beh.counts["invalid_goals"] == 1 and not beh.awaiting_decision()
    assert beh.step(_obs(0.6, per)) == (0.0, 0.0) and len(sent) == 1
    beh.step(_obs(1.2, per))
    assert len(sent) == 2 and sent[1].reason == "idle" and sent[1].decision == 2


def test_teammate_detection_ends_the_macro_action_with_its_packet():
    beh, per, sent, team = _setup(min_macro_s=1.0, teammate_radius_m=3.0)
    beh.step(_obs(0.1, per))
    beh.on_goal(_answer(beh, sent[0]))
    beh.step(_obs(0.5, per))
    team.mates["r2"] = Teammate(0.9, (-2.0, -2.0, 0.0), (1.0, 1.0), None)  # 1.4 m away
    beh.step(_obs(1.0, per))
    assert len(sent) == 1  # the macro action is younger than min_macro_s
    team.mates["r2"] = Teammate(1.9, (-2.5, -2.0, 0.0), (1.0, 1.0), None)
    beh.step(_obs(2.0, per))
    assert len(sent) == 1  # still detected, not newly: no new end
    team.mates.clear()
    beh.step(_obs(2.5, per))
    team.mates["r2"] = Teammate(2.9, (-2.0, -2.0, 0.5), (1.0, 1.0), (0.0, 0.0))
    beh.step(_obs(3.0, per))
    assert len(sent) == 2 and sent[1].reason == "teammate_detected" and sent[1].teammate_detected
    mate = sent[1].teammates[0]
    assert mate["known"] and mate["aligned"] and mate["detected"] and mate["goal"] == [1.0, 1.0]
    assert mate["prev_goal"] == [0.0, 0.0] and abs(mate["age_s"] - 0.1) < 1e-6
    assert not beh.driver.navigator.active
    assert sent[1].channels[2].sum() == 2 * 255  # self and the teammate
    assert sent[1].reward["min_teammate_m"] is not None


def test_a_teammate_aligned_through_a_third_but_never_heard_is_aligned_not_known():
    beh, per, sent, team = _setup(candidates=2)
    team.frames.add("r2")
    beh.step(_obs(0.1, per))
    mate = sent[0].teammates[0]
    assert (mate["robot"], mate["known"], mate["aligned"], mate["pose"]) == (
        "r2",
        False,
        True,
        None,
    )
    obs = to_observation(sent[0], k=2)
    row = dict(zip(TEAMMATE_FIELDS, obs["teammates"][0], strict=True))
    assert row["aligned"] == 1.0 and row["known"] == 0.0
    # Without its frame the teammate is neither
    beh, per, sent, team = _setup(candidates=2)
    beh.step(_obs(0.1, per))
    row = dict(zip(TEAMMATE_FIELDS, to_observation(sent[0], k=2)["teammates"][0], strict=True))
    assert row["aligned"] == 0.0 and row["known"] == 0.0


def test_unanswered_request_is_asked_again_after_the_timeout():
    beh, per, sent, _ = _setup(decision_timeout_s=2.0)
    beh.step(_obs(0.1, per))
    beh.step(_obs(1.5, per))
    assert len(sent) == 1
    beh.step(_obs(2.2, per))
    assert len(sent) == 2 and sent[1].decision == 2 and sent[1].reason == "start"
    assert beh.counts["decision_timeouts"] == 1
    beh.on_goal(_answer(beh, sent[0]))  # the answer to the first request is stale now
    assert beh.awaiting_decision() and beh.counts["stale_goals"] == 1


def test_macro_timeout():
    beh, per, sent, _ = _setup(macro_timeout_s=1.0, macro_timeout_per_m=0.0)
    beh.step(_obs(0.1, per))
    beh.on_goal(_answer(beh, sent[0]))
    beh.step(_obs(0.5, per))
    beh.step(_obs(1.3, per))
    assert len(sent) == 2 and sent[1].reason == "timeout"


def test_without_frontier_searches_the_navigator_keeps_its_own_grid_period() -> None:
    """explore.nav_grid_on_plan hands the grid's period to the searches; the policy makes none,
    so its navigator keeps nav.grid_period_s (the explorer's takes the search period)."""
    cfg = Config()
    cfg.agent.explore.nav_grid_on_plan = True
    cfg.agent.explore.plan_period_s = 2.0
    cfg.agent.nav.grid_period_s = 0.5
    beh = Policy(nav_cfg=cfg.agent.nav, model=robot_model(cfg), explore_cfg=cfg.agent.explore)
    explore = Explore(nav_cfg=cfg.agent.nav, model=robot_model(cfg), explore_cfg=cfg.agent.explore)
    assert beh.driver.grid_period_s == 0.5 and explore.driver.grid_period_s == 2.0
