"""The run's identities and rules (pure), the credentials files, the listen check."""

from __future__ import annotations

import json
import stat

import pytest
import zenoh

from usar_swarm.base import access, keys
from usar_swarm.base.config import ConfigError, load_config
from usar_swarm.base.credentials import (
    CredentialsError,
    login_path,
    read_login,
    users_path,
    write_credentials,
)

W = "w0"
ROBOTS = ("r1", "r2", "r3")
GRANTS = access.grants({W: ROBOTS})


def may(key_exprs: tuple[str, ...], key: str) -> bool:
    """Whether a rule over ``key_exprs`` covers ``key`` (the router's test: inclusion)."""
    return any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in key_exprs)


def putters(key: str) -> set[str]:
    return {user for user, g in GRANTS.items() if may(g.put, key)}


def test_a_robot_puts_only_under_its_own_name() -> None:
    r1 = GRANTS[access.robot_user(W, "r1")]
    for topic in access.AGENT_TOPICS:
        assert may(r1.put, keys.robot(W, "r1", topic))
        assert not may(r1.put, keys.robot(W, "r2", topic))
    assert may(r1.put, keys.radio(W, "r1", "beacon/r2"))
    assert not may(r1.put, keys.radio(W, "r2", "beacon/r1"))
    for topic in access.WORLD_TOPICS + access.AGENT_INPUTS:  # its sensors, teleop, goals
        assert not may(r1.put, keys.robot(W, "r1", topic))
    assert may(r1.token, keys.alive(W, "r1")) and not may(r1.token, keys.alive(W, "r2"))


def test_only_the_world_publishes_clock_links_truth_and_sensors() -> None:
    world = {access.world_user(W)}
    assert putters(keys.clock(W)) == world
    assert putters(keys.comm_links(W)) == world
    assert putters(keys.truth(W, "poses")) == world
    assert putters(keys.metrics(W)) == world
    for topic in access.WORLD_TOPICS:
        assert putters(keys.robot(W, "r2", topic)) == world


def test_control_needs_its_own_login_and_policy_only_sends_goals() -> None:
    for command in ("stop", "reset", "inject"):
        key = keys.ctl(W, command)
        allowed = {u for u, g in GRANTS.items() if may(g.put, key) or may(g.query, key)}
        assert allowed == {access.CONTROL}, command
    assert putters(keys.policy_goal(W, "r3")) == {access.POLICY, access.CONTROL}
    assert putters(keys.robot(W, "r3", "teleop")) == {access.CONTROL}
    assert set(GRANTS[access.POLICY].put) == {keys.policy_goal(W, "*")}


def test_a_robot_reads_only_what_is_its_own_or_for_everyone() -> None:
    r1 = GRANTS[access.robot_user(W, "r1")]
    assert may(r1.subscribe, keys.robot(W, "r1", "scan"))
    assert not may(r1.subscribe, keys.robot(W, "r2", "scan"))
    assert may(r1.subscribe, keys.radio(W, "r2", "map/r1"))
    assert not may(r1.subscribe, keys.radio(W, "r1", "map/r2"))
    assert not may(r1.subscribe, keys.truth(W, "poses"))
    assert may(r1.query, keys.robot(W, "r1", "start"))
    assert not may(r1.query, keys.robot(W, "r2", "start"))


def test_rules_cover_every_robot_of_every_world() -> None:
    grants = access.grants({"w0": ["r1"], "w1": ["r1", "r2"]})
    assert set(grants) == {
        access.CONTROL,
        access.POLICY,
        "world.w0",
        "world.w1",
        "robot.w0.r1",
        "robot.w1.r1",
        "robot.w1.r2",
    }
    # A robot of one world cannot put in another
    assert not may(grants["robot.w0.r1"].put, keys.robot("w1", "r1", "cmd_vel"))
    assert may(grants[access.CONTROL].query, keys.ctl("w1", "reset"))


def test_zenoh_takes_the_generated_access_control_section() -> None:
    section = access.acl_config(GRANTS)
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(section))
    got = json.loads(conf.get_json("access_control"))
    assert got["default_permission"] == "deny" and got["enabled"] is True
    ids = [r["id"] for r in section["rules"]]
    assert len(ids) == len(set(ids))
    assert {s["id"] for s in section["subjects"]} == set(GRANTS)
    for policy in section["policies"]:
        assert policy["subjects"] == [policy["id"]]
        assert all(r.startswith(policy["id"] + ":") for r in policy["rules"])


def test_credentials_are_private_and_read_back(tmp_path) -> None:
    cred_dir = tmp_path / "credentials"
    logins = write_credentials(cred_dir, GRANTS)
    assert stat.S_IMODE(cred_dir.stat().st_mode) == 0o700
    for path in cred_dir.iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    lines = users_path(cred_dir).read_text().splitlines()
    assert sorted(lines) == sorted(f"{u}:{lg.password}" for u, lg in logins.items())
    assert len({lg.password for lg in logins.values()}) == len(logins)
    r2 = access.robot_user(W, "r2")
    assert read_login(login_path(cred_dir, r2)) == logins[r2]
    # Fresh passwords for another run in the same folder
    again = write_credentials(cred_dir, GRANTS)
    assert again[r2].password != logins[r2].password


def test_a_bad_credentials_file_names_file_and_key(tmp_path) -> None:
    with pytest.raises(CredentialsError, match="missing.json: cannot read credentials"):
        read_login(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"user": "control"}))
    with pytest.raises(CredentialsError, match=r"bad.json: password: missing"):
        read_login(bad)
    bad.write_text("{")
    with pytest.raises(CredentialsError, match="bad.json: not a JSON credentials file"):
        read_login(bad)


def test_listening_beyond_loopback_needs_auth(tmp_path) -> None:
    assert access.beyond_loopback(
        ["tcp/127.0.0.1:1", "tcp/localhost:2", "tcp/[::1]:3", "tcp/0.0.0.0:4", "tcp/[::]:5"]
    ) == ["tcp/0.0.0.0:4", "tcp/[::]:5"]
    path = tmp_path / "c.yaml"
    path.write_text("zenoh: {listen: ['tcp/0.0.0.0:7447'], security: off}\n")  # YAML: false
    with pytest.raises(ConfigError, match=r"zenoh.listen tcp/0.0.0.0:7447 is reachable beyond"):
        load_config(path)
    path.write_text("zenoh: {listen: ['tcp/0.0.0.0:7447']}\n")
    assert load_config(path).zenoh.security == "auth"
