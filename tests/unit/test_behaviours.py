"""The behaviour contract: the registry, the factory from config and the default hooks."""

from __future__ import annotations

import typing

import pytest

from robot_agent.behaviours import (
    REGISTRY,
    Behaviour,
    BehaviourContext,
    Observation,
    make_behaviour,
)
from robot_agent.behaviours.explore import Explore
from robot_agent.behaviours.navigate import Waypoints
from robot_agent.behaviours.policy import Policy
from robot_agent.behaviours.team import Teammate
from robot_agent.behaviours.teleop import Teleop
from robot_agent.behaviours.wander import Wander
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.config.models import AgentConfig
from usar_swarm.base.messages import CmdVel, PolicyGoal, PolicyObs


class Team:
    def team_map(self):
        return None

    def teammates(self) -> dict[str, Teammate]:
        return {}


def _context(**kw) -> BehaviourContext:
    cfg = Config.model_validate(
        {
            "robots": {"count": 2},
            "agent": {"waypoints": {"r1": [(1.0, 2.0, 0.0, 0.0)], "r2": [(3.0, 4.0, 0.0, 1.0)]}},
        }
    )
    return BehaviourContext(config=cfg, model=robot_model(cfg), robot="r2", seed=7, **kw)


def test_the_registry_holds_exactly_the_config_choices():
    choices = typing.get_args(AgentConfig.model_fields["behaviour"].annotation)
    assert sorted(REGISTRY) == sorted(choices)
    assert all(issubclass(cls, Behaviour) for cls in REGISTRY.values())


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registered_behaviour_is_built_from_the_context(name):
    beh = make_behaviour(name, _context(team=Team()))
    assert type(beh) is REGISTRY[name]
    # Before any map or scan every behaviour holds still
    assert beh.step(Observation(0.1, None, None)) == (0.0, 0.0)


def test_an_unknown_behaviour_names_the_nearest_and_the_known_ones():
    with pytest.raises(
        ValueError,
        match=r"^unknown behaviour 'explor' \(did you mean 'explore'\?\); known: explore, "
        r"wander, teleop, waypoints, policy$",
    ):
        make_behaviour("explor", _context())


@pytest.mark.parametrize(
    ("cls", "kwargs"),
    [
        (Wander, {"cfg": Config().agent.wander, "seed": 0, "nav_cfg": Config().agent.nav}),
        (Teleop, {"timeout": 0.5}),
        (Explore, {"nav_cfg": Config().agent.nav, "explore_config": Config().agent.explore}),
        (Waypoints, {"nav_cfg": Config().agent.nav, "waypoints": [], "robots": "r1"}),
        (Policy, {"nav_cfg": Config().agent.nav, "policy_config": Config().agent.policy}),
    ],
)
def test_constructors_reject_keywords_they_do_not_declare(cls, kwargs):
    if cls is not Teleop:
        kwargs = {"model": robot_model(Config()), **kwargs}
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        cls(**kwargs)


def test_a_behaviour_without_decisions_keeps_the_default_hooks():
    beh = make_behaviour("wander", _context())
    assert beh.awaiting_decision() is False
    assert beh.announced_goals() == (None, None)
    assert beh.status_detail() == {}
    beh.on_goal(
        PolicyGoal(
            robot="r2", episode=0, decision=1, candidate=0, x=0.0, y=0.0, yaw=None, hold_s=0.0
        )
    )
    beh.decision_timed_out()
    beh.close()
    assert beh.step(Observation(0.1, None, None)) == (0.0, 0.0)


def test_waypoints_take_this_robots_list_and_report_it_as_the_route():
    beh = make_behaviour("waypoints", _context())
    assert isinstance(beh, Waypoints)
    assert beh.queue == [(3.0, 4.0, 0.0, 1.0)]
    assert beh.status_detail()["route"]["waypoints"] == 1


def test_policy_takes_the_episode_team_and_publisher_from_the_context():
    sent: list[PolicyObs] = []
    team = Team()
    beh = make_behaviour("policy", _context(episode=3, team=team, publish_obs=sent.append))
    assert isinstance(beh, Policy)
    assert (beh.episode, beh.name, beh.team, beh.publish) == (3, "r2", team, sent.append)
    assert beh.mates_order == ["r1"]
    assert beh.decision_timeout_s == Config().agent.policy.decision_timeout_s


def test_wander_seed_comes_from_the_context():
    a = make_behaviour("wander", _context())
    b = Wander(cfg=Config().agent.wander, model=robot_model(Config()), seed=7)
    assert isinstance(a, Wander)
    assert a.rng.normal() == b.rng.normal()


def test_teleop_forwards_a_fresh_command_and_stops_on_a_stale_one():
    beh = make_behaviour("teleop", _context())
    cmd = CmdVel(robot="r2", stamp=0.0, tick=0, v=0.4, w=-0.2, episode=0, radio_sent={})
    assert beh.step(Observation(1.0, None, None, cmd)) == (0.4, -0.2)
    assert beh.step(Observation(1.4, None, None, cmd)) == (0.4, -0.2)
    assert beh.step(Observation(1.6, None, None, cmd)) == (0.0, 0.0)
