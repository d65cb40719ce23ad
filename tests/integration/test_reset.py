"""Episodes: a running world is reset over Zenoh, twice, without restarting any process.

A world server and two agents run as real processes in lockstep. Each reset is a query on
``usar/<w>/ctl/reset``; the checks read what the processes published (clock, truth, maps, the
start-pose answers, the reply) and wrote (summary.json, events.jsonl). The expected start
layout is computed from the reported world seed with the world generator itself.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO, Procs, group_alive
from usar_swarm.base import keys
from usar_swarm.base.codec import decode, decode_strict, encode
from usar_swarm.base.config import load_config, robot_model
from usar_swarm.base.eventlog import read_events
from usar_swarm.base.messages import Clock, Control, LocalMap, StartPose, TruthPoses, unpack_layer
from usar_swarm.base.run_files import check_run_folder
from usar_swarm.base.transport import ZenohOptions, free_port, open_session
from world_server.episodes import episode_world_seed
from world_server.world import generate_world, start_poses

pytestmark = pytest.mark.integration

WORLD = "reset"
NAMES = ["r1", "r2"]
RANGE_M = 3.0  # a short lidar: a map grows only as the robot drives
EPISODE_S = 6.0  # sim seconds each episode runs before the next reset


def write_config(tmp: Path, port: int) -> Path:
    cfg = {
        "run": {
            "name": "reset",
            "seed": 11,
            "mode": "lockstep",
            "duration_s": 120.0,
            "world_name": WORLD,
            "out_dir": str(tmp / "runs"),
        },
        "world": {"size_m": [12, 12], "obstacles": {"density": 0.04}},
        "robots": {"count": 2, "start": "bottom_left"},
        "sensors": {"lidar": {"horizontal_resolution": 450, "max_range_m": RANGE_M}},
        "agent": {"mapping": {"max_range_m": RANGE_M, "no_return_range_m": RANGE_M}},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "security": "off"},
    }
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


class Watch:
    """What the world and the agents publish, per episode."""

    def __init__(self, endpoint: str) -> None:
        self.session = open_session(ZenohOptions(mode="peer", connect=[endpoint]))
        self.lock = threading.Lock()
        self.clocks: dict[int, list[tuple[int, float]]] = {}  # episode -> [(tick, stamp)]
        self.first_truth: dict[int, TruthPoses] = {}
        self.maps: dict[tuple[int, str], list[LocalMap]] = {}
        self._subs = [
            self.session.declare_subscriber(keys.clock(WORLD), self._on_clock),
            self.session.declare_subscriber(keys.truth(WORLD, "poses"), self._on_truth),
            self.session.declare_subscriber(keys.robot_any(WORLD, "map"), self._on_map),
        ]

    def _on_clock(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), Clock)
        if msg is not None and msg.running:
            with self.lock:
                self.clocks.setdefault(msg.episode, []).append((msg.tick, msg.stamp))

    def _on_truth(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), TruthPoses)
        if msg is not None:
            with self.lock:
                self.first_truth.setdefault(msg.episode, msg)

    def _on_map(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), LocalMap)
        if msg is not None:
            with self.lock:
                self.maps.setdefault((msg.episode, msg.robot), []).append(msg)

    def sim_time(self, episode: int) -> float:
        with self.lock:
            return max((s for _, s in self.clocks.get(episode, [])), default=0.0)

    def wait_sim(self, episode: int, t: float, procs: list, timeout_s: float = 240.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.sim_time(episode) < t:
            assert time.monotonic() < deadline, f"episode {episode} never reached {t} s"
            assert all(p.poll() is None for p in procs), "a process exited"
            time.sleep(0.1)

    def ask(self, key: str, payload: bytes | None = None, timeout_s: float = 60.0) -> bytes:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for reply in self.session.get(key, payload=payload, timeout=timeout_s):
                if reply.ok is not None:
                    return reply.ok.payload.to_bytes()
            time.sleep(0.2)
        raise AssertionError(f"no answer on {key}")

    def reset(self, args: dict) -> Control:
        reply = decode_strict(
            self.ask(keys.ctl(WORLD, "reset"), encode(Control(command="reset", args=args))), Control
        )
        return reply

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


def known_xy(msg: LocalMap) -> np.ndarray:
    """Centres (K, 2) of the cells the map knows (free or occupied)."""
    rows, cols = np.nonzero(unpack_layer(msg.state, msg.shape) != -1)
    return np.column_stack(
        [
            msg.origin[0] + (cols + 0.5) * msg.resolution,
            msg.origin[1] + (rows + 0.5) * msg.resolution,
        ]
    )


def test_reset_twice_keeps_the_processes(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config_path = write_config(tmp_path, port)
    cfg = load_config(config_path)
    radius = robot_model(cfg).radius_m
    run_dir = tmp_path / "run"
    world = procs.start(
        "world", ["-m", "world_server", "--config", str(config_path), "--run-dir", str(run_dir)]
    )
    watch = Watch(endpoint)
    # The watch is linked to the world (so its clock subscriber is in place) before any agent
    # can join and start episode 0's clock: a session still connecting misses tick 1
    watch.ask(keys.robot(WORLD, NAMES[0], "start"))
    agents = [
        procs.start(
            n,
            [
                "-m",
                "robot_agent",
                "--world",
                WORLD,
                "--robot",
                n,
                "--connect",
                endpoint,
                "--run-dir",
                str(run_dir),
            ],
        )
        for n in NAMES
    ]
    everyone = [world, *agents]
    pids = [p.pid for p in everyone]
    try:
        watch.wait_sim(0, EPISODE_S, everyone)

        # Bad requests are answered and counted; the run goes on
        bad = watch.reset({"seed": "seven"})
        assert bad.command == "reset_rejected"
        assert "seed must be an integer" in bad.args["error"]
        wrong = decode_strict(
            watch.ask(keys.ctl(WORLD, "reset"), encode(Control(command="nope", args={}))), Control
        )
        assert wrong.command == "reset_rejected"

        # Reset 1: the next default seed, by query; reset 2: a seed of our own, by the CLI
        replies = []
        starts: dict[int, dict[str, tuple[float, float]]] = {}
        for episode, seed in ((1, None), (2, 4242)):
            if seed is None:
                reply = watch.reset({"seed": seed})
            else:
                out = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "usar_swarm.apps.cli",
                        "reset",
                        "--world",
                        WORLD,
                        "--connect",
                        endpoint,
                        "--seed",
                        str(seed),
                    ],
                    capture_output=True,
                    text=True,
                    timeout=120,
                    check=True,
                    cwd=REPO,
                )
                reply = Control(
                    command="reset_done", args=json.loads(out.stdout.strip().splitlines()[-1])
                )
            assert reply.command == "reset_done", reply.args
            want_seed = episode_world_seed(cfg.world_seed, 1) if seed is None else seed
            assert reply.args["episode"] == episode
            assert reply.args["world_seed"] == want_seed != cfg.world_seed
            assert 0 < reply.args["wall_s"] < 60
            replies.append(reply)
            assert all(p.poll() is None for p in everyone)  # nothing restarted

            # The start poses served are the new world's start layout ...
            spec = generate_world(cfg.world, seed=want_seed, robot_radius_m=radius)
            layout = start_poses(cfg.robots, spec, robot_radius_m=radius)
            for name, (x, y, yaw) in zip(NAMES, layout, strict=True):
                start = decode_strict(watch.ask(keys.robot(WORLD, name, "start")), StartPose)
                assert math.hypot(start.x - x, start.y - y) < 1e-3
                assert abs(math.remainder(start.yaw - yaw, math.tau)) < 1e-3
                starts.setdefault(episode, {})[name] = (x, y)
            watch.wait_sim(episode, EPISODE_S, everyone)
            # ... and where the robots truly were when the episode's clock started
            with watch.lock:
                truth = watch.first_truth[episode]
            assert truth.stamp == pytest.approx(0.0, abs=1e-9)
            for name, (x, y, yaw) in zip(NAMES, layout, strict=True):
                tx, ty, _, tyaw = truth.poses[truth.names.index(name)]
                assert math.hypot(tx - x, ty - y) < 0.02
                assert abs(math.remainder(tyaw - yaw, math.tau)) < 0.02

        watch.session.put(
            keys.ctl(WORLD, "stop"), encode(Control(command="stop", args={"reason": "test"}))
        )
        codes = procs.wait_all(timeout_s=90)
    finally:
        watch.close()
    assert codes == {"world": 0, "r1": 0, "r2": 0}, {n: procs.log(n)[-2000:] for n in codes}
    assert [p.pid for p in everyone] == pids
    for proc in everyone:
        assert not group_alive(proc.pid)

    # Every episode's clock counts from tick 1 at 0.1 s again (stamp = tick x dt)
    for episode in (0, 1, 2):
        ticks = [t for t, _ in watch.clocks[episode] if t > 0]
        assert min(ticks) == 1 and ticks == sorted(ticks)
        for tick, stamp in watch.clocks[episode]:
            assert stamp == pytest.approx(tick * cfg.run.control_dt_s, abs=1e-6)
        assert watch.sim_time(episode) >= EPISODE_S
    # The agents' maps were cleared: the first map of a new episode knows only what a scan
    # from the new start can reach (the lidar's range, plus the little the robot drove before
    # that map), while the last map of the episode before knew more, and farther away
    reach = RANGE_M + 1.0
    for episode in (1, 2):
        for name in NAMES:
            last_old = known_xy(watch.maps[(episode - 1, name)][-1])
            first = watch.maps[(episode, name)][0]
            assert first.seq == 1 and first.stamp < 1.0
            new = known_xy(first)
            start = np.asarray(starts[episode][name])
            far_new = np.linalg.norm(new - start, axis=1) > reach
            far_old = np.linalg.norm(last_old - start, axis=1) > reach
            figures = (
                episode,
                name,
                len(new),
                int(far_new.sum()),
                len(last_old),
                int(far_old.sum()),
            )
            print("episode, robot, known new, beyond reach, known old, beyond reach:", figures)
            assert 0 < len(new) < len(last_old) and not far_new.any(), figures
            assert far_old.sum() > 50, figures  # so the old map would have shown

    # Per-episode records, the files of the last episode, the events; all as documented
    assert check_run_folder(run_dir) == []
    summary = json.loads((run_dir / "summary.json").read_text())
    assert [e["episode"] for e in summary["episodes"]] == [0, 1, 2]
    assert [e["world_seed"] for e in summary["episodes"]] == [
        cfg.world_seed,
        replies[0].args["world_seed"],
        4242,
    ]
    assert [e["stop_reason"] for e in summary["episodes"]][:2] == ["reset", "reset"]
    for e in summary["episodes"]:
        assert e["sim_time_s"] >= EPISODE_S and 0 <= e["coverage"] <= 1
    assert summary["episode"] == 2 and summary["world_seed"] == 4242
    assert summary["resets"] == {"accepted": 2, "done": 2, "rejected": 2}
    assert summary["sim_time_s"] == pytest.approx(summary["episodes"][-1]["sim_time_s"])
    assert json.loads((run_dir / "world.json").read_text())["seed"] == 4242
    events = read_events(run_dir / "events.jsonl")
    assert [e["episode"] for e in events if e["event"] == "episode_start"] == [1, 2]
    traj = np.load(run_dir / "trajectories.npz")
    assert traj["r1"][0, 0] == pytest.approx(0.0)  # the last episode's trajectory
