"""Faults as they happen to a running team, with real processes through the CLI: an agent
killed with SIGKILL is restarted and rejoins the lockstep world, which records its death; a
world server killed with SIGKILL leaves its trajectories and events up to the kill, every
agent's map and a summary that says what is missing; two Ctrl-C one second apart during
start-up leave a complete run folder and exit 130."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from robot_agent.mapping.export import load_map_server
from tests.integration.conftest import Procs
from usar_swarm.apps.launcher import _spawn
from usar_swarm.base import se2
from usar_swarm.base.eventlog import read_events
from usar_swarm.base.run_files import check_run_folder

pytestmark = pytest.mark.integration

TARGET = 0.9


def _config(
    tmp: Path, name: str, *, robots: int = 2, shared_frame: bool = True, **run: object
) -> Path:
    """Robots in a small world, lockstep, the training profile laid over it by the CLI."""
    cfg = {
        "run": {"name": name, "seed": 3, "mode": "lockstep", "out_dir": str(tmp / "runs"), **run},
        "world": {"size_m": [10, 10], "obstacles": {"density": 0.05}},
        "robots": {"count": robots, "start": "bottom_left", "shared_frame": shared_frame},
        "agent": {"mapping": {"max_range_m": 3.0, "no_return_range_m": 3.0}},
    }
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _cli(procs: Procs, path: Path, *args: str) -> subprocess.Popen:
    return procs.start(
        "cli", ["-m", "usar_swarm.apps.cli", "run", str(path), "--profile", "training", *args]
    )


def _run_dir(tmp: Path, name: str) -> Path | None:
    dirs = list((tmp / "runs").glob(f"{name}-*"))
    return dirs[0] if dirs else None


def _events(run_dir: Path | None) -> list[dict]:
    path = None if run_dir is None else run_dir / "events.jsonl"
    if path is None or not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")]


def _wait_for(cli: subprocess.Popen, look, *, timeout_s: float, procs: Procs):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and cli.poll() is None:
        found = look()
        if found:
            return found
        time.sleep(0.2)
    raise AssertionError(f"timed out or the CLI ended ({cli.poll()}): {procs.log('cli')[-3000:]}")


def _pid_of(run_dir: Path, *words: str) -> int:
    """The process whose command line has the run folder and every word."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(run_dir) in cmd and all(w in cmd for w in words):
            return int(entry.name)
    raise AssertionError(f"no process with {words}")


def _kill_r2_and_finish(
    procs: Procs,
    cli: subprocess.Popen,
    tmp: Path,
    name: str,
    *,
    after_s: float,
    timeout_s: tuple[float, float],
) -> tuple[Path, dict]:
    """SIGKILL r2's agent once the world flushed trajectories reaching ``after_s`` of sim time
    (0: the first flush), then wait for the CLI's clean end: the run folder and its summary.
    ``timeout_s``: (wait for the kill, wait for the end)."""

    def running() -> Path | None:
        run_dir = _run_dir(tmp, name)
        if run_dir is None or not (run_dir / "trajectories.npz").exists():
            return None
        return run_dir if _sim_time(run_dir) >= after_s else None

    run_dir = _wait_for(cli, running, timeout_s=timeout_s[0], procs=procs)
    os.kill(_pid_of(run_dir, "robot_agent", "--robot r2"), signal.SIGKILL)
    code = cli.wait(timeout=timeout_s[1])
    assert code == 0, procs.log("cli")[-3000:]
    return run_dir, json.loads((run_dir / "summary.json").read_text())


def test_an_agent_killed_in_lockstep_is_restarted_rejoins_and_the_team_reaches_the_target(
    procs: Procs, tmp_path: Path
) -> None:
    path = _config(tmp_path, "restart", duration_s=120, flush_interval_s=1.0)
    cli = _cli(procs, path, "--until-coverage", str(TARGET))

    # Early in the run: the clock has run for a second of sim time (the first flush), and
    # the team has most of the world still to explore
    run_dir, summary = _kill_r2_and_finish(
        procs, cli, tmp_path, "restart", after_s=0.0, timeout_s=(240, 300)
    )
    r2 = summary["processes"]["r2"]
    assert [d["signal"] for d in r2["deaths"]] == ["SIGKILL"]
    assert r2["restarts"] == 1 and r2["joins"] == 2 and not r2["given_up"]
    assert summary["processes"]["r1"]["deaths"] == []
    kinds = [e["event"] for e in read_events(run_dir / "events.jsonl")]
    assert kinds.count("agent_died") == 1 and kinds.count("agent_restarted") == 1
    assert kinds.count("agent_joined") == 3
    log = (run_dir / "logs" / "r2.log").read_text()
    assert "rejoined the run" in log and "resuming from its map" in log
    # The team reached the target with the restarted agent, which answered ticks again
    assert summary["coverage"] >= TARGET and summary["exploration_time_s"] is not None
    assert summary["robots"]["r2"]["agent"]["ticks"] >= 10
    print(
        f"restart: r2 died at {r2['deaths'][0]['t']} s, answered "
        f"{summary['robots']['r2']['agent']['ticks']} ticks after rejoining; coverage "
        f"{summary['coverage']:.3f} at {summary['exploration_time_s']} s"
    )
    assert check_run_folder(run_dir) == []


