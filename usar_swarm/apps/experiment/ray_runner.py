"""Run an experiment's trials as Ray tasks (``usar-swarm experiment CONFIG --ray [ADDRESS]``).

Each trial is one task: on the node Ray picks it launches the trial's world and agents
(``usar_swarm.apps.launcher.launch``, which gives every world its own router on a free
loopback port, so trials sharing a node never share an endpoint and a world's Zenoh traffic
never leaves its node), watches them to their end in a temporary folder of that node, and
returns the trial folder packed as a tar archive with its summary. The driver unpacks it into
``trials/<id>/`` of the experiment folder and appends the row, exactly as the local runner
does, so a rerun with or without ``--ray`` resumes the same experiment.

A task reserves ``trial_cpus`` CPUs (from the team size and the profile), is spread over the
nodes, and is retried once by Ray when its worker or node dies (``max_retries=1``; an error
raised by the trial itself is not retried by Ray: a trial whose agent crashed comes back as a
result and is tried once more by the driver, as locally). The world and agent processes sit in
their own process groups; a small reaper process per task kills them when the task's worker
goes away without tearing them down (a node killed mid-trial leaves no orphan world).

Every node needs usar-swarm (with the ``ray`` extra) installed and the files the run configs
name at the same paths, as for any Ray job (or a ``runtime_env``).
"""

from __future__ import annotations

import datetime as dt
import io
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console

from usar_swarm.apps import ray_cluster
from usar_swarm.apps.experiment.config import ExperimentConfig
from usar_swarm.apps.experiment.results import (
    append_result,
    clear_trial_dir,
    ended_by_itself,
    result_row,
    trial_dir,
)
from usar_swarm.apps.experiment.runner import (
    ATTEMPTS,
    CRASH_GRACE_S,
    POLL_S,
    SessionResult,
    code_version,
    finished_elsewhere,
    finished_line,
    log_session,
    open_session,
)
from usar_swarm.apps.experiment.trials import Trial, trial_config
from usar_swarm.base.config import Config

RAY_EXTRA_HINT = f"--ray {ray_cluster.RAY_EXTRA_HINT}"


def trial_cpus(trial: Trial) -> float:
    """The CPUs a trial's task reserves: its world server and one agent per robot."""
    return ray_cluster.world_cpus(trial.robots, trial.profile)


def ray_trials_path(out_dir: Path) -> Path:
    return out_dir / "ray_trials.jsonl"


def read_ray_trials(out_dir: Path) -> list[dict[str, Any]]:
    """One line per trial attempt that came back from Ray: node, Ray's attempts, wall time."""
    path = ray_trials_path(out_dir)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# --------------------------------------------------------------------------- on the node

# Kills the given process groups once its stdin closes without "done": the task's worker
# exited without tearing its trial down (node killed, worker crashed, force-cancelled)
_REAPER = """
import os, signal, sys
groups = [int(a) for a in sys.argv[1:]]
if sys.stdin.read() != "done":
    for g in groups:
        try:
            os.killpg(g, signal.SIGKILL)
        except OSError:
            pass
"""


