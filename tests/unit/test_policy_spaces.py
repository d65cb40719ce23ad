"""Client side of the policy interface without processes: spaces, conversion, rewards, codec."""

from __future__ import annotations

import numpy as np
import pytest

from usar_swarm.apps.policy import RewardWeights, macro_reward, observation_space, to_observation
from usar_swarm.apps.policy.spaces import TEAMMATE_FIELDS, lattice_shape
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.messages import PolicyGoal, PolicyObs


def _request(k: int = 4, n: int = 2) -> PolicyObs:
    cands = np.zeros((k, 4), np.float32)
    cands[:n] = [[1.0, 2.0, 5.0, 3.0], [-1.0, 0.5, 2.0, 1.5]][:n]
    return PolicyObs(
        robot="r1", stamp=12.5, episode=1, decision=7, reason="reached", pose=[0.5, -1.0, 0.3],
        cell_m=1.0, origin=[-6.0, -6.0], channels=np.full((4, 12, 12), 255, np.uint8),
        teammate_detected=True,
        teammates=[{"robot": "r2", "known": True, "pose": [1.0, 1.0, 0.0], "goal": [2.0, 2.0],
                    "prev_goal": None, "age_s": 0.4, "detected": True},
                   {"robot": "r3", "known": False, "pose": None, "goal": None,
                    "prev_goal": None, "age_s": None, "detected": False}],
        explored_m2=40.0, candidates=cands, n_candidates=n,
        reward={"new_m2": 3.0, "reobserved_m2": 10.0, "interaction_s": 1.5}, done=False,
    )  # fmt: skip


def test_a_request_round_trips_and_fits_the_space():
    drops = DropCounter()
    msg = decode(encode(_request()), PolicyObs, drops)
    assert msg is not None and drops.total == 0
    space = observation_space(shape=lattice_shape((12.0, 12.0), 1.0), k=4, teammates=2)
    obs = to_observation(msg, k=4)
    assert space.contains(obs)
    assert obs["action_mask"].tolist() == [1, 1, 0, 0]
    assert obs["map"].max() == pytest.approx(1.0)
    mates = dict(zip(TEAMMATE_FIELDS, obs["teammates"][0], strict=True))
    assert mates["known"] == 1 and mates["goal_x"] == 2 and mates["prev_known"] == 0
    assert not obs["teammates"][1].any()


def test_a_wrong_goal_is_counted_and_dropped():
    drops = DropCounter()
    bad = encode(
        PolicyGoal(
            robot="r1", episode=0, decision=1, candidate=0, x=0.0, y=0.0, yaw=None, hold_s=0.0
        )
    ).replace(b"hold_s", b"hold_x")
    assert decode(bad, PolicyGoal, drops) is None and drops.as_dict() == {"malformed": 1}
    assert decode(encode(_request()), PolicyGoal, drops) is None and drops.counts["type"] == 1


def test_lattice_shape_matches_the_agent_side():
    from robot_agent.policy_obs import Lattice

    for size, cell in (((20.0, 20.0), 1.0), ((12.5, 7.0), 0.5), ((30.0, 20.0), 0.1)):
        assert lattice_shape(size, cell) == Lattice.for_world(size, cell).shape


def test_macro_reward_weights_the_terms():
    w = RewardWeights(explored=2.0, reobserved=0.1, interaction=3.0)
    terms = {"new_m2": 3.0, "reobserved_m2": 10.0, "interaction_s": 1.5, "min_teammate_m": None}
    assert macro_reward(terms, w) == pytest.approx(6.0 - 1.0 - 4.5)
    assert macro_reward({}, w) == 0.0


def test_the_victims_channel_and_ingredient_reach_the_client():
    req = _request()
    req.channels = np.zeros((5, 12, 12), np.uint8)
    req.channels[4, 3, 4] = 255
    req.reward = {**req.reward, "victims_found": 2}
    drops = DropCounter()
    msg = decode(encode(req), PolicyObs, drops)
    assert msg is not None and drops.total == 0
    space = observation_space(shape=(12, 12), k=4, teammates=2, channels=5)
    obs = to_observation(msg, k=4)
    assert space.contains(obs) and obs["map"][4, 3, 4] == 1.0
    assert not observation_space(shape=(12, 12), k=4, teammates=2).contains(obs)
    w = RewardWeights(victims=20.0)
    base = macro_reward({k: v for k, v in msg.reward.items() if k != "victims_found"}, w)
    assert macro_reward(msg.reward, w) == pytest.approx(base + 40.0)
    # Neither three nor six channels pass validation
    for bad in (3, 6):
        req.channels = np.zeros((bad, 12, 12), np.uint8)
        assert decode(encode(req), PolicyObs, drops) is None
    assert drops.counts["shape"] == 2