def _sim_time(run_dir: Path) -> float:
    """The latest sim time of the world's flushed trajectories (0 before the first flush)."""
    path = run_dir / "trajectories.npz"
    if not path.is_file():
        return 0.0
    with np.load(path) as tracks:
        return max((float(tracks[n][-1, 0]) for n in tracks.files if len(tracks[n])), default=0.0)


def _share_outside_the_world(run_dir: Path, name: str, *, half_m: float) -> float:
    """Share of the known cells of ``name``'s saved map (in its own frame) that its true start
    pose puts outside the square world of half side ``half_m`` (half a metre of slack)."""
    ros = load_map_server(run_dir / "maps" / f"{name}.yaml")
    rows, cols = np.nonzero(ros.state() != -1)
    res = ros.resolution
    xy = np.column_stack([ros.origin[0] + (cols + 0.5) * res, ros.origin[1] + (rows + 0.5) * res])
    with np.load(run_dir / "trajectories.npz") as tracks:
        _, x, y, yaw = (float(v) for v in tracks[name][0, :4])
    world_xy = se2.apply(se2.se2(x, y, yaw), xy)
    return float((np.abs(world_xy) > half_m + 0.5).any(axis=1).mean())


@pytest.mark.slow
def test_an_agent_without_a_shared_frame_rejoins_in_its_own_frame(
    procs: Procs, tmp_path: Path
) -> None:
    """Killed once its map holds some rooms' worth, r2 is restarted, told where it is in its
    own frame and resumes from the map it sent in that frame: its pose estimates and its map,
    both scored by the world in the world frame, stay near the truth."""
    kill_at_s = 8.0
    path = _config(tmp_path, "ownrestart", shared_frame=False, duration_s=120, flush_interval_s=1.0)
    cli = _cli(procs, path, "--until-coverage", str(TARGET))

    run_dir, summary = _kill_r2_and_finish(
        procs, cli, tmp_path, "ownrestart", after_s=kill_at_s, timeout_s=(600, 600)
    )
    r2 = summary["processes"]["r2"]
    assert [d["signal"] for d in r2["deaths"]] == ["SIGKILL"] and r2["restarts"] == 1
    assert r2["deaths"][0]["t"] >= kill_at_s
    log = (run_dir / "logs" / "r2.log").read_text()
    assert "rejoined the run" in log and "resuming from its map" in log
    # Pose and map in r2's own frame: the world's re-expression lands them on the truth, and
    # the map r2 saved in its frame, laid into the world through its true start, lies inside
    # the world (a map resumed in another frame leaves a ghost of itself outside)
    robots = summary["robots"]
    outside = {n: _share_outside_the_world(run_dir, n, half_m=5.0) for n in ("r1", "r2")}
    for name in ("r1", "r2"):
        assert robots[name]["slam"]["ate_rmse_m"] < 0.3, (name, robots[name]["slam"])
        assert robots[name]["map"]["occupied_precision"] > 0.8, (name, robots[name]["map"])
        assert outside[name] < 0.01, outside
    assert summary["frames"]["false_merges"] == 0, summary["frames"]
    assert summary["coverage"] >= TARGET and summary["exploration_time_s"] is not None
    prec = {n: robots[n]["map"]["occupied_precision"] for n in ("r1", "r2")}
    frames = summary["frames"]
    print(
        f"own-frame restart: r2 died at {r2['deaths'][0]['t']} s; r2 ATE "
        f"{robots['r2']['slam']['ate_rmse_m']} m, map occupied precision {prec}, share "
        f"outside the world {outside}; coverage "
        f"{summary['coverage']:.3f} at {summary['exploration_time_s']} s; transforms "
        f"{frames['accepted']}, max error {frames['max_error_m']} m {frames['max_error_deg']} deg"
    )
    assert check_run_folder(run_dir) == []


