"""`usar-swarm experiment --ray` on a real two-node Ray cluster started by the test.

A head and a second node (`ray start --head`, `ray start --address`, both on loopback with
ephemeral ports, each in its own process group, torn down after, with Ray's settings for a
busy host, ``RAY_ENV``) run a tiny real matrix: 4 trials spread over both nodes give the same
trajectories and figures as the same trials run without Ray (lockstep, same seeds), and no
node runs more of them at once than its CPUs hold; the second node killed while its trial
runs -> Ray runs that trial again on the head and the experiment completes, with no world
left behind; the RLlib example trains on both nodes and writes a checkpoint that loads.

Needs the ``ray`` extra: ``make test-ray`` (marked ``ray``, outside ``make test``).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.integration.conftest import REPO
from tests.integration.test_experiment import _cli as experiment_cli
from usar_swarm.apps.ray_cluster import RAY_ENV, apply_env
from usar_swarm.base.transport import free_port

pytest.importorskip("ray")

pytestmark = [pytest.mark.integration, pytest.mark.ray]

RAY = str(Path(sys.executable).with_name("ray"))
NODE_CPUS = 2  # a trial of 2 robots reserves 1.5 (training profile): one at a time per node


@dataclass
class Node:
    name: str
    proc: subprocess.Popen

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """The whole node at once (its raylet, workers, agents), as a host that dies."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)


@dataclass
class Cluster:
    address: str
    env: dict[str, str]
    head: Node | None
    worker: Node | None
    temp: Path


