"""Run an experiment's trials, ``jobs`` at a time, each a launched world with its agents.

The runner is the process shell around the pure parts (trials, results, eta): it launches
each trial through ``usar_swarm.apps.launcher`` into its own folder (the launcher picks free router
ports, so trials never share an endpoint), polls them, appends each finished trial's row, and
on Ctrl-C tears every running trial down before returning. Everything it needs to resume is in
the experiment folder, so a rerun is the same command.
"""

from __future__ import annotations

import datetime as dt
import json
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from usar_swarm.apps.experiment.config import ExperimentConfig
from usar_swarm.apps.experiment.eta import Running, remaining_wall_s
from usar_swarm.apps.experiment.results import (
    Plan,
    append_result,
    clear_trial_dir,
    ended_by_itself,
    plan,
    read_results,
    read_summary,
    result_row,
    trial_dir,
)
from usar_swarm.apps.experiment.trials import Trial, trial_config
from usar_swarm.apps.launcher import launch
from usar_swarm.apps.watcher import RunWatcher

POLL_S = 0.5
CRASH_GRACE_S = 20.0  # wall seconds a world may take to stop after one of its agents crashed
ATTEMPTS = 2  # a trial that fails to run to its end is tried once more (start-up under load)


@dataclass
class _Active:
    trial: Trial
    watch: RunWatcher
    started: float
    attempt: int

    @property
    def run_dir(self) -> Path:
        return self.watch.run.run_dir


@dataclass
class SessionResult:
    """What one invocation did."""

    ran: int = 0
    ran_ids: list[str] = field(default_factory=list)
    recovered: int = 0
    skipped: int = 0
    failed: list[str] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0


class _CtrlC:
    """Ctrl-C as a flag that the loop reads between steps: an interrupt in the middle of a
    launch would otherwise lose the handle of a half-started trial (and leave its processes
    running). A second Ctrl-C during teardown is absorbed the same way."""

    def __init__(self, previous: object = None) -> None:
        self.hit = False
        self.previous = previous

    @classmethod
    def install(cls) -> _CtrlC:
        if threading.current_thread() is not threading.main_thread():
            return cls()
        flag = cls()
        flag.previous = signal.signal(signal.SIGINT, flag._on_signal)
        return flag

    def _on_signal(self, signum: int, frame: object) -> None:
        self.hit = True

    def restore(self) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)  # type: ignore[arg-type]


def finished_elsewhere(out_dir: Path, trial: Trial) -> bool:
    """Whether results.csv has a row for ``trial`` already: sessions may share a folder."""
    return any(r["trial_id"] == trial.id for r in read_results(out_dir))


def sessions_path(out_dir: Path) -> Path:
    return out_dir / "sessions.jsonl"


def read_sessions(out_dir: Path) -> list[dict]:
    path = sessions_path(out_dir)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def code_version() -> str | None:
    """The git commit of the code that runs the trials, ``-dirty`` when tracked files differ
    from it; None outside a git checkout (an installed wheel)."""
    repo = Path(__file__).resolve().parents[3]
    try:
        head = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", str(repo), "diff", "--quiet", "HEAD", "--"], timeout=10
        ).returncode
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "")


def log_session(
    out_dir: Path,
    result: SessionResult,
    *,
    started_at: str,
    code: str | None,
    jobs: int | str,
    **extra: object,
) -> None:
    """Append one invocation's line to ``sessions.jsonl`` (the report's matrix wall time, and
    the commit its trials ran on, taken when it started)."""
    entry = {
        "started": started_at,
        "code": code,
        "wall_s": round(result.wall_s, 1),
        "jobs": jobs,
        "trials_run": result.ran,
        "trial_ids": result.ran_ids,
        "failed": result.failed,
        "interrupted": result.interrupted,
        **extra,
    }
    with sessions_path(out_dir).open("a") as fh:
        fh.write(json.dumps(entry) + "\n")


def finished_line(exp: ExperimentConfig, row: dict) -> str:
    """The console line of a finished trial."""
    t = row["exploration_time_s"]
    reached = (
        f"{exp.coverage_target:.0%} at {t:.0f} s"
        if t != ""
        else f"[red]not reached[/red] ({row['coverage']:.1%})"
    )
    return (
        f"{row['trial_id']}: {reached}, sim {row['sim_time_s']:.0f} s, wall {row['wall_s']:.0f} s"
    )


