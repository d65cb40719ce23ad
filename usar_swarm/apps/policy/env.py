"""A PettingZoo ``ParallelEnv`` over a real usar-swarm world (robots with behaviour ``policy``).

Asynchronous macro actions in a synchronous API (the convention, also in docs/policy.md):

- An agent is *due* when its robot has an unanswered decision request. ``step(actions)``
  sends a goal to every due agent that has an action, then returns as soon as at least one
  agent is due again (or the episode ends). Robots whose macro action is still running keep
  it: actions for agents that are not due are ignored, and ``infos[a]["decision_due"]`` says
  whose action will be used next.
- Every live agent gets an observation each step: its latest request (``infos[a]["stale"]``
  is true when it is an old one). Rewards arrive with a request (the macro action that just
  ended, MADE-Net's reward from its ingredients) and are 0 for the others; the completion
  bonus goes to all agents on termination.
- Requests from one control tick are returned together: after the first one the env waits
  until every robot has either asked at that tick or answered it with a command.
- Termination: the team's coverage reaches ``coverage_target``; truncation: ``max_episode_s``
  of sim time. Both end the episode for every agent at once.

``reset`` launches the world on the first call (``usar_swarm.apps.launcher.launch``, lockstep
recommended), later asks the running world for a new episode over ``usar/<w>/ctl/reset``.
A world without that queryable is relaunched instead (``relaunch_fallback``, counted in
``self.relaunches``): slower, same observable behaviour. With ``connect=`` the env attaches
to a world someone else launched and never starts processes.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Any

import numpy as np

from usar_swarm.apps.policy.spaces import RL_EXTRA_HINT

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:
    raise ImportError(f"usar_swarm.apps.policy.env: {RL_EXTRA_HINT} ({exc})") from exc

from usar_swarm.apps.launcher import RunHandle, launch
from usar_swarm.apps.policy.client import PolicyClient
from usar_swarm.apps.policy.rewards import RewardWeights, macro_reward
from usar_swarm.apps.policy.spaces import lattice_shape, observation_space, to_observation
from usar_swarm.apps.watcher import RunWatcher
from usar_swarm.base.config import Config, load_config
from usar_swarm.base.credentials import read_login
from usar_swarm.base.messages import PolicyGoal, PolicyObs

HOLD = -2  # PolicyGoal.candidate: hold still (robot_agent.behaviours.policy.HOLD)


class UsarParallelEnv(ParallelEnv):
    """Multi-robot exploration with an external policy; one agent per robot."""

    metadata = {"name": "usar_swarm_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        config: Config | str | Path,
        *,
        overrides: dict[str, Any] | None = None,
        connect: str | None = None,
        credentials: str | Path | None = None,
        world: str | None = None,
        rewards: RewardWeights | None = None,
        coverage_target: float = 0.95,
        max_episode_s: float = 300.0,
        reachable_area_m2: float | None = None,
        hold_s: float = 0.0,
        batch_wait_s: float = 1.0,
        step_timeout_s: float = 180.0,
        start_timeout_s: float = 180.0,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(config, Config):
            if overrides:
                raise ValueError("overrides apply to a config file; change the Config itself")
            cfg = config.model_copy(deep=True)
        else:
            cfg = load_config(config, overrides=overrides)
        cfg.agent.behaviour = "policy"
        if connect is None:  # our own world: the env decides when an episode ends
            cfg.run.until_coverage = None
            cfg.run.stop_when_done = False
            cfg.run.duration_s = max_episode_s + 60.0
        self.cfg = cfg
        self.world = world or cfg.run.world_name
        self.connect = connect
        # The control login for an attached world that takes logins (zenoh.security auth)
        self.login = read_login(Path(credentials)) if credentials is not None else None
        self.weights = rewards or RewardWeights()
        self.coverage_target = coverage_target
        self.max_episode_s = max_episode_s
        self.hold_s = hold_s
        self.batch_wait_s = batch_wait_s
        self.step_timeout_s = step_timeout_s
        self.start_timeout_s = start_timeout_s
        self.render_mode = render_mode
        size = (float(cfg.world.size_m[0]), float(cfg.world.size_m[1]))
        self.size_m = size
        density = cfg.world.obstacles.density
        self.reference_area_m2 = reachable_area_m2 or size[0] * size[1] * (1.0 - density)

        self.possible_agents = list(cfg.robots.robot_names())
        self.agents: list[str] = []
        self.k = cfg.agent.policy.candidates
        cell = cfg.agent.policy.cell_m or cfg.agent.mapping.resolution_m
        self.map_shape = lattice_shape(size, cell)
        obs_space = observation_space(
            shape=self.map_shape,
            k=self.k,
            teammates=len(self.possible_agents) - 1,
            channels=5 if cfg.agent.policy.victims_channel else 4,
        )
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces: dict[str, spaces.Discrete] = {
            a: spaces.Discrete(self.k) for a in self.possible_agents
        }

        self.client: PolicyClient | None = None
        self.watch: RunWatcher | None = None  # the processes of a world we launched
        self.episode = -1  # the world's episode number
        self.episodes = 0  # resets done by this env
        self.relaunches = 0
        self.seed_value = cfg.run.seed
        self.coverage = 0.0
        self.reset_wall_s = 0.0
        self._latest: dict[str, PolicyObs] = {}
        self._due: dict[str, PolicyObs] = {}

    # ------------------------------------------------------------------ spaces

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    # ------------------------------------------------------------------ episodes

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        t0 = time.monotonic()
        if self.client is None:
            if seed is not None:
                self.seed_value = int(seed)
            self._start()
            expect = None
        else:
            expect = self._reset_world(None if seed is None else int(seed))
        self._collect_start(expect)
        self.agents = self.possible_agents[:]
        self.episodes += 1
        self.coverage = 0.0
        self.reset_wall_s = time.monotonic() - t0
        obs = {a: to_observation(self._latest[a], k=self.k) for a in self.agents}
        return obs, {a: self._info(a) for a in self.agents}

    def _start(self) -> None:
        """First reset: launch our world (or attach to the given one)."""
        if self.connect is not None:
            self.client = PolicyClient(
                self.connect, self.world, self.possible_agents, login=self.login
            )
            return
        cfg = self.cfg.model_copy(deep=True)
        cfg.run.seed = self.seed_value
        self.watch = RunWatcher(launch(cfg), stats=False)
        handle = self.watch.run.handle
        self.client = PolicyClient(
            handle.endpoint, self.world, self.possible_agents, login=handle.login()
        )

    def _reset_world(self, seed: int | None) -> int | None:
        """A new episode in the running world; the episode number to wait for.

        Without a seed the world picks the next one (it may have that world ready)."""
        assert self.client is not None
        # Release robots waiting for a goal: in lockstep the world waits for their answer
        for req in self._due.values():
            self.client.send_goal(
                PolicyGoal(
                    robot=req.robot,
                    episode=req.episode,
                    decision=req.decision,
                    candidate=HOLD,
                    x=0.0,
                    y=0.0,
                    yaw=None,
                    hold_s=0.0,
                )
            )
        self._due.clear()
        reply = self.client.reset(seed, timeout_s=self.start_timeout_s)
        if reply is None:
            if self.connect is not None:
                raise RuntimeError(f"world {self.world!r} does not answer ctl/reset")
            self.seed_value = self.seed_value + 1 if seed is None else seed
            self.relaunch_fallback()
            return None
        if reply.command != "reset_done":
            raise RuntimeError(f"world {self.world!r} rejected the reset: {reply.args}")
        self.client.forget()
        self.seed_value = int(reply.args.get("world_seed", self.seed_value))
        return int(reply.args["episode"])

    def relaunch_fallback(self) -> None:
        """Reset by restarting the processes (for a world server without ctl/reset)."""
        self.relaunches += 1
        self._stop_processes()
        self._start()

    def _collect_start(self, episode: int | None) -> None:
        """Wait until every robot has asked for its first decision of the episode."""
        assert self.client is not None
        self._latest.clear()
        self._due.clear()
        deadline = time.monotonic() + self.start_timeout_s
        while len(self._due) < len(self.possible_agents):
            self._check_alive()
            for msg in self._take(deadline):
                if episode is not None and msg.episode != episode:
                    continue  # a request of the old episode
                self.episode = msg.episode
                self._due[msg.robot] = msg
                self._latest[msg.robot] = msg
            if time.monotonic() > deadline:
                missing = sorted(set(self.possible_agents) - set(self._due))
                raise TimeoutError(f"no first decision request from {missing}")

    # ------------------------------------------------------------------ steps

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        assert self.client is not None, "call reset() first"
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        # Goals for the due agents
        for agent, action in actions.items():
            req = self._due.get(agent)
            if req is None or agent not in self.agents:
                continue
            self.client.send_goal(self._goal(req, action))
            del self._due[agent]

        # Wait for the next decision (or the end of the episode)
        fresh = self._wait_next()
        self.coverage = self._coverage()
        terminated = self.coverage >= self.coverage_target
        truncated = not terminated and self.client.sim_time >= self.max_episode_s

        rewards = {a: 0.0 for a in self.agents}
        for agent, msg in fresh.items():
            rewards[agent] = macro_reward(msg.reward, self.weights)
        if terminated:
            for agent in self.agents:
                rewards[agent] += self.weights.completion
        obs = {a: to_observation(self._latest[a], k=self.k) for a in self.agents}
        infos = {a: self._info(a, fresh=a in fresh) for a in self.agents}
        terms = dict.fromkeys(self.agents, terminated)
        truncs = dict.fromkeys(self.agents, truncated)
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def _wait_next(self) -> dict[str, PolicyObs]:
        """Block until some agent is due (plus the rest of that tick's requests) or the
        episode is over; the requests that arrived, by agent."""
        assert self.client is not None
        fresh: dict[str, PolicyObs] = {}
        deadline = time.monotonic() + self.step_timeout_s
        first: float | None = None
        batch_until = 0.0
        while True:
            self._check_alive()
            for msg in self._take(min(deadline, time.monotonic() + 0.1)):
                if msg.episode != self.episode or msg.robot not in self.agents:
                    continue
                self._due[msg.robot] = self._latest[msg.robot] = fresh[msg.robot] = msg
                if first is None:
                    first = msg.stamp
                    batch_until = time.monotonic() + self.batch_wait_s
            if first is not None and (self._tick_complete(first) or time.monotonic() > batch_until):
                return fresh
            if self._due and first is None:
                return fresh  # unanswered requests from before: those agents are due now
            if self.client.sim_time >= self.max_episode_s or self._coverage() >= (
                self.coverage_target
            ):
                return fresh
            if time.monotonic() > deadline:
                raise TimeoutError(f"no decision request within {self.step_timeout_s} s")

    def _tick_complete(self, stamp: float) -> bool:
        """Every live robot asked at ``stamp`` or answered that tick with a command."""
        assert self.client is not None
        with self.client.cond:
            cmds = dict(self.client.last_cmd)
        return all(
            (a in self._due and self._due[a].stamp >= stamp - 1e-6)
            or cmds.get(a, -1.0) >= stamp - 1e-6
            for a in self.agents
        )

    def _take(self, until: float) -> list[PolicyObs]:
        """Queued requests, waiting until ``until`` (monotonic) for the first one."""
        assert self.client is not None
        with self.client.cond:
            if not self.client.requests:
                self.client.cond.wait(timeout=max(0.0, min(until - time.monotonic(), 0.2)))
            out = list(self.client.requests)
            self.client.requests.clear()
        return out

    def _goal(self, req: PolicyObs, action: Any) -> PolicyGoal:
        """An action as a goal: a candidate index, or a point (x, y[, yaw]) / a dict."""
        hold = self.hold_s
        if isinstance(action, dict):
            hold = float(action.get("hold_s", hold))
            return PolicyGoal(
                robot=req.robot,
                episode=req.episode,
                decision=req.decision,
                candidate=-1,
                x=float(action["x"]),
                y=float(action["y"]),
                yaw=action.get("yaw"),
                hold_s=hold,
            )
        arr = np.asarray(action)
        if arr.ndim == 1 and arr.size in (2, 3):
            yaw = float(arr[2]) if arr.size == 3 else None
            return PolicyGoal(
                robot=req.robot,
                episode=req.episode,
                decision=req.decision,
                candidate=-1,
                x=float(arr[0]),
                y=float(arr[1]),
                yaw=yaw,
                hold_s=hold,
            )
        return PolicyGoal(
            robot=req.robot,
            episode=req.episode,
            decision=req.decision,
            candidate=int(arr),
            x=0.0,
            y=0.0,
            yaw=None,
            hold_s=hold,
        )

    def _coverage(self) -> float:
        """The world's coverage when its stats carry it, else the robot-side estimate."""
        assert self.client is not None
        world = self.client.world_coverage()
        if world is not None:
            return world
        return min(1.0, self.client.known_area_m2(self.size_m) / self.reference_area_m2)

    def _info(self, agent: str, *, fresh: bool = True) -> dict[str, Any]:
        msg = self._latest[agent]
        return {
            "decision_due": agent in self._due,
            "stale": not fresh,
            "reason": msg.reason,
            "decision": msg.decision,
            "stamp": msg.stamp,
            "episode": msg.episode,
            "coverage": self.coverage,
            "reward_terms": msg.reward,
            "n_candidates": msg.n_candidates,
            "done": msg.done,
        }

    @property
    def handle(self) -> RunHandle | None:
        """The launched world and agents (None when attached with ``connect=``)."""
        return self.watch.run.handle if self.watch is not None else None

    def _check_alive(self) -> None:
        """Raise ``ChildExited`` (a RuntimeError) once the world or an agent we launched is
        gone: no decision request would come."""
        if self.watch is not None:
            self.watch.check()

    # ------------------------------------------------------------------ teardown

    def render(self) -> None:
        return None

    def _stop_processes(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.watch is not None:
            with contextlib.suppress(Exception):
                self.watch.close(grace_s=5.0)
            self.watch = None

    def close(self) -> None:
        """Detach, and stop the processes this env launched (their process groups)."""
        self._stop_processes()
        self.agents = []
