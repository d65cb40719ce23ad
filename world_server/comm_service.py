"""The world's side of the communication model: link tables from ground truth, and injection.

At ``comm.rate_hz`` of sim time the service takes every robot's antenna position (ground-truth
base position plus ``comm.antenna_height_m``), ray-tests the pairs the link model asks about for
the walls and obstacles in between, folds in the scenario's active events and publishes the
resulting :class:`~usar_swarm.base.comm.LinkTable` on ``usar/<w>/comm/links``. Agents shape and
check every peer packet against these tables; the world never sees the packets themselves.

Events injected at run time arrive as queries on ``usar/<w>/ctl/inject`` (the reply says
whether the event was accepted); they start at the next evaluation, so within one link-table
period. Every event start and end and every link change goes to the run's event log.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pybullet as p
import zenoh
from pydantic import ValidationError

from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.comm import CAUSES, LinkTable, Scenario, make_link_model, scenario_events
from usar_swarm.base.comm.links import occlusion_matrix
from usar_swarm.base.comm.radio import DROP_CAUSES
from usar_swarm.base.config import Config, ConfigError
from usar_swarm.base.config.models import ScenarioEvent
from usar_swarm.base.eventlog import EventLog
from usar_swarm.base.messages import CommStats, Control, LinkTableMsg
from usar_swarm.base.transport import guard, reliable

FINAL_WAIT_S = 3.0  # wall seconds the summary waits for the agents' final counters
MAX_HITS = 32  # obstacles counted along one line of sight (more is "very blocked" anyway)
STAMP_DIGITS = 6  # sim times are sums of physics steps: round so that 3.0 is 3.0


def count_obstacles(
    client: int,
    starts: np.ndarray,
    ends: np.ndarray,
    *,
    blocking: Callable[[int], bool],
    max_hits: int = MAX_HITS,
) -> np.ndarray:
    """(K,) number of distinct blocking bodies each segment start→end crosses.

    PyBullet reports the k-th of all hits along a ray with ``reportHitNumber=k``; asking
    k = 0, 1, ... until no ray has a k-th hit collects every body crossed. A body is counted
    once however many of its parts or faces the segment passes.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    ends = np.asarray(ends, dtype=float).reshape(-1, 3)
    bodies: list[set[int]] = [set() for _ in range(len(starts))]
    active = np.arange(len(starts))
    for k in range(max_hits):
        if not len(active):
            break
        res = p.rayTestBatch(
            starts[active].tolist(),
            ends[active].tolist(),
            reportHitNumber=k,
            fractionEpsilon=1e-6,
            physicsClientId=client,
        )
        # Keep casting only the rays that still had a k-th hit
        still = []
        for ray, hit in zip(active, res, strict=True):
            if hit[0] < 0:
                continue
            still.append(ray)
            if blocking(int(hit[0])):
                bodies[ray].add(int(hit[0]))
        active = np.asarray(still, dtype=int)
    return np.array([len(b) for b in bodies], dtype=np.int32)


@dataclass
class PairRecord:
    """What the summary reports per unordered pair: time connected and link changes.

    ``down_s`` splits the down time by the table's cause (one per table, so it sums to the
    down time); ``scenario_down_s`` is the time a scenario event held the pair down, whatever
    cause came first.
    """

    connected_s: float = 0.0
    up_events: int = 0
    down_events: int = 0
    down_s: defaultdict[str, float] = field(default_factory=lambda: defaultdict(float))
    scenario_down_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "connected_s": round(self.connected_s, 4),
            "up_events": self.up_events,
            "down_events": self.down_events,
            "down_s_by_cause": {c: round(v, 4) for c, v in sorted(self.down_s.items())},
            "scenario_down_s": round(self.scenario_down_s, 4),
        }


def event_from_args(args: Mapping[str, Any], *, now: float) -> ScenarioEvent:
    """A scenario event from an inject request, starting at ``now`` unless it names a start.

    ``duration_s`` ends it that long after its start, ``until_s`` at that sim time; with
    neither it never ends.
    """
    args = dict(args)
    duration = args.pop("duration_s", None)
    until = args.pop("until_s", None)
    if duration is not None and until is not None:
        raise ValueError("give duration_s or until_s, not both")
    start = args.pop("t_start_s", None)
    start = float(now if start is None else start)
    end = start + float(duration) if duration is not None else until
    for name, value in (("t_start_s", start), ("t_end_s", end)):
        if value is not None and not math.isfinite(float(value)):
            raise ValueError(f"{name} must be finite, got {value}")
    return ScenarioEvent(t_start_s=start, t_end_s=end, **args)


