"""The ``policy`` behaviour: an external policy (MADE-Net or any other) picks the goals.

MADE-Net's robots act in macro actions: a robot picks one of K goal candidates (clustered
frontiers), drives there, and decides again when the macro action ends. This behaviour is
the robot's side of that loop (the protocol is docs/policy.md):

1. When a macro action ends (``reached``, ``unreachable``, ``timeout``, ``teammate_detected``,
   ``idle`` after a hold) and once at the start of an episode (``start``), it publishes a
   :class:`~usar_swarm.base.messages.PolicyObs` decision request and holds still.
2. A :class:`~usar_swarm.base.messages.PolicyGoal` answering that request (same episode and
   decision id) starts the next macro action; an answer to any other request is stale and is
   counted and dropped.
3. In lockstep the agent does not answer the world's tick while a request is pending (see
   ``Agent._await_decision``), so the simulation waits for the policy; after
   ``policy.decision_timeout_s`` it asks again (counted as ``decision_timeouts``).

Candidates, the team map and the teammates' beacons come from the frontier explorer stack
this class inherits from :class:`~robot_agent.behaviours.explore.Explore` (its merge of own and
team map, its frontier clusters, utilities and blacklist); driving is the ``NavDriver``'s.
All per-episode state lives in the instance: an episode reset builds a fresh one.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from robot_agent.behaviours.base import BehaviourContext, Observation
from robot_agent.behaviours.explore import Explore
from robot_agent.behaviours.team import Teammate, TeamView, teammate_claims
from robot_agent.frontiers import Goal
from robot_agent.mapping.grid import UNKNOWN
from robot_agent.nav.navigator import Outcome
from robot_agent.policy_obs import (
    Lattice,
    MacroProgress,
    coarse_index,
    observation_channels,
    rank_candidates,
)
from usar_swarm.base.config.explore import ExploreConfig
from usar_swarm.base.config.models import RobotModelConfig
from usar_swarm.base.config.nav import NavConfig
from usar_swarm.base.config.policy import PolicyConfig
from usar_swarm.base.messages import PolicyGoal, PolicyObs

REASONS = ("start", "reached", "unreachable", "timeout", "teammate_detected", "idle")
POINT = -1  # PolicyGoal.candidate: drive to (x, y[, yaw])
HOLD = -2  # PolicyGoal.candidate: hold still for max(hold_s, policy.idle_hold_s), then "idle"


class Policy(Explore):
    """Macro actions chosen by an external policy over ``usar/<w>/robot/<r>/{obs,goal}``."""

    # No frontier searches to take the grid at: the navigator keeps nav.grid_period_s
    searches_frontiers = False

    def __init__(
        self,
        *,
        nav_cfg: NavConfig,
        model: RobotModelConfig,
        explore_cfg: ExploreConfig | None = None,
        policy_cfg: PolicyConfig | None = None,
        team: TeamView | None = None,
        robot: str = "",
        team_names: Sequence[str] = (),
        world_size: tuple[float, float] = (20.0, 20.0),
        publish: Callable[[PolicyObs], None] | None = None,
        episode: int = 0,
        victims: Callable[[], Sequence[tuple[float, float]]] | None = None,
    ) -> None:
        super().__init__(
            nav_cfg=nav_cfg, model=model, explore_cfg=explore_cfg, team=team, robot=robot or None
        )
        self.pcfg = policy_cfg or PolicyConfig()
        self.name = robot
        self.mates_order = [n for n in team_names if n != robot]
        self.world_size = (float(world_size[0]), float(world_size[1]))
        self.publish = publish
        self.episode = episode
        self.victims = victims  # the victims the robot's team knows (map frame)
        self._victims_known = 0  # how many at the previous decision
        self.decision = 0  # id of the latest request
        self.awaiting = False
        self.reasons: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()  # stale_goals, invalid_goals, decision_timeouts
        self.now = 0.0
        self.last_request: PolicyObs | None = None
        self._obs: Observation | None = None
        self._candidates: list[Goal] = []
        self._reason = "start"
        self._asked_at = 0.0
        self._macro_since: float | None = None  # a macro action is running since then
        self._idle_until: float | None = None
        self._detected: set[str] = set()
        self._goal_seq = 0
        self._progress: MacroProgress | None = None
        self._index_key: tuple | None = None
        self._index: np.ndarray | None = None
        self._lattice: Lattice | None = None

    @classmethod
    def from_context(cls, ctx: BehaviourContext) -> Policy:
        cfg = ctx.config
        return cls(
            nav_cfg=cfg.agent.nav,
            model=ctx.model,
            explore_cfg=cfg.agent.explore,
            policy_cfg=cfg.agent.policy,
            team=ctx.team,
            robot=ctx.robot,
            team_names=cfg.robots.robot_names(),
            world_size=cfg.world.size_m,
            publish=ctx.publish_obs,
            episode=ctx.episode,
            victims=ctx.victims,
        )

    # ------------------------------------------------------------------ what the agent calls

    @property
    def decision_timeout_s(self) -> float:
        return self.pcfg.decision_timeout_s

    def awaiting_decision(self) -> bool:
        """A request is out and unanswered: in lockstep the agent holds the tick's answer."""
        return self.awaiting

    def decision_timed_out(self) -> None:
        """No goal within the decision timeout: keep holding still and ask again."""
        self.counts["decision_timeouts"] += 1
        if self._obs is not None:
            self._request(self._obs, self._reason)

    def on_goal(self, msg: PolicyGoal) -> None:
        """A policy's answer: start the macro action it names (or drop it as stale)."""
        if (
            msg.robot != self.name
            or msg.episode != self.episode
            or msg.decision != self.decision
            or not self.awaiting
        ):
            self.counts["stale_goals"] += 1
            return
        self.awaiting = False
        goal = self._goal_of(msg)
        if goal is None:  # HOLD, or no such candidate: hold still, then ask again
            self.counts["holds" if msg.candidate == HOLD else "invalid_goals"] += 1
            self._idle_until = self.now + max(self.pcfg.idle_hold_s, msg.hold_s)
            self._macro_since = self.now
            return
        if self.goal is not None:
            self.prev_goal = self.goal
        self.goal = goal
        self.goals_issued += 1
        yaw = None if msg.yaw is None or not math.isfinite(msg.yaw) else float(msg.yaw)
        self._nav_id = self.driver.navigator.set_goal(
            goal.xy[0], goal.xy[1], yaw, hold_s=max(0.0, msg.hold_s), now=self.now
        )
        self._nav_goal[self._nav_id] = goal
        self._macro_since = self.now
        self._goal_since = self.now

    def status_detail(self) -> dict[str, Any]:
        detail = super().status_detail()
        detail["policy"] = {
            "episode": self.episode,
            "decisions": self.decision,
            "awaiting": self.awaiting,
            "reasons": dict(self.reasons),
            **{
                k: self.counts.get(k, 0)
                for k in ("stale_goals", "invalid_goals", "holds", "decision_timeouts")
            },
        }
        return detail

    # ------------------------------------------------------------------ the tick

    def step(self, obs: Observation) -> tuple[float, float]:
        per = obs.perception
        self.now = obs.now
        if per is None or per.grid is None:
            return 0.0, 0.0
        self._obs = obs
        grid = per.grid
        pose = per.pose
        xy = (float(pose[0, 3]), float(pose[1, 3]))
        if self._progress is None:
            self._progress = MacroProgress(
                resolution=grid.resolution, interaction_radius_m=self.pcfg.teammate_radius_m
            )

        # Bookkeeping of the running macro action: map changes, path, teammates
        mates = self._heard(obs.now, self.pcfg.teammate_fresh_s)
        dist = {n: float(np.hypot(m.pose[0] - xy[0], m.pose[1] - xy[1])) for n, m in mates.items()}
        self._progress.update(obs.now, _log_odds(grid), xy, list(dist.values()))

        # Did the macro action end? (the first tick of an episode asks at once)
        if self.decision == 0 and not self.awaiting:
            ended: str | None = "start"
        else:
            ended = self._macro_end(obs.now, dist)
        if ended is not None:
            self._request(obs, ended)
        elif self.awaiting and obs.now - self._asked_at >= self.pcfg.decision_timeout_s:
            self.decision_timed_out()  # fast / realtime: sim seconds without an answer

        if self.awaiting or self._idle_until is not None:
            return 0.0, 0.0
        return self.driver.step(obs)

    def _macro_end(self, now: float, dist: Mapping[str, float]) -> str | None:
        """The reason the running macro action ends now, or None."""
        nav = self.driver.navigator
        ended: str | None = None
        # Navigator outcomes of our goal
        for result in self.driver.results:
            goal = self._nav_goal.pop(result.goal_id, None)
            outcome = Outcome(result.outcome).value
            self.outcomes[outcome] += 1
            if goal is None or result.goal_id != self._nav_id or outcome == "preempted":
                continue
            self.explorer.report_outcome(goal, outcome, now=now)
            ended = "reached" if outcome == "reached" else "unreachable"
            self._nav_id = None
        self.driver.results.clear()

        # Teammates newly in detection range (MADE-Net ends the macro action on a detection)
        detected = {n for n, d in dist.items() if d <= self.pcfg.teammate_radius_m}
        new = detected - self._detected
        self._detected = detected
        running = self._macro_since is not None and not self.awaiting
        if ended is not None or not running:
            return ended
        assert self._macro_since is not None
        if self._idle_until is not None:
            if now >= self._idle_until:
                self._idle_until = None
                return "idle"
            return None
        age = now - self._macro_since
        if new and age >= self.pcfg.min_macro_s:
            self._cancel(now, outcome=None)
            return "teammate_detected"

        # A goal taking far longer than its path should
        if self.goal is not None and nav.active:
            limit = self.pcfg.macro_timeout_s + self.pcfg.macro_timeout_per_m * self.goal.cost_m
            if age > limit:
                self._cancel(now, outcome="aborted")
                return "timeout"
        if self._nav_id is None and not nav.active and self._idle_until is None:
            return "idle"  # nothing running (e.g. the navigator dropped the goal)
        return None

    def _cancel(self, now: float, *, outcome: str | None) -> None:
        """Stop the navigator's goal; its own result will be ignored."""
        if self._nav_id is not None:
            goal = self._nav_goal.pop(self._nav_id, None)
            if goal is not None and outcome is not None:
                self.explorer.report_outcome(goal, outcome, now=now)  # type: ignore[arg-type]
        self._nav_id = None
        self.driver.navigator.cancel(now=now)

    # ------------------------------------------------------------------ the request

    def _request(self, obs: Observation, reason: str) -> None:
        """Build and publish a decision request; hold still until it is answered."""
        per = obs.perception
        assert per is not None and per.grid is not None and self._progress is not None
        grid = per.grid
        now = obs.now
        pose = per.pose
        xy = (float(pose[0, 3]), float(pose[1, 3]))
        yaw = float(np.arctan2(pose[1, 0], pose[0, 0]))

        # Candidates: the K best clustered frontiers on the merged own + team map
        state, trav = self._merged(grid)
        rows, self._candidates = self._rank(now, xy, state, trav, grid)

        # Channels on the fixed world lattice
        lattice, index = self._geometry(grid)
        heard = self._heard(now, math.inf)
        robots = [xy] + [m.pose[:2] for m in heard.values()]
        known = list(self.victims()) if self.victims is not None else []
        channels = observation_channels(
            state, lattice=lattice, index=index, robots_xy=robots,
            candidates_xy=rows[: len(self._candidates), :2],
            victims_xy=known if self.pcfg.victims_channel else None,
        )  # fmt: skip

        # Reward ingredients of the macro action that ended; the next one starts now
        own_known = grid.state() != UNKNOWN
        team_known = state != UNKNOWN
        reward = self._progress.take(now, own_known, team_known)
        reward["victims_found"] = max(0, len(known) - self._victims_known)
        self._victims_known = len(known)
        self._progress.start(now, team_known, xy)

        self.decision += 1
        self.awaiting = True
        self._reason = reason
        self._asked_at = now
        self._macro_since = None
        self._idle_until = None
        self.reasons[reason] += 1
        msg = PolicyObs(
            robot=self.name,
            stamp=now,
            episode=self.episode,
            decision=self.decision,
            reason=reason,
            pose=[round(xy[0], 4), round(xy[1], 4), round(yaw, 5)],
            cell_m=lattice.cell_m,
            origin=list(lattice.origin),
            channels=channels,
            teammate_detected=bool(self._detected),
            teammates=self._teammate_packets(now, heard),
            explored_m2=round(float(team_known.sum()) * grid.resolution**2, 3),
            candidates=rows,
            n_candidates=len(self._candidates),
            reward=reward,
            done=bool(self.explorer.done),
        )
        self.last_request = msg
        if self.publish is not None:
            self.publish(msg)

    def _rank(
        self, now: float, xy: tuple[float, float], state: np.ndarray, trav: np.ndarray, grid: Any
    ) -> tuple[np.ndarray, list[Goal]]:
        """Candidate rows and their goals, from the explorer's clusters and utilities."""
        k = self.pcfg.candidates
        mates = self._fresh_teammates(now)
        self._match_navigator(grid.resolution)
        self.explorer.select(
            now, xy, state, trav,
            teammate_goals=teammate_claims(mates),
            teammate_poses=[m.pose[:2] for m in mates],
            origin=grid.origin, resolution=grid.resolution,
        )  # fmt: skip
        fs = self.explorer.frontiers
        if fs is None or len(fs) == 0:
            return np.zeros((k, 4), np.float32), []
        # Eligible as the explorer sees it: reachable, fresh first, blacklisted as last resort
        blacklisted, abandoned = self.explorer.blacklist_masks(fs.goal_xy, now)
        eligible = fs.reachable & ~blacklisted & ~abandoned
        if not eligible.any():
            eligible = fs.reachable & ~abandoned
        rows, order = rank_candidates(
            fs.goal_xy, fs.gain_m2, fs.cost_m, self.explorer.utility, eligible, k
        )
        goals = []
        for i in order:
            self._goal_seq += 1
            goals.append(Goal(
                id=self._goal_seq,
                xy=(float(fs.goal_xy[i, 0]), float(fs.goal_xy[i, 1])),
                frontier_xy=(float(fs.frontier_xy[i, 0]), float(fs.frontier_xy[i, 1])),
                utility=float(self.explorer.utility[i]),
                gain_m2=float(fs.gain_m2[i]),
                cost_m=float(fs.cost_m[i]),
                size_cells=int(fs.size[i]),
                issued_at=now,
            ))  # fmt: skip
        return rows, goals

    def _goal_of(self, msg: PolicyGoal) -> Goal | None:
        """The goal a PolicyGoal names: a candidate row, or a point; None when invalid."""
        if 0 <= msg.candidate < len(self._candidates):
            return self._candidates[msg.candidate]
        if msg.candidate != POINT or not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            return None
        self._goal_seq += 1
        here = self.last_request.pose[:2] if self.last_request is not None else [0.0, 0.0]
        return Goal(
            id=self._goal_seq, xy=(float(msg.x), float(msg.y)),
            frontier_xy=(float(msg.x), float(msg.y)), utility=0.0, gain_m2=0.0,
            cost_m=float(np.hypot(msg.x - here[0], msg.y - here[1])), size_cells=0,
            issued_at=self.now,
        )  # fmt: skip

    def _geometry(self, grid: Any) -> tuple[Lattice, np.ndarray]:
        """The observation lattice and the map-to-lattice index, cached per map geometry."""
        key = (grid.state().shape, tuple(grid.origin), grid.resolution)
        if key != self._index_key or self._lattice is None or self._index is None:
            cell = self.pcfg.cell_m or grid.resolution
            self._lattice = Lattice.for_world(self.world_size, cell)
            self._index = coarse_index(
                self._lattice, src_shape=key[0], src_origin=key[1], src_resolution=key[2]
            )
            self._index_key = key
        return self._lattice, self._index

    def _heard(self, now: float, max_age_s: float) -> dict[str, Teammate]:
        """Teammates whose last beacon is at most ``max_age_s`` old, by name."""
        if self.team is None:
            return {}
        return {n: m for n, m in self.team.teammates().items() if now - m.stamp <= max_age_s}

    def _teammate_packets(self, now: float, heard: Mapping[str, Teammate]) -> list[dict]:
        """MADE-Net's last known teammate packet, one entry per teammate in team order."""
        out = []
        for name in self.mates_order:
            m = heard.get(name)
            out.append({
                "robot": name,
                "known": m is not None,
                "aligned": self.team is not None and self.team.aligned(name),
                "pose": None if m is None else [round(float(v), 4) for v in m.pose],
                "goal": None if m is None or m.goal is None else [float(v) for v in m.goal],
                "prev_goal": None if m is None or m.prev_goal is None
                else [float(v) for v in m.prev_goal],
                "age_s": None if m is None else round(now - m.stamp, 3),
                "detected": name in self._detected,
            })  # fmt: skip
        return out


def _log_odds(grid: Any) -> np.ndarray:
    """The grid's log-odds: re-observation is read from their changes."""
    return np.asarray(grid.log_odds)
