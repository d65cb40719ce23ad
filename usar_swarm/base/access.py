"""Who may put and subscribe to what: the run's identities and Zenoh access-control rules.

Every process of a secured run logs in to the run's Zenoh router with its own user name and
password (``transport/auth/usrpwd``), and the router filters every message by the sender's
user name (``access_control``, default deny). The rules are built here from the key functions
of ``usar_swarm.base.keys``, so they name exactly the keys the processes use:

- ``robot.<w>.<r>`` (the agent of robot r): puts only its own outputs (``robot/<r>/cmd_vel``,
  ``status``, ``pose``, ``map``, ``obs``, ``comm_stats``) and radio packets it sends
  (``radio/<r>/**``), holds its liveliness token, reads its own sensors, ``teleop`` and
  ``goal``, the clock, the link tables and packets addressed to it, and asks for the config
  and its start pose;
- ``world.<w>`` (a world server that joins another router): puts the clock, link tables,
  ground truth, stats and every robot's sensor streams, reads the agents' outputs and
  ``ctl/*``, serves the config, start poses, ``ctl/reset`` and ``ctl/inject``;
- ``policy``: puts only ``robot/*/goal`` (decisions), reads what a policy decides on;
- ``control`` (launcher, ``usar-swarm`` control commands, the policy env): what ``policy`` may,
  plus ``ctl/stop``, ``ctl/reset``, ``ctl/inject``, ``teleop``, and reads everything.

This module is pure (no files, no sessions): ``grants`` says what each identity may do,
``acl_config`` turns that into the router's ``access_control`` section.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from usar_swarm.base import keys

WORLD_TOPICS = ("scan", "odom", "imu", "camera/stereo", "camera/depth", "thermal")
"""Per-robot streams only the world publishes (what the robot senses)."""
AGENT_TOPICS = ("cmd_vel", "status", "pose", "map", "obs", "comm_stats", "victims", "frames")
"""Per-robot streams only that robot's agent publishes."""
AGENT_INPUTS = ("teleop", "goal")
"""Per-robot keys an agent reads that someone else (user, policy) publishes."""
OBSERVED_TOPICS = ("obs", "cmd_vel", "map", "status", "pose")
"""Per-robot streams a policy reads."""

CONTROL = "control"
POLICY = "policy"


def robot_user(world: str, robot: str) -> str:
    return f"robot.{world}.{robot}"


def world_user(world: str) -> str:
    return f"world.{world}"


@dataclass(frozen=True)
class Grant:
    """What one identity may do on the bus; every entry is a key expression."""

    put: tuple[str, ...] = ()  # publish
    subscribe: tuple[str, ...] = ()  # declare a subscriber, and receive puts
    query: tuple[str, ...] = ()  # ask a queryable, and receive its replies
    serve: tuple[str, ...] = ()  # declare a queryable, receive queries, reply
    token: tuple[str, ...] = ()  # hold a liveliness token
    watch: tuple[str, ...] = ()  # follow liveliness tokens
    # Learn of the subscribers and queryables declared here (the router's declarations carry
    # only key expressions; without them a client's declared publisher sends nothing)
    learn: tuple[str, ...] = ()

    def __add__(self, other: Grant) -> Grant:
        return Grant(
            *(
                tuple(dict.fromkeys(a + b))
                for a, b in zip(self._fields(), other._fields(), strict=True)
            )
        )

    def _fields(self) -> tuple[tuple[str, ...], ...]:
        return (
            self.put,
            self.subscribe,
            self.query,
            self.serve,
            self.token,
            self.watch,
            self.learn,
        )


def _everything(w: str) -> tuple[str, ...]:
    return (f"{keys.world(w)}/**",)


def robot_grant(w: str, r: str) -> Grant:
    return Grant(
        put=(*(keys.robot(w, r, t) for t in AGENT_TOPICS), keys.radio(w, r, "**")),
        subscribe=(
            *(keys.robot(w, r, t) for t in WORLD_TOPICS + AGENT_INPUTS),
            keys.clock(w),
            keys.comm_links(w),
            keys.radio(w, "*", f"*/{r}"),
        ),
        query=(keys.config(w), keys.robot(w, r, "start"), keys.robot(w, r, "last_map")),
        token=(keys.alive(w, r),),
        watch=(keys.world_alive(w),),  # the world's end without a last clock is noticed
        learn=_everything(w),
    )