def test_a_world_killed_mid_run_leaves_its_tracks_events_maps_and_says_what_is_missing(
    procs: Procs, tmp_path: Path
) -> None:
    path = _config(tmp_path, "worldkill", robots=1, duration_s=600, flush_interval_s=1.0)
    cli = _cli(procs, path)

    # A few sim seconds in: the world has flushed its tracks more than once
    def flushed() -> float | None:
        run_dir = _run_dir(tmp_path, "worldkill")
        if run_dir is None or not (run_dir / "trajectories.npz").exists():
            return None
        with np.load(run_dir / "trajectories.npz") as npz:
            t = float(npz["r1"][-1, 0]) if npz["r1"].size else 0.0
        return t if t >= 2.0 else None

    seen_t = _wait_for(cli, flushed, timeout_s=240, procs=procs)
    run_dir = _run_dir(tmp_path, "worldkill")
    assert run_dir is not None
    os.kill(_pid_of(run_dir, "-m world_server"), signal.SIGKILL)
    code = cli.wait(timeout=120)
    assert code == 4, procs.log("cli")[-3000:]

    # The world's last stats came at most a second of wall before the kill; the tracks on
    # disk reach to within a flush interval of the last stats' sim time, and hold at least
    # what was on disk before the kill
    summary = json.loads((run_dir / "summary.json").read_text())
    assert "SIGKILL" in summary["incomplete"]["reason"]
    assert "summary.json" not in summary["incomplete"]["present"]
    assert "world.png" in summary["incomplete"]["missing"]
    last_t = summary["last_stats"]["stamp"]
    with np.load(run_dir / "trajectories.npz") as npz:
        track = npz["r1"]
    assert track.shape[1] == 7 and track.shape[0] > 10
    with zipfile.ZipFile(run_dir / "trajectories.npz") as z:  # a flush: stored, not deflated
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    assert track[-1, 0] >= max(seen_t, last_t - 1.0 - 1e-6), (track[-1, 0], seen_t, last_t)
    print(f"kill: last stats at {last_t:.2f} s sim, trajectory to {track[-1, 0]:.2f} s")
    kinds = [e["event"] for e in read_events(run_dir / "events.jsonl")]  # every line whole
    assert kinds.count("agent_joined") == 1 and kinds.count("start") == 1
    # The agent noticed the world going and wrote its map
    assert (run_dir / "maps" / "r1.pgm").is_file(), procs.log("cli")[-2000:]
    assert (run_dir / "maps" / "r1_layers.npz").is_file()
    assert "the world went away" in (run_dir / "logs" / "r1.log").read_text()
    assert summary["exit_codes"]["r1"] == 5
    assert check_run_folder(run_dir) == []


def test_two_ctrl_c_a_second_apart_during_start_up_leave_a_complete_run(
    procs: Procs, tmp_path: Path
) -> None:
    path = _config(tmp_path, "startstop", robots=1, duration_s=60)
    cli = _cli(procs, path)

    # Start-up: the world server was started; the agents have not all joined
    def started() -> Path | None:
        run_dir = _run_dir(tmp_path, "startstop")
        return (
            run_dir if run_dir is not None and (run_dir / "logs" / "world.log").exists() else None
        )

    run_dir = _wait_for(cli, started, timeout_s=120, procs=procs)
    for _ in range(2):
        os.killpg(cli.pid, signal.SIGINT)
        time.sleep(1.0)
    code = cli.wait(timeout=180)
    assert code == 130, procs.log("cli")[-3000:]
    assert check_run_folder(run_dir) == []
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] in ("ctrl-c", "interrupted")


def test_a_ctrl_c_while_an_agent_is_starting_leaves_its_map(tmp_path: Path) -> None:
    # The launcher starts an agent with SIGINT held; one sent at once, while the interpreter
    # is still starting, reaches it where it can answer: it leaves an all-unknown map
    cfg = yaml.safe_load(_config(tmp_path, "early").read_text())
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg))
    argv = [sys.executable, "-m", "robot_agent", "--world", "w0", "--robot", "r1"]
    argv += ["--connect", "tcp/127.0.0.1:9", "--run-dir", str(tmp_path)]
    child = _spawn("r1", argv, tmp_path / "r1.log", hold_sigint=True)
    try:
        os.killpg(child.proc.pid, signal.SIGINT)
        code = child.proc.wait(timeout=120)
    finally:
        if child.proc.poll() is None:
            os.killpg(child.proc.pid, signal.SIGKILL)
            child.proc.wait(timeout=10)
    log = (tmp_path / "r1.log").read_text()
    assert code == 0, log
    assert (tmp_path / "maps" / "r1.pgm").is_file(), log
    assert (tmp_path / "maps" / "r1_layers.npz").is_file()
    assert signal.pthread_sigmask(signal.SIG_BLOCK, set()) == set()  # the launcher's own mask
