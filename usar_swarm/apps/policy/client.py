"""A Zenoh client of one world's policy protocol (docs/policy.md): requests in, goals out.

It keeps, behind one lock, what a policy loop waits on: the decision requests not yet
consumed, the sim time (``clock``), the last command each robot answered (in lockstep a robot
that answered tick *k* without a request will not ask at *k*), the world's stats and, as the
robot-side coverage estimate, every robot's latest ``local_map``. Waiters block on one
condition variable that every update notifies.
"""

from __future__ import annotations

import contextlib
import threading
from collections import deque
from collections.abc import Sequence

import numpy as np
import zenoh

from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode, decode_strict, encode
from usar_swarm.base.credentials import Login
from usar_swarm.base.messages import (
    Clock,
    CmdVel,
    Control,
    LocalMap,
    PolicyGoal,
    PolicyObs,
    WorldStats,
    unpack_layer,
)
from usar_swarm.base.transport import connect_to, guard, reliable


class PolicyClient:
    """Attach to world ``world`` through the router at ``endpoint``, logged in as ``login``
    (``policy`` may send goals; ``control`` may also reset) when the run takes logins."""

    def __init__(
        self, endpoint: str, world: str, robots: Sequence[str], *, login: Login | None = None
    ) -> None:
        self.world = world
        self.robots = list(robots)
        self.session = connect_to(endpoint, login)
        self.drops = DropCounter(label="policy client")
        self.cond = threading.Condition()
        self.requests: deque[PolicyObs] = deque()
        self.sim_time = 0.0
        self.episode_clock = 0
        self.last_cmd: dict[str, float] = {}
        self.stats: WorldStats | None = None
        self.maps: dict[str, LocalMap] = {}
        self._pub_goal = {r: reliable(self.session, keys.policy_goal(world, r)) for r in robots}
        subscribe = [
            (keys.robot_any(world, "obs"), "obs", self._on_obs),
            (keys.robot_any(world, "cmd_vel"), "cmd_vel", self._on_cmd),
            (keys.robot_any(world, "map"), "map", self._on_map),
            (keys.clock(world), "clock", self._on_clock),
            (keys.metrics(world), "stats", self._on_stats),
        ]
        self._subs = [
            self.session.declare_subscriber(key, guard(name, handler, self.drops))
            for key, name, handler in subscribe
        ]

    # ------------------------------------------------------------------ callbacks

    def _on_obs(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), PolicyObs, self.drops, key=str(sample.key_expr))
        if msg is not None and msg.robot == keys.robot_name_of(str(sample.key_expr)):
            with self.cond:
                self.requests.append(msg)
                self.cond.notify_all()

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), CmdVel, self.drops, key=str(sample.key_expr))
        if msg is not None:
            with self.cond:
                self.last_cmd[msg.robot] = max(self.last_cmd.get(msg.robot, 0.0), msg.stamp)
                self.cond.notify_all()

    def _on_map(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), LocalMap, self.drops, key=str(sample.key_expr))
        if msg is not None:
            with self.cond:
                self.maps[msg.robot] = msg

    def _on_clock(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Clock, self.drops, key=str(sample.key_expr))
        if msg is not None:
            with self.cond:
                self.sim_time = msg.stamp
                self.episode_clock = msg.episode
                self.cond.notify_all()

    def _on_stats(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), WorldStats, self.drops, key=str(sample.key_expr))
        if msg is not None:
            with self.cond:
                self.stats = msg
                self.cond.notify_all()

    # ------------------------------------------------------------------ requests

    def send_goal(self, goal: PolicyGoal) -> None:
        self._pub_goal[goal.robot].put(encode(goal))

    def reset(self, seed: int | None, *, timeout_s: float = 60.0) -> Control | None:
        """Ask the world for a new episode (``usar/<w>/ctl/reset``); None when nothing answers
        (a world server without the reset queryable)."""
        payload = encode(Control(command="reset", args={"seed": seed}))
        for reply in self.session.get(
            keys.ctl(self.world, "reset"), payload=payload, timeout=timeout_s
        ):
            if reply.ok is not None:
                return decode_strict(reply.ok.payload.to_bytes(), Control)
        return None

    def forget(self) -> None:
        """Drop what belongs to the last episode (queued requests, maps, commands)."""
        with self.cond:
            self.requests.clear()
            self.maps.clear()
            self.last_cmd.clear()
            self.sim_time = 0.0

    # ------------------------------------------------------------------ coverage

    def world_coverage(self) -> float | None:
        """The world's own coverage figure, once its stats carry one."""
        stats = self.stats
        value = stats.coverage if stats is not None else None
        return None if value is None else float(value)

    def known_area_m2(self, size_m: tuple[float, float]) -> float:
        """Area inside the world that any robot's published map knows (robot-side estimate)."""
        with self.cond:
            maps = list(self.maps.values())
        if not maps:
            return 0.0
        res = min(m.resolution for m in maps)
        w, h = size_m
        shape = (int(round(h / res)), int(round(w / res)))
        known = np.zeros(shape, dtype=bool)
        for m in maps:
            try:
                state = unpack_layer(m.state, m.shape)
            except Exception:  # a corrupt layer: counted, skipped
                self.drops.add("malformed")
                continue
            # World-lattice cell of every map cell centre (nearest)
            xs = m.origin[0] + (np.arange(state.shape[1]) + 0.5) * m.resolution
            ys = m.origin[1] + (np.arange(state.shape[0]) + 0.5) * m.resolution
            cols = np.floor((xs + w / 2) / res).astype(np.int64)
            rows = np.floor((ys + h / 2) / res).astype(np.int64)
            ok_c, ok_r = (cols >= 0) & (cols < shape[1]), (rows >= 0) & (rows < shape[0])
            sub = state[np.ix_(ok_r, ok_c)] != -1
            view = known[np.ix_(rows[ok_r], cols[ok_c])]
            known[np.ix_(rows[ok_r], cols[ok_c])] = view | sub
        return float(known.sum()) * res * res

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        with contextlib.suppress(Exception):
            self.session.close()