def world_grant(w: str, robots: Sequence[str]) -> Grant:
    return Grant(
        put=(
            *(keys.robot(w, r, t) for r in robots for t in WORLD_TOPICS),
            keys.clock(w),
            keys.comm_links(w),
            keys.truth(w, "*"),
            keys.metrics(w),
        ),
        subscribe=(*(keys.robot_any(w, t) for t in AGENT_TOPICS), keys.ctl(w, "*")),
        serve=(
            keys.config(w),
            keys.robot_any(w, "start"),
            keys.robot_any(w, "last_map"),
            keys.ctl(w, "reset"),
            keys.ctl(w, "inject"),
        ),
        token=(keys.world_alive(w),),
        watch=(keys.alive_any(w),),
        learn=_everything(w),
    )


def policy_grant(w: str) -> Grant:
    return Grant(
        put=(keys.policy_goal(w, "*"),),
        subscribe=(
            *(keys.robot_any(w, t) for t in OBSERVED_TOPICS),
            keys.clock(w),
            keys.metrics(w),
            keys.comm_links(w),
        ),
        query=(keys.config(w),),
        watch=(keys.alive_any(w),),
        learn=_everything(w),
    )


def control_grant(w: str) -> Grant:
    return policy_grant(w) + Grant(
        put=(keys.ctl(w, "stop"), keys.ctl(w, "process"), keys.robot_any(w, "teleop")),
        subscribe=_everything(w),  # the operator's recorder and viewer hear the whole world
        query=(keys.ctl(w, "reset"), keys.ctl(w, "inject")),
    )


def grants(worlds: Mapping[str, Sequence[str]]) -> dict[str, Grant]:
    """Every identity of a run: ``worlds`` maps each world name to its robot names.
    ``control`` and ``policy`` hold their rights in every world of the run."""
    out: dict[str, Grant] = {CONTROL: Grant(), POLICY: Grant()}
    for w, robots in worlds.items():
        out[world_user(w)] = world_grant(w, robots)
        for r in robots:
            out[robot_user(w, r)] = robot_grant(w, r)
        out[CONTROL] += control_grant(w)
        out[POLICY] += policy_grant(w)
    return out


# Each right of a Grant as the (flow, messages) pairs the router checks on that identity's link.
# Ingress: what arrives from the identity; egress: what the router sends it.
_RIGHTS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "put": (("ingress", ("put", "delete")),),
    "subscribe": (("ingress", ("declare_subscriber",)), ("egress", ("put", "delete"))),
    "query": (("ingress", ("query",)), ("egress", ("reply",))),
    "serve": (("ingress", ("declare_queryable", "reply")), ("egress", ("query",))),
    "token": (("ingress", ("liveliness_token",)),),
    "watch": (
        ("ingress", ("declare_liveliness_subscriber", "liveliness_query")),
        ("egress", ("liveliness_token",)),
    ),
    "learn": (("egress", ("declare_subscriber", "declare_queryable")),),
}


def _rules(user: str, grant: Grant) -> Iterable[dict[str, Any]]:
    for right, key_exprs in zip(_RIGHTS, grant._fields(), strict=True):
        if not key_exprs:
            continue
        for flow, messages in _RIGHTS[right]:
            yield {
                "id": f"{user}:{right}:{flow}",
                "permission": "allow",
                "flows": [flow],
                "messages": list(messages),
                "key_exprs": list(key_exprs),
            }


def acl_config(all_grants: Mapping[str, Grant]) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny, one subject per user name,
    and that user's grant as allow rules. A link that logged in as no listed user matches
    no subject, so it may do nothing."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for user, grant in all_grants.items():
        own = list(_rules(user, grant))
        rules += own
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": user, "rules": [r["id"] for r in own], "subjects": [user]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


_LOOPBACK_HOSTS = ("localhost", "[::1]", "::1")


def beyond_loopback(endpoints: Iterable[str]) -> list[str]:
    """The endpoints (``proto/host:port``) that listen on more than this host's loopback:
    a routable address or a wildcard (``0.0.0.0``, ``[::]``)."""
    out = []
    for ep in endpoints:
        host = ep.partition("/")[2].rpartition(":")[0]
        if not (host.startswith("127.") or host in _LOOPBACK_HOSTS):
            out.append(ep)
    return out