def _start_node(name: str, args: list[str], env: dict[str, str], log: Path) -> Node:
    with log.open("wb") as fh:
        proc = subprocess.Popen(
            [RAY, "start", "--block", "--node-ip-address", "127.0.0.1", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
    return Node(name, proc)


def _start_until_up(name: str, args: list[str], c: Cluster, count: int, tmp: Path) -> Node:
    """Start a node, tried up to 5 times. Under a heavy load a node can fail to start with
    nothing wrong: its raylet gives the dashboard agent a fixed 15 s to write its port files
    (not a setting in Ray 2.61) and aborts, and ``ray start`` exits ("timed out during
    startup"). No driver joins while a node starts: it would take the CPU the agent needs."""
    log = tmp / f"ray-{name}.log"
    for attempt in range(5):
        node = _start_node(name, args, c.env, log)
        if _wait_started(node, log) and _wait_nodes(c, count, node):
            return node
        node.kill()
        shutil.copy(log, tmp / f"ray-{name}-failed{attempt}.log")
    raise AssertionError(f"the {name} node did not come up: {log.read_text()[-2000:]}")


def _wait_started(node: Node, log: Path, timeout_s: float = 300.0) -> bool:
    """Whether ``ray start --block`` says its node is up (it exits when the node fails)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and node.alive():
        if "Ray runtime started" in log.read_text(errors="replace"):
            return True
        time.sleep(1.0)
    return False


def _wait_nodes(cluster: Cluster, count: int, node: Node, timeout_s: float = 300.0) -> bool:
    """Whether the cluster reaches ``count`` live nodes while ``node`` is up."""
    code = (
        f"import ray; ray.init(address={cluster.address!r}, log_to_driver=False); "
        "print(sum(1 for n in ray.nodes() if n['Alive']))"
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and node.alive():
        try:
            res = subprocess.run(
                [sys.executable, "-c", code],
                env=cluster.env,
                capture_output=True,
                text=True,
                timeout=max(10.0, deadline - time.monotonic()),
            )
        except subprocess.TimeoutExpired:
            return False  # a driver that cannot join within the whole wait
        lines = res.stdout.strip().splitlines()
        if lines and lines[-1] == str(count):
            return True
        time.sleep(2.0)
    return False


@pytest.fixture
def cluster(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Cluster]:
    # A short temp dir: Ray's unix sockets live under it (107-character limit)
    temp = Path(tempfile.mkdtemp(prefix="usar-ray-", dir="/tmp"))
    env = dict(
        os.environ,
        RAY_USAGE_STATS_ENABLED="0",
        RAY_AUTH_TOKEN=secrets.token_hex(32),  # Ray's token auth, this cluster's own token
        RAY_memory_monitor_refresh_ms="0",
        PYTHONUNBUFFERED="1",
    )
    apply_env(env)  # Ray's timeouts for a busy host, worlds at normal priority (docs/ray.md)
    for key in ("RAY_USAGE_STATS_ENABLED", "RAY_AUTH_TOKEN", *RAY_ENV):
        monkeypatch.setenv(key, env[key])  # the drivers the test starts join with it
    # No log monitor (the drivers do not ask for workers' logs), no autoscaler monitor (the
    # cluster is fixed): two Python processes fewer competing with a starting node's agents
    common = ["--num-cpus", str(NODE_CPUS), "--object-store-memory", str(150 * 1024**2),
              "--include-log-monitor", "false"]  # fmt: skip
    port = free_port("127.0.0.1")
    head_args = ["--head", "--port", str(port), "--temp-dir", str(temp),
                 "--include-dashboard", "false", "--no-monitor", *common]  # fmt: skip
    for flag in ("--dashboard-port", "--ray-client-server-port", "--dashboard-agent-listen-port"):
        head_args += [flag, str(free_port("127.0.0.1"))]
    c = Cluster(f"127.0.0.1:{port}", env, None, None, temp)
    try:
        c.head = _start_until_up("head", head_args, c, 1, tmp_path)
        worker_args = ["--address", c.address, *common, "--dashboard-agent-listen-port",
                       str(free_port("127.0.0.1"))]  # fmt: skip
        c.worker = _start_until_up("worker", worker_args, c, 2, tmp_path)
        yield c
    finally:
        for node in (c.worker, c.head):
            if node is not None:
                node.kill()
        shutil.rmtree(temp, ignore_errors=True)


def _experiment(tmp: Path, out: Path, *, robots: list[int], short_range: bool = False) -> Path:
    """A 12 x 12 m matrix of ``robots`` x 2 starts; ``short_range`` maps to 3 m only, so a trial
    takes some sim time (with the full range the world is known within seconds)."""
    (tmp / "world12.yaml").write_text(
        yaml.safe_dump(
            {"run": {"name": "w12"}, "world": {"size_m": [12, 12], "obstacles": {"density": 0.05}}}
        )
    )
    path = tmp / f"{out.name}.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": out.name,
                "worlds": {12: {"config": "world12.yaml", "time_limit_s": 25.0}},
                "robots": robots,
                "starts": ["bottom_left", "top_right"],
                "profiles": {"training": {}},
                "seed": {"base": 2},
                "coverage_target": 0.95,
                "overrides": {
                    "run.mode": "lockstep",
                    "run.stop_when_done": True,
                    **(
                        {"agent.mapping.max_range_m": 3.0, "agent.mapping.no_return_range_m": 3.0}
                        if short_range
                        else {}
                    ),
                },
                "jobs": 2,
                "output": str(out),
            }
        )
    )
    return path


def _on_ray(path: Path, cluster: Cluster) -> tuple[int, str]:
    """``usar-swarm experiment PATH --ray ADDRESS``: its exit code and its output."""
    res = experiment_cli(str(path), "--ray", cluster.address, timeout=900)
    return res.returncode, res.stdout + res.stderr


def _rows(out: Path) -> dict[str, dict]:
    with (out / "results.csv").open(newline="") as fh:
        return {r["trial_id"]: r for r in csv.DictReader(fh)}


def _ray_trials(out: Path) -> list[dict]:
    return [json.loads(s) for s in (out / "ray_trials.jsonl").read_text().splitlines()]


def _same_trial(a: Path, b: Path) -> None:
    """Two runs of one trial are the same run: trajectories, coverage curve, figures."""
    ta, tb = np.load(a / "trajectories.npz"), np.load(b / "trajectories.npz")
    assert sorted(ta.files) == sorted(tb.files)
    for name in ta.files:
        assert ta[name].shape == tb[name].shape and ta[name].shape[0] > 20, name
        np.testing.assert_array_equal(ta[name], tb[name])
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    for key in ("sim_time_s", "coverage", "exploration_time_s", "stop_reason"):
        assert sa[key] == sb[key], key
    # The curve's first sample (t = 0.2 s) races the robots' first scans in any two runs, with
    # or without Ray; from the first whole second on it is the run's
    ca, cb = sa["coverage_curve"], sb["coverage_curve"]
    assert len(ca) == len(cb) > 2 and ca[1:] == cb[1:]


def _procs_mentioning(text: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z" and int(entry.name) != os.getpid():
            found.append(int(entry.name))
    return found


def _ancestors(pid: int) -> set[int]:
    out = set()
    while pid > 1:
        try:
            pid = int((Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError):
            break
        out.add(pid)
    return out


def _worlds_on(node: Node, trial_prefix: str) -> list[int]:
    """World server processes of our trials that run under ``node``."""
    return [
        p
        for p in _procs_mentioning("world_server")
        if node.proc.pid in _ancestors(p) and trial_prefix in _cmdline(p)
    ]


def _cmdline(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.timeout(1500)
def test_four_trials_on_two_nodes_match_the_local_run(tmp_path: Path, cluster: Cluster) -> None:
    local_out, ray_out = tmp_path / "local", tmp_path / "onray"
    res = experiment_cli(str(_experiment(tmp_path, local_out, robots=[1, 2])), timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    code, text = _on_ray(_experiment(tmp_path, ray_out, robots=[1, 2]), cluster)
    assert code == 0, text[-3000:]

    local, onray = _rows(local_out), _rows(ray_out)
    assert len(onray) == 4 and sorted(onray) == sorted(local)
    for trial_id, row in onray.items():
        assert Path(row["run_dir"]) == ray_out / "trials" / trial_id
        _same_trial(Path(local[trial_id]["run_dir"]), Path(row["run_dir"]))
        for key in ("reached", "exploration_time_s", "coverage", "sim_time_s", "collisions"):
            assert row[key] == local[trial_id][key], (trial_id, key)
    records = _ray_trials(ray_out)
    assert [r["result"] for r in records] == ["done"] * 4
    assert len({r["node_id"] for r in records}) == 2  # spread over both nodes
    assert all(len(r["ray_starts"]) == 1 for r in records)
    # Reservations held: on each node the trials running at once never took more CPUs than
    # it has (r1 1.0, r2 1.5: the two 2-robot trials never ran side by side on one node)
    for node in {r["node_id"] for r in records}:
        spans = [(r["span"], r["cpus"]) for r in records if r["node_id"] == node]
        for (start, _), _cpus in spans:
            busy = sum(c for (a, b), c in spans if a <= start < b)
            assert busy <= NODE_CPUS, (node, spans)
    sessions = [json.loads(s) for s in (ray_out / "sessions.jsonl").read_text().splitlines()]
    assert sessions[-1]["jobs"] == "ray" and sessions[-1]["trials_run"] == 4
    assert (ray_out / "report.md").is_file()

    # Resumable as without Ray: a rerun runs nothing
    code, text = _on_ray(_experiment(tmp_path, ray_out, robots=[1, 2]), cluster)
    assert code == 0, text[-3000:]
    assert "0 to run" in " ".join(text.split())
    print(
        f"4 trials on Ray, identical to the local run; nodes {[r['node_id'][:8] for r in records]}"
    )


@pytest.mark.timeout(1200)
def test_a_node_killed_mid_trial_reruns_it(tmp_path: Path, cluster: Cluster) -> None:
    out = tmp_path / "killed"
    path = _experiment(tmp_path, out, robots=[2], short_range=True)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "usar_swarm.apps.cli",
            "experiment",
            str(path),
            "--ray",
            cluster.address,
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=cluster.env,
        start_new_session=True,
    )
    try:
        # Wait for the second node's trial to be running: its world has a clock past 0
        deadline = time.monotonic() + 240
        victim: str | None = None
        while time.monotonic() < deadline and victim is None:
            for pid in _worlds_on(cluster.worker, "usar-training-w12"):
                run_dir = Path(_cmdline(pid).split("--run-dir ", 1)[1].split()[0])
                if (run_dir / "events.jsonl").is_file():
                    victim = run_dir.name
            time.sleep(0.5)
        assert victim is not None, "no trial started on the second node"
        time.sleep(3.0)
        assert _worlds_on(cluster.worker, victim), "the trial ended before the kill"
        cluster.worker.kill()
        output, _ = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, output[-3000:]
    rows = _rows(out)
    assert len(rows) == 2 and victim in rows
    records = {r["trial_id"]: r for r in _ray_trials(out)}
    # Ray ran the victim twice: first on the killed node, then on the head
    starts = records[victim]["ray_starts"]
    assert len(starts) == 2 and starts[0] != starts[1] == records[victim]["node_id"]
    assert records[victim]["result"] == "done" and records[victim]["attempt"] == 1
    other = next(t for t in rows if t != victim)
    assert len(records[other]["ray_starts"]) == 1
    summary = json.loads((out / "trials" / victim / "summary.json").read_text())
    assert summary["sim_time_s"] > 0 and summary["agents_joined"]
    # The reaper took the killed node's world and agents down with it
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and _procs_mentioning(f"usar-{victim}-"):
        time.sleep(0.5)
    assert _procs_mentioning(f"usar-{victim}-") == []
    print(f"node killed during {victim}: Ray ran it again on {starts[1][:8]}, experiment done")


@pytest.mark.timeout(2400)
def test_rllib_example_trains_on_two_env_runners(tmp_path: Path, cluster: Cluster) -> None:
    """2 PPO iterations with 2 env runners on the two-node cluster, each owning its world; a
    checkpoint that loads."""
    out = tmp_path / "rllib"
    argv = [sys.executable, str(REPO / "examples" / "rllib_train.py"), "--iterations", "2",
            "--env-runners", "2", "--address", cluster.address, "--out", str(out)]  # fmt: skip
    res = subprocess.run(
        argv, cwd=REPO, capture_output=True, text=True, timeout=1800, env=cluster.env,
        start_new_session=True,
    )  # fmt: skip
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    figures = json.loads((out / "train.json").read_text())
    assert [h["iteration"] for h in figures["history"]] == [1, 2]
    steps = [h["env_steps"] for h in figures["history"]]
    assert steps[0] >= 32 and steps[1] >= steps[0] + 32  # --batch 32 env steps an iteration
    assert figures["env_steps_per_s"] > 0
    assert res.stdout.strip().splitlines()[-1].startswith("env_steps_per_s=")

    # Each env runner launched its own world, on a router of its own
    configs = sorted(out.glob("worlds/runner*/*/config.yaml"))
    assert [p.parts[-3] for p in configs] == ["runner1-0", "runner2-0"]
    listens = [yaml.safe_load(p.read_text())["zenoh"]["listen"][0] for p in configs]
    assert len(set(listens)) == 2 and all(e.startswith("tcp/127.0.0.1:") for e in listens)
    assert _procs_mentioning(str(out)) == []

    # The checkpoint holds the shared policy: it loads and scores an observation
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    from usar_swarm.apps.policy import observation_space

    module = RLModule.from_checkpoint(
        out / "checkpoint" / "learner_group" / "learner" / "rl_module" / "shared"
    )
    space = observation_space(shape=(12, 12), k=4, teammates=1)
    sample = space.sample()
    sample["action_mask"][:] = [1, 1, 0, 0]
    batch = {k: torch.as_tensor(np.asarray(v))[None] for k, v in sample.items()}
    logits = module.forward_inference({Columns.OBS: batch})[Columns.ACTION_DIST_INPUTS]
    assert logits.shape == (1, 4)
    assert torch.isfinite(logits[0, :2]).all() and (logits[0, 2:] < -1e8).all()
    print(f"rllib 2 runners: {json.dumps({k: v for k, v in figures.items() if k != 'history'})}")
