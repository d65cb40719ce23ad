"""An external policy as its own process: each robot goes to its nearest goal candidate.

It speaks the protocol of docs/policy.md and nothing else: it subscribes to every robot's
decision requests (``usar/<w>/robot/*/obs``), answers each with a goal
(``usar/<w>/robot/<r>/goal``) naming the candidate of least path cost, and skips candidates
within ``--spread`` metres of a goal it gave another robot (so three robots starting side by
side do not all drive to the same frontier). With no candidate left it tells the robot to
hold still for a moment and ask again.

Launch a world first, then attach::

    usar-swarm run configs/policy_20x20.yaml --until-coverage 0.95 --time-limit 900
    python examples/greedy_policy.py --connect tcp/127.0.0.1:<port> --world w0 \
        --credentials <run folder>/credentials/policy.json

(``usar-swarm run`` prints the router endpoint: ``router tcp/127.0.0.1:<port>``, and the run
folder.) It exits when the world's clock says the run is over, or on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode, encode
from usar_swarm.base.messages import Clock, PolicyGoal, PolicyObs

HOLD = -2  # candidate index meaning "hold still, then ask again"


def choose(req: PolicyObs, taken: dict[str, tuple[float, float]], spread_m: float) -> int:
    """Index of the cheapest valid candidate away from other robots' goals; HOLD if none."""
    rows = np.asarray(req.candidates)[: req.n_candidates]
    if len(rows) == 0:
        return HOLD
    others = [xy for robot, xy in taken.items() if robot != req.robot]
    order = np.argsort(rows[:, 3], kind="stable")  # path cost, nearest first
    for k in order:
        if all(np.hypot(rows[k, 0] - x, rows[k, 1] - y) > spread_m for x, y in others):
            return int(k)
    return int(order[0])  # all near someone else's goal: the nearest anyway


def main(
    *, connect: str, world: str, spread_m: float, idle_s: float, credentials: str | None
) -> int:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    if credentials:  # a run that takes logins: log in as the policy, a client of the router
        login = json.loads(Path(credentials).read_text())
        conf.insert_json5("mode", json.dumps("client"))
        conf.insert_json5("connect/timeout_ms", "30000")
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(login["user"]))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(login["password"]))
    session = zenoh.open(conf)
    inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()

    def enqueue(sample: zenoh.Sample) -> None:
        inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    subs = [
        session.declare_subscriber(keys.robot_any(world, "obs"), enqueue),
        session.declare_subscriber(keys.clock(world), enqueue),
    ]
    drops = DropCounter()
    taken: dict[str, tuple[float, float]] = {}
    answered = 0
    last_seen = time.monotonic()
    print(f"greedy policy attached to {world} via {connect}", flush=True)
    try:
        while True:
            try:
                key, payload = inbox.get(timeout=1.0)
            except queue.Empty:
                if time.monotonic() - last_seen > 120.0:
                    print("world silent for 120 s, exiting", flush=True)
                    return 3
                continue
            last_seen = time.monotonic()
            if key.endswith("/clock"):
                clock = decode(payload, Clock, drops)
                if clock is not None and not clock.running:
                    print(f"run over at t={clock.stamp:.1f}; {answered} decisions", flush=True)
                    return 0
                continue
            req = decode(payload, PolicyObs, drops)
            if req is None:
                continue
            # Answer the request with the nearest free candidate
            k = choose(req, taken, spread_m)
            if k == HOLD:
                taken.pop(req.robot, None)
            else:
                taken[req.robot] = (float(req.candidates[k, 0]), float(req.candidates[k, 1]))
            goal = PolicyGoal(
                robot=req.robot,
                episode=req.episode,
                decision=req.decision,
                candidate=k,
                x=0.0,
                y=0.0,
                yaw=None,
                hold_s=idle_s if k == HOLD else 0.0,
            )
            session.put(keys.policy_goal(world, req.robot), encode(goal))
            answered += 1
            print(
                f"t={req.stamp:.1f} {req.robot} #{req.decision} {req.reason}: "
                + (
                    "hold"
                    if k == HOLD
                    else f"candidate {k} ({req.candidates[k, 0]:.1f}, {req.candidates[k, 1]:.1f}) "
                    f"cost {req.candidates[k, 3]:.1f} m"
                )
                + f", explored {req.explored_m2:.0f} m2",
                flush=True,
            )
    except KeyboardInterrupt:
        return 0
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example: python examples/greedy_policy.py --connect tcp/127.0.0.1:7447 --world w0",
    )
    p.add_argument("--connect", required=True, help="router endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--world", default="w0", help="world name (key prefix usar/<world>/)")
    p.add_argument("--spread", type=float, default=2.0, help="metres between robots' goals")
    p.add_argument("--idle", type=float, default=2.0, help="hold time when nothing is left")
    p.add_argument(
        "--credentials",
        default=None,
        help="login file of a run with zenoh.security auth: <run folder>/credentials/policy.json",
    )
    return p.parse_args(argv)


if __name__ == "__main__":
    args = parse()
    sys.exit(
        main(
            connect=args.connect,
            world=args.world,
            spread_m=args.spread,
            idle_s=args.idle,
            credentials=args.credentials,
        )
    )