def _pack(run_dir: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(run_dir, arcname=".")
    return buf.getvalue()


def _unpack(archive: bytes, run_dir: Path) -> None:
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        tar.extractall(run_dir, filter="data")


def run_trial_here(cfg: Config, run_dir: Path) -> list[str]:
    """Launch a trial's world and agents in ``run_dir``, watch them to their end, tear them
    down; the agents that exited with an error. A reaper guards the process groups."""
    from usar_swarm.apps.launcher import launch
    from usar_swarm.apps.watcher import RunWatcher

    watch = RunWatcher(
        launch(cfg, run_dir=run_dir), stop_on_crash=True, crash_grace_s=CRASH_GRACE_S
    )
    reaper = guard_groups([c.proc.pid for c in watch.run.handle.children])
    try:
        while not watch.poll():
            time.sleep(POLL_S)
    finally:
        watch.close()
        release(reaper)
    return watch.run.dead_agents


def guard_groups(groups: list[int]) -> subprocess.Popen:
    """A reaper (in a session of its own) that SIGKILLs ``groups`` if this process dies
    before ``release``: its stdin is a pipe from us, closed by the kernel when we go."""
    return subprocess.Popen(
        [sys.executable, "-c", _REAPER, *map(str, groups)],
        stdin=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def release(reaper: subprocess.Popen) -> None:
    """The groups were torn down by us: the reaper exits without killing anything."""
    assert reaper.stdin is not None
    reaper.stdin.write("done")
    reaper.stdin.close()
    reaper.wait(timeout=30)


def trial_task(trial: Trial, cfg: Config, ledger: Any = None) -> dict[str, Any]:
    """The body of a trial's Ray task: run it in a temporary folder of this node, return the
    packed folder, its summary and where it ran."""
    import ray

    from usar_swarm.apps.experiment.results import read_summary

    node = ray.get_runtime_context().get_node_id()
    if ledger is not None:
        # Not waited for: a task blocked in ray.get gives its CPUs back to the node and takes
        # them again when it wakes, whether they are free or not, and so would share them
        # with the next trial. The driver asks the ledger only after this task has ended.
        ledger.started.remote(trial.id, node)
    work = Path(tempfile.mkdtemp(prefix=f"usar-{trial.id}-"))
    try:
        run_dir = work / trial.id
        (run_dir / "logs").mkdir(parents=True)
        cfg = cfg.model_copy(deep=True)
        cfg.run.out_dir = work
        t0, began = time.monotonic(), time.time()
        dead = run_trial_here(cfg, run_dir)
        return {
            "trial_id": trial.id,
            "node_id": node,
            "wall_s": time.monotonic() - t0,
            "span": [began, time.time()],  # on the node's clock
            "dead_agents": dead,
            "summary": read_summary(run_dir),
            "archive": _pack(run_dir),
        }
    finally:
        shutil.rmtree(work, ignore_errors=True)


class Ledger:
    """A Ray actor on the driver's node: which node each trial attempt started on."""

    def __init__(self) -> None:
        self.starts: dict[str, list[str]] = {}

    def started(self, trial_id: str, node_id: str) -> None:
        self.starts.setdefault(trial_id, []).append(node_id)

    def all(self) -> dict[str, list[str]]:
        return self.starts


# --------------------------------------------------------------------------- the driver


@dataclass
class _Flight:
    trial: Trial
    attempt: int  # the driver's attempt (a crashed agent); Ray's node retries are inside one
    ref: Any


def run_experiment_ray(
    exp: ExperimentConfig, trials: list[Trial], *, address: str | None, console: Console
) -> SessionResult:
    """``run_experiment`` with every trial a Ray task (see the module); ``address`` names the
    cluster (None: ``ray.init()``'s default, a running local cluster or a new one)."""
    ray = ray_cluster.connect(address)
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    out_dir = exp.out_dir
    todo, result = open_session(exp, trials)
    started_at, code = dt.datetime.now().isoformat(timespec="seconds"), code_version()
    t0 = time.monotonic()
    here = ray.get_runtime_context().get_node_id()
    ledger = (
        ray.remote(Ledger)
        .options(num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=False))
        .remote()
    )
    task = ray.remote(trial_task)
    cluster = ray.cluster_resources()
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    console.print(
        f"experiment [bold]{exp.name}[/bold] on Ray ({len(nodes)} nodes, "
        f"{cluster.get('CPU', 0):g} CPUs): {len(trials)} trials, {len(todo.done)} done, "
        f"{len(todo.recovered)} recovered, {len(todo.todo)} to run -> {out_dir}"
    )

    def submit(trial: Trial, attempt: int) -> _Flight:
        cfg = trial_config(exp, trial, run_dir=trial_dir(out_dir, trial))
        ref = task.options(
            num_cpus=trial_cpus(trial),
            max_retries=1,
            retry_exceptions=False,
            scheduling_strategy="SPREAD",
            name=f"trial {trial.id}",
        ).remote(trial, cfg, ledger)
        return _Flight(trial, attempt, ref)

    flights: list[_Flight] = []
    for trial in todo.todo:
        if finished_elsewhere(out_dir, trial):
            result.skipped += 1
            continue
        flights.append(submit(trial, 1))
    try:
        while flights:
            ready, _ = ray.wait([f.ref for f in flights], num_returns=1, timeout=POLL_S * 4)
            for ref in ready:
                flight = next(f for f in flights if f.ref == ref)
                flights.remove(flight)
                retry = _collect(ray, exp, flight, ledger, result, console)
                if retry:
                    flights.append(submit(flight.trial, flight.attempt + 1))
    except KeyboardInterrupt:
        result.interrupted = True
        console.print("stopping (Ctrl-C): cancelling the running trials...")
        for f in flights:
            ray.cancel(f.ref, force=True)
    finally:
        result.wall_s = time.monotonic() - t0
        log_session(
            out_dir, result, started_at=started_at, code=code, jobs="ray", ray_nodes=len(nodes)
        )
    return result


def _collect(
    ray: Any,
    exp: ExperimentConfig,
    flight: _Flight,
    ledger: Any,
    result: SessionResult,
    console: Console,
) -> bool:
    """Take a finished task's trial in; True when it is to be run once more."""
    trial = flight.trial
    out_dir = exp.out_dir
    try:
        starts = ray.get(ledger.all.remote(), timeout=300).get(trial.id, [])
    except Exception:
        starts = []
    try:
        back = ray.get(flight.ref)
    except Exception as exc:  # the task failed on both tries (nodes died), or raised
        why = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        entry = {"trial_id": trial.id, "attempt": flight.attempt, "ray_starts": starts}
        _record(out_dir, {**entry, "result": why})
        return _retry_or_fail(exp, flight, why, result, console)
    run_dir = clear_trial_dir(out_dir, trial)
    _unpack(back["archive"], run_dir)
    summary = back["summary"]
    record = {
        "trial_id": trial.id,
        "attempt": flight.attempt,
        "node_id": back["node_id"],
        "ray_starts": starts,
        "wall_s": round(back["wall_s"], 2),
        "span": [round(t, 2) for t in back["span"]],
        "cpus": trial_cpus(trial),
    }
    if summary is not None and ended_by_itself(summary) and not back["dead_agents"]:
        row = result_row(trial, summary, run_dir=run_dir, wall_s=back["wall_s"])
        append_result(out_dir, row)
        _record(out_dir, {**record, "result": "done"})
        result.ran += 1
        result.ran_ids.append(trial.id)
        retried = f" (Ray ran it {len(starts)} times)" if len(starts) > 1 else ""
        console.print(finished_line(exp, row) + f", node {back['node_id'][:8]}{retried}")
        return False
    dead = back["dead_agents"]
    why = f"{', '.join(dead)} exited with an error" if dead else _reason(summary)
    _record(out_dir, {**record, "result": why})
    return _retry_or_fail(exp, flight, why, result, console)


def _reason(summary: dict | None) -> str:
    return str(summary.get("stop_reason")) if summary else "no summary"


def _retry_or_fail(
    exp: ExperimentConfig, flight: _Flight, why: str, result: SessionResult, console: Console
) -> bool:
    """A trial that did not give a result: True to run it once more, else counted failed."""
    trial = flight.trial
    if flight.attempt < ATTEMPTS:
        console.print(f"{trial.id}: [yellow]{why}[/yellow]; trying again")
        return True
    result.failed.append(trial.id)
    console.print(f"{trial.id}: [red]failed[/red] ({why}); see {trial_dir(exp.out_dir, trial)}")
    return False


def _record(out_dir: Path, entry: dict[str, Any]) -> None:
    with ray_trials_path(out_dir).open("a") as fh:
        fh.write(json.dumps(entry) + "\n")
