"""The PettingZoo env over real processes: PettingZoo's own API test, spaces, the lockstep hold.

A real world server and two robot agents (KISS-ICP, mapping, navigation, the ``policy``
behaviour) in a 12 x 12 m lockstep world. The mapper's range is cut to 3 m so that the team
needs several macro actions to cover the world.
"""

from __future__ import annotations

import time

import pytest
from pettingzoo.test import parallel_api_test

from robot_agent.behaviours.policy import REASONS
from tests.integration.conftest import REPO, group_alive
from usar_swarm.apps.policy import UsarParallelEnv, macro_reward

pytestmark = pytest.mark.integration


def _env(tmp_path) -> UsarParallelEnv:
    return UsarParallelEnv(
        REPO / "configs" / "policy_12x12.yaml",
        overrides={
            "run.out_dir": str(tmp_path),
            "agent.mapping.max_range_m": 3.0,
            "agent.mapping.no_return_range_m": 3.0,
        },
        max_episode_s=60.0,
    )


def test_parallel_api_test_and_macro_actions_against_real_processes(tmp_path) -> None:
    env = _env(tmp_path)
    pgids: list[int] = []
    try:
        parallel_api_test(env, num_cycles=3)
        resets = [env.reset_wall_s]

        # A fresh episode: every robot asks first ("start"), observations lie in the spaces
        obs, infos = env.reset(seed=11)
        resets.append(env.reset_wall_s)
        pgids = [c.proc.pid for c in env.handle.children] if env.handle is not None else []
        assert set(obs) == set(env.possible_agents) == {"r1", "r2"}
        for a in env.agents:
            assert env.observation_space(a).contains(obs[a]), a
            assert infos[a]["reason"] == "start" and infos[a]["decision_due"]
            assert obs[a]["action_mask"].sum() == infos[a]["n_candidates"] > 0

        # Lockstep: with every robot waiting for its goal the world does not run on
        t_sim = env.client.sim_time
        time.sleep(3.0)
        assert env.client.sim_time == t_sim

        # Macro actions: some robot is due again, with a real reason and its reward terms
        seen: set[str] = set()
        for _ in range(4):
            obs, rew, term, trunc, infos = env.step({a: 0 for a in env.agents})
            due = [a for a in infos if infos[a]["decision_due"] and not infos[a]["stale"]]
            assert due or any(term.values()) or any(trunc.values())
            for a in due:
                assert infos[a]["reason"] in REASONS
                assert rew[a] == pytest.approx(
                    macro_reward(infos[a]["reward_terms"], env.weights)
                    + (env.weights.completion if term[a] else 0.0)
                )
                seen.add(infos[a]["reason"])
                assert env.observation_space(a).contains(obs[a])
            if not env.agents:
                break
        assert seen & {"reached", "unreachable", "timeout", "teammate_detected", "idle"}
        assert env.client.sim_time > t_sim
        print(f"reset wall s: {[round(r, 2) for r in resets]}, relaunches {env.relaunches}")
    finally:
        env.close()
    assert pgids and not any(group_alive(p) for p in pgids)