def format_s(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def check_configs(exp: ExperimentConfig, trials: list[Trial]) -> None:
    """Build every trial's run config once, so a bad override stops the experiment before the
    first trial rather than in the middle of the matrix (raises ConfigError)."""
    for trial in trials:
        trial_config(exp, trial, run_dir=trial_dir(exp.out_dir, trial))


def _start(exp: ExperimentConfig, trial: Trial, attempt: int) -> _Active:
    run_dir = clear_trial_dir(exp.out_dir, trial)
    cfg = trial_config(exp, trial, run_dir=run_dir)
    # An agent that exits with an error leaves a lockstep world waiting for its answers: the
    # watcher asks the world to stop (its run can no longer be a result)
    watch = RunWatcher(
        launch(cfg, run_dir=run_dir), stop_on_crash=True, crash_grace_s=CRASH_GRACE_S
    )
    return _Active(trial, watch, time.monotonic(), attempt)


def _why(active: _Active, summary: dict | None) -> str:
    dead = active.watch.run.dead_agents
    if dead:
        return f"{', '.join(dead)} exited with an error"
    return str(summary.get("stop_reason")) if summary else "no summary"


def open_session(exp: ExperimentConfig, trials: list[Trial]) -> tuple[Plan, SessionResult]:
    """The start of an invocation: the folder and its ``experiment.yaml``, what is left to
    run, and the rows of trials whose summary outlived their row put back."""
    out_dir = exp.out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "experiment.yaml").write_text(
        yaml.safe_dump(exp.model_dump(mode="json"), sort_keys=False)
    )
    todo = plan(trials, out_dir)
    for _, row in todo.recovered:
        append_result(out_dir, row)
    return todo, SessionResult(recovered=len(todo.recovered), skipped=len(todo.done))


def run_experiment(
    exp: ExperimentConfig, trials: list[Trial], *, jobs: int, console: Console
) -> SessionResult:
    """Run what is left of ``trials`` (see ``results.plan``); returns when all are done or on
    Ctrl-C, with every child process gone either way."""
    out_dir = exp.out_dir
    todo, result = open_session(exp, trials)
    reference = exp.reference.times_s
    pending: list[tuple[Trial, int]] = [(t, 1) for t in todo.todo]
    active: list[_Active] = []
    t0 = time.monotonic()
    started_at, code = dt.datetime.now().isoformat(timespec="seconds"), code_version()
    console.print(
        f"experiment [bold]{exp.name}[/bold]: {len(trials)} trials, {len(todo.done)} done, "
        f"{len(todo.recovered)} recovered, {len(pending)} to run, {jobs} at a time -> {out_dir}"
    )
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta {task.fields[eta]}  {task.fields[info]}"),
        console=console,
    )
    ctrl_c = _CtrlC.install()
    try:
        with progress:
            task = progress.add_task(
                exp.name,
                total=len(trials),
                eta="?",
                info="",
                completed=len(todo.done) + len(todo.recovered),
            )
            while (pending or active) and not ctrl_c.hit:
                # Start trials while a job slot is free
                while pending and len(active) < jobs and not ctrl_c.hit:
                    trial, attempt = pending.pop(0)
                    if attempt == 1 and finished_elsewhere(out_dir, trial):
                        # another session on this folder (a second shell, `--only`) ran it
                        result.skipped += 1
                        progress.advance(task)
                        continue
                    active.append(_start(exp, trial, attempt))

                # Collect trials whose world has ended, or that lost an agent (a crashed agent
                # leaves a lockstep world waiting; its run can no longer be a result)
                for a in [a for a in active if a.watch.poll()]:
                    active.remove(a)
                    a.watch.close()
                    wall = time.monotonic() - a.started
                    summary = read_summary(a.run_dir)
                    if summary is not None and ended_by_itself(summary):
                        row = result_row(a.trial, summary, run_dir=a.run_dir, wall_s=wall)
                        append_result(out_dir, row)
                        result.ran += 1
                        result.ran_ids.append(a.trial.id)
                        progress.advance(task)
                        console.print(finished_line(exp, row))
                    elif a.attempt < ATTEMPTS:
                        why = _why(a, summary)
                        console.print(f"{a.trial.id}: [yellow]{why}[/yellow]; trying again")
                        pending.append((a.trial, a.attempt + 1))
                    else:
                        result.failed.append(a.trial.id)
                        console.print(
                            f"{a.trial.id}: [red]failed[/red] ({_why(a, summary)}); "
                            f"see {a.run_dir}/logs"
                        )
                        progress.advance(task)

                running = [
                    Running(a.trial, a.watch.run.latest.stamp if a.watch.run.latest else 0.0)
                    for a in active
                ]
                eta = remaining_wall_s(
                    pending=[t for t, _ in pending],
                    running=running,
                    rows=read_results(out_dir),
                    reference=reference,
                    jobs=jobs,
                )
                info = "  ".join(f"{r.trial.id} {r.sim_s:.0f}s" for r in running)
                progress.update(task, eta=format_s(eta), info=info)
                time.sleep(POLL_S)
    except KeyboardInterrupt:  # only when not on the main thread (no handler installed)
        ctrl_c.hit = True
    finally:
        if ctrl_c.hit:
            result.interrupted = True
            console.print("stopping (Ctrl-C): tearing the running trials down...")
        try:
            for a in active:
                a.watch.close()
        finally:
            ctrl_c.restore()
        result.wall_s = time.monotonic() - t0
        log_session(out_dir, result, started_at=started_at, code=code, jobs=jobs)
    return result