class CommService:
    """Evaluates, publishes and logs the link tables of one world."""

    def __init__(
        self,
        config: Config,
        *,
        session: zenoh.Session,
        client: int,
        classify: Callable[[int], tuple[str, str] | None],
        positions: Callable[[], tuple[list[str], np.ndarray]],
        events: EventLog,
    ) -> None:
        self.cfg = config.comm
        self.world = config.run.world_name
        self.names = config.robots.robot_names()
        self.client = client
        self.positions = positions
        self.events = events
        self.model = make_link_model(self.cfg, seed=config.run.seed + 2000)
        self.scenario = Scenario(
            scenario_events(config.scenario, robots=self.names), robots=self.names
        )
        # Walls, obstacles and terrain block; robots (not world bodies) do not
        self._blocking = lambda body: classify(body) is not None
        self.period = 1.0 / self.cfg.rate_hz
        self.next_t = 0.0
        self.seq = 0
        self.table: LinkTable | None = None
        self.evaluations = 0
        self._closed = False
        self._active: set[int] = set()
        self._pairs = {pair: PairRecord() for pair in self._pair_names()}
        self._lock = threading.Lock()
        self._stats_arrived = threading.Condition(self._lock)
        self._pending: list[tuple[dict[str, Any], float]] = []
        self._last_t = 0.0
        self._agent_stats: dict[str, CommStats] = {}
        self.drops = DropCounter(label="world comm")
        self.pub = reliable(session, keys.comm_links(self.world))
        self._sub = session.declare_subscriber(
            keys.robot_any(self.world, "comm_stats"),
            guard("comm_stats", self._on_stats, self.drops),
        )
        self._queryable = session.declare_queryable(
            keys.ctl(self.world, "inject"), guard("inject", self._on_inject, self.drops)
        )
        for k, event in enumerate(self.scenario.events):
            self.events.add(0.0, "comm_event_scheduled", index=k, **_event_fields(event))

    def _pair_names(self) -> list[tuple[str, str]]:
        return [(a, b) for i, a in enumerate(self.names) for b in self.names[i + 1 :]]

    # ------------------------------------------------------------------ per tick

    def step(self, t: float) -> LinkTable | None:
        """Evaluate and publish the link table when one is due at sim time ``t``."""
        self._last_t = t
        if t + 1e-9 < self.next_t:
            return None
        self.next_t += self.period
        if self.next_t <= t:  # fell behind (period shorter than the control tick)
            self.next_t = t + self.period
        stamp = round(t, STAMP_DIGITS)
        # Events injected since the last evaluation start now
        with self._lock:
            pending, self._pending = self._pending, []
        for args, received in pending:
            event = event_from_args(args, now=stamp)
            self.scenario.inject(event)
            self.events.add(
                stamp,
                "comm_event_injected",
                index=len(self.scenario.events) - 1,
                received_t=round(received, STAMP_DIGITS),
                **_event_fields(event),
            )
        # Antennas, ray tests for the candidate pairs, the model, the scenario
        names, xyz = self.positions()
        antennas = np.asarray(xyz, dtype=float).reshape(len(names), 3) + [
            0.0,
            0.0,
            self.cfg.antenna_height_m,
        ]
        pairs = self.model.candidate_pairs(antennas)
        counts = (
            count_obstacles(
                self.client, antennas[pairs[:, 0]], antennas[pairs[:, 1]], blocking=self._blocking
            )
            if len(pairs)
            else np.zeros(0)
        )
        occ = occlusion_matrix(len(names), pairs, counts)
        effects = self.scenario.effects_at(stamp)
        table = self.model.evaluate(
            t=stamp, names=names, positions=antennas, occlusions=occ, effects=effects
        )
        # Account, log, publish
        self._account(table, effects.events)
        self.table = table
        self.evaluations += 1
        self.seq += 1
        self.pub.put(
            encode(
                LinkTableMsg(
                    stamp=stamp,
                    seq=self.seq,
                    names=list(table.names),
                    up=table.up,
                    cause=table.cause,
                    causes=list(CAUSES),
                    injected=table.injected,
                )
            )
        )
        return table

    def _account(self, table: LinkTable, active_events: Sequence[int]) -> None:
        t = table.stamp
        prev = self.table
        # Time the previous table held, per pair
        if prev is not None:
            self._credit(prev, t - prev.stamp)
        # Scenario events that started or ended
        active = set(active_events)
        for k in sorted(active - self._active):
            self.events.add(
                t, "comm_event_start", index=k, **_event_fields(self.scenario.events[k])
            )
        for k in sorted(self._active - active):
            self.events.add(t, "comm_event_end", index=k, **_event_fields(self.scenario.events[k]))
        self._active = active
        # Links that came up or went down (a pair is up when both directions are)
        for a, b in self._pairs:
            now_up, cause = _pair_state(table, a, b)
            was_up = prev is not None and _pair_state(prev, a, b)[0]
            rec = self._pairs[(a, b)]
            if now_up and not was_up:
                rec.up_events += 1
                self.events.add(t, "link_up", robots=[a, b])
            elif was_up and not now_up:
                rec.down_events += 1
                self.events.add(t, "link_down", robots=[a, b], cause=cause)

    def _credit(self, table: LinkTable, dt: float) -> None:
        if dt <= 0:
            return
        for (a, b), rec in self._pairs.items():
            up, cause = _pair_state(table, a, b)
            if up:
                rec.connected_s += dt
            else:
                rec.down_s[cause] += dt
            if table.injected_on(a, b) or table.injected_on(b, a):
                rec.scenario_down_s += dt

    # ------------------------------------------------------------------ zenoh callbacks

    def inject(self, args: Mapping[str, Any], now: float) -> ScenarioEvent:
        """Queue an event received at sim time ``now`` for the next evaluation.

        Raises ValueError/ConfigError when unusable. The event is checked now, so the caller
        hears of a mistake, and built again at the evaluation that starts it, so that its
        duration counts from its real start.
        """
        try:
            event = event_from_args(args, now=now)
        except ValidationError as exc:
            raise ValueError(_short_errors(exc)) from None
        Scenario(robots=self.names).inject(event)  # validate now, so the caller hears of it
        with self._lock:
            self._pending.append((dict(args), now))
        self.events.add(now, "comm_inject_received", **_event_fields(event))
        return event

    def _on_inject(self, query: zenoh.Query) -> None:
        key = keys.ctl(self.world, "inject")
        payload = query.payload.to_bytes() if query.payload is not None else b""
        msg = decode(payload, Control, self.drops, key=key)
        if msg is None or msg.command != "inject":
            error = {"error": "expected a ctl message with command 'inject'"}
            query.reply(key, encode(Control(command="inject_rejected", args=error)))
            return
        # One reading of the sim clock: the tick thread moves it while this callback runs
        now = self._last_t
        try:
            event = self.inject(msg.args, now)
        except (ValueError, TypeError, ConfigError) as exc:
            self.events.add(now, "comm_inject_rejected", error=str(exc))
            query.reply(key, encode(Control(command="inject_rejected", args={"error": str(exc)})))
            return
        query.reply(
            key,
            encode(
                Control(
                    command="inject_accepted",
                    args={
                        "received_t": round(now, STAMP_DIGITS),
                        "period_s": self.period,
                        **_event_fields(event),
                    },
                )
            ),
        )

    def _on_stats(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = decode(sample.payload.to_bytes(), CommStats, self.drops, key=key)
        if msg is None:
            return
        if msg.robot not in self.names or keys.robot_name_of(key) != msg.robot:
            self.drops.add("unknown_robot", key=key)
            return
        with self._lock:
            self._agent_stats[msg.robot] = msg
            self._stats_arrived.notify_all()

    # ------------------------------------------------------------------ results

    def summary(self, t_end: float, *, final_wait_s: float = FINAL_WAIT_S) -> dict[str, Any]:
        """Comm section of summary.json: per pair time connected, link changes, radio totals.

        Waits up to ``final_wait_s`` wall seconds for the final counters of every agent that
        reported any: an agent's last messages may still be in flight when it leaves.
        """
        if self.table is not None and not self._closed:
            self._credit(self.table, round(t_end, STAMP_DIGITS) - self.table.stamp)
            self._closed = True
        deadline = time.monotonic() + final_wait_s
        with self._lock:
            while not all(s.final for s in self._agent_stats.values()):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._stats_arrived.wait(timeout=min(left, 0.2))
            stats = dict(self._agent_stats)
        totals = radio_totals({name: st.radio for name, st in stats.items()})
        return {
            "model": self.cfg.model,
            "rate_hz": self.cfg.rate_hz,
            "link_tables": self.evaluations,
            "events": [_event_fields(e) for e in self.scenario.events],
            "pairs": {f"{a}-{b}": rec.as_dict() for (a, b), rec in self._pairs.items()},
            "totals": totals,
            "agents_reporting": sorted(stats),
            "agents_final": sorted(n for n, s in stats.items() if s.final),
            "robots": {n: {"radio": s.radio, "exchange": s.exchange} for n, s in stats.items()},
            "dropped_messages": self.drops.as_dict(),
            "dropped_by_key": self.drops.by_key_dict(),
            "handler_errors": self.drops.errors_dict(),
        }

    def close(self) -> None:
        self._sub.undeclare()
        self._queryable.undeclare()


def radio_totals(radios: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The team's packet and byte totals from every agent's radio counters.

    They add up: ``sent = delivered + sum(dropped) + in_flight``, where ``in_flight`` is what
    had left a sender but was neither handed on nor refused by its receiver when the counters
    were taken: ``in_transport`` (published, not yet arrived) plus ``held`` (arrived, waiting
    for its delivery time). ``scenario_dropped`` is the part of the drops on links a scenario
    event held down, whatever cause the link table gave first.
    """
    totals: dict[str, Any] = {}
    for unit in ("packets", "bytes"):
        sent = published = received = delivered = held = scenario = 0
        dropped: Counter[str] = Counter()
        for radio in radios.values():
            tx, rx = radio.get("tx", {}), radio.get("rx", {})
            sent += int(tx.get(f"sent_{unit}", 0))
            published += int(tx.get(f"delivered_{unit}", 0))
            received += int(rx.get(f"received_{unit}", 0))
            delivered += int(rx.get(f"delivered_{unit}", 0))
            held += int(radio.get("in_flight" if unit == "packets" else "in_flight_bytes", 0))
            for side in (tx, rx):
                dropped.update(side.get(f"dropped_{unit}", {}))
                scenario += int(side.get(f"scenario_dropped_{unit}", 0))
        totals[f"sent_{unit}"] = sent
        totals[f"delivered_{unit}"] = delivered
        totals[f"dropped_{unit}"] = {c: int(dropped[c]) for c in DROP_CAUSES}
        totals[f"in_flight_{unit}"] = (published - received) + held
        totals[f"in_transport_{unit}"] = published - received
        totals[f"held_{unit}"] = held
        totals[f"scenario_dropped_{unit}"] = scenario
    return totals


def _pair_state(table: LinkTable, a: str, b: str) -> tuple[bool, str]:
    """(up both ways, cause of the first direction that is down)."""
    ab, ba = table.cause_of(a, b), table.cause_of(b, a)
    if ab == "ok" and ba == "ok":
        return True, "ok"
    return False, ab if ab != "ok" else ba


def _event_fields(event: ScenarioEvent) -> dict[str, Any]:
    fields = event.model_dump(mode="json", exclude_defaults=True)
    fields.setdefault("t_start_s", event.t_start_s)
    fields["t_end_s"] = event.t_end_s
    return fields


def _short_errors(exc: ValidationError) -> str:
    return "; ".join(
        f"{'.'.join(str(x) for x in err['loc']) or 'event'}: {err['msg']}" for err in exc.errors()
    )


def antenna_positions(slots: Mapping[str, Any]) -> Callable[[], tuple[list[str], np.ndarray]]:
    """Ground-truth base positions of the world's robot slots, for :class:`CommService`."""

    def read() -> tuple[list[str], np.ndarray]:
        names = list(slots)
        xyz = np.array([slots[n].robot.pose()[:3] for n in names], dtype=float)
        return names, xyz.reshape(len(names), 3)

    return read
