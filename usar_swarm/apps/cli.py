"""The ``usar-swarm`` command line.

Examples::

    usar-swarm run configs/demo.yaml
    usar-swarm run configs/world_30x30.yaml --robots 4 --seed 3 --mode lockstep --duration 120
    usar-swarm run configs/demo.yaml --set sensors.lidar.backend=embree
    usar-swarm run configs/world_20x20.yaml --mode lockstep --until-coverage 0.95 --time-limit 600
    usar-swarm run configs/building_30x30.yaml --set world.victims.count=5 --until-victims 5
    usar-swarm world save configs/world_20x20.yaml world20.json

The base is imported at the top; each command imports its application (launcher, evals,
experiment, benchmark: PyBullet, numba kernels, matplotlib) in its own body, so that
``--help``, ``inject`` and ``reset`` answer without loading a simulator.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated, Any

import typer
import yaml
from rich.console import Console
from zenoh import ZError

from usar_swarm.apps.record.commands import register as register_record_commands
from usar_swarm.base import keys
from usar_swarm.base.access import CONTROL
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.config import Config, ConfigError, robot_model
from usar_swarm.base.config.profiles import load_config_with_profile
from usar_swarm.base.credentials import CredentialsError, Login, login_path, read_login
from usar_swarm.base.messages import Control, WorldStats
from usar_swarm.base.transport import ZenohOptions, open_session

if TYPE_CHECKING:
    from usar_swarm.apps.watcher import RunWatcher, WatchedRun

app = typer.Typer(
    help="usar-swarm: multi-robot USAR exploration simulator (PyBullet + KISS-ICP + Zenoh).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
world_app = typer.Typer(help="Generate, save and inspect worlds.", no_args_is_help=True)
app.add_typer(world_app, name="world")
eval_app = typer.Typer(help="Evaluations that print their figures.", no_args_is_help=True)
app.add_typer(eval_app, name="eval")
console = Console(stderr=True)
EXIT_WORLD_DIED = 4  # the world server died: summary.json says which results are missing


def _parse_sets(sets: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in sets:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY.PATH=VALUE")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            reason = str(exc).splitlines()[0]
            raise ConfigError(f"--set {item!r}: the value is not YAML ({reason})") from exc
    return out


@contextlib.contextmanager
def config_errors_exit() -> Iterator[None]:
    """The one exit for a config that cannot be used: a ``ConfigError`` raised in the block is
    printed under "config error" and exits 2. Load every config inside it, before anything
    starts."""
    try:
        yield
    except ConfigError as exc:
        typer.echo(f"config error\n{exc}", err=True)
        raise typer.Exit(2) from exc


def load_or_exit(
    config: Path | None, overrides: dict[str, Any], *, profile: str | None = None
) -> Config:
    """Load a config (with a profile laid over it), or exit 2 (``config_errors_exit``)."""
    with config_errors_exit():
        return load_config_with_profile(config, profile=profile, overrides=overrides)


def _check_writable(folder: Path, key: str) -> None:
    """The results folder can be made and written to, before any process starts."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ConfigError(f"{key}: cannot write to {folder} ({exc.strerror or exc})") from exc


def _progress_info(run: WatchedRun, stats: WorldStats, *, episode: bool = False) -> str:
    """A run's progress line from its latest stats."""
    info = (
        (f"ep {stats.episode}  " if episode else "")
        + f"sim {stats.stamp:6.1f}s  rtf {stats.rtf:5.2f}  "
        + f"alive {len(stats.alive)}/{len(stats.expected)}"
    )
    if run.dead_agents:
        info += f"  [red]exited: {', '.join(run.dead_agents)}[/red]"
    return info


def _say_stopping() -> None:
    console.print("stopping (Ctrl-C)...")


@app.command()
def run(
    config: Annotated[Path, typer.Argument(help="run config YAML")] = Path("configs/demo.yaml"),
    robots: Annotated[int | None, typer.Option("--robots", help="team size")] = None,
    seed: Annotated[int | None, typer.Option("--seed")] = None,
    mode: Annotated[str | None, typer.Option("--mode", help="realtime | fast | lockstep")] = None,
    duration: Annotated[float | None, typer.Option("--duration", help="sim seconds")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="parent folder of run folders")] = None,
    waypoints: Annotated[
        Path | None, typer.Option("--waypoints", help="waypoint file in the seed's format")
    ] = None,
    sets: Annotated[list[str], typer.Option("--set", help="override KEY.PATH=VALUE")] = [],  # noqa: B006
    until_coverage: Annotated[
        float | None,
        typer.Option("--until-coverage", help="stop when the team's coverage reaches this share"),
    ] = None,
    time_limit: Annotated[
        float | None, typer.Option("--time-limit", help="sim seconds at most (= --duration)")
    ] = None,
    until_victims: Annotated[
        int | None, typer.Option("--until-victims", help="stop when the team has found N victims")
    ] = None,
    worlds: Annotated[
        int, typer.Option("--worlds", min=1, help="K isolated worlds w0..w{K-1}, seeds seed+k")
    ] = 1,
    profile: Annotated[
        str | None,
        typer.Option("--profile", help="full | training | a profile YAML, over the config"),
    ] = None,
    record: Annotated[
        bool, typer.Option("--record", help="record every message to <run>/record.mcap")
    ] = False,
    view: Annotated[bool, typer.Option("--view", help="watch the run in the Rerun viewer")] = False,
) -> None:
    """Launch a world server plus one robot-agent process per robot and run to the end.

    `--profile training` lays usar_swarm/assets/profiles/training.yaml over the config (explicit
    `--set` and options still win), as `usar-swarm experiment` and `bench` do.

    With `--worlds K` K worlds run side by side on one Zenoh network (one router, keys under
    usar/w<k>/), each in its own sub-folder of the run folder.

    `--record` writes every message of the world (the radio's included) to
    <run>/record.mcap (`usar-swarm replay`, `usar-swarm export ros2`); `--view` starts
    `usar-swarm view` on the run."""
    from usar_swarm.apps.launcher import launch, progress_bar
    from usar_swarm.apps.record.attach import attach
    from usar_swarm.apps.watcher import RunWatcher

    with config_errors_exit():
        overrides = _parse_sets(sets)
    for key, value in (
        ("robots.count", robots),
        ("run.seed", seed),
        ("run.mode", mode),
        ("run.duration_s", duration),
        ("run.out_dir", out),
        ("agent.waypoints_file", waypoints),
        ("run.until_coverage", until_coverage),
        ("run.duration_s", time_limit),
        ("run.until_victims", until_victims),
    ):
        if value is not None:
            overrides[key] = str(value.resolve()) if isinstance(value, Path) else value
    if waypoints is not None:
        overrides["agent.behaviour"] = "waypoints"
    cfg = load_or_exit(config, overrides, profile=profile)
    with config_errors_exit():
        _check_writable(cfg.run.out_dir, "run.out_dir (--out)")
    _preflight_worlds(cfg, worlds)
    if worlds > 1:
        if record or view:
            console.print("--record and --view watch one world: run without --worlds")
            raise typer.Exit(2)
        _run_worlds(cfg, worlds)
        return

    with RunWatcher(launch(cfg)) as watch:
        handle = watch.run.handle
        console.print(f"run folder [bold]{handle.run_dir}[/bold], router {handle.endpoint}")
        _print_login(handle.credentials)
        clients = attach(handle, record=record, view=view, console=console)
        with clients, progress_bar(console) as progress:
            task = progress.add_task("starting", total=cfg.run.duration_s, info="")

            def show(w: RunWatcher) -> None:
                stats = w.run.latest
                if stats is not None:
                    info = _progress_info(w.run, stats)
                    progress.update(task, completed=stats.stamp, description=stats.state, info=info)

            outcome = watch.wait(on_poll=show, on_interrupt=_say_stopping)
            codes = watch.close()  # the agents' last maps are recorded before the file ends
    summary_path = handle.run_dir / "summary.json"
    if not summary_path.is_file():
        from usar_swarm.apps.salvage import write_incomplete_summary

        lost = write_incomplete_summary(watch.run, cfg, codes)
        console.print(
            f"[red]{lost['stop_reason']}[/red]; missing: {', '.join(lost['incomplete']['missing'])}"
        )
        console.print(f"see {summary_path} and {handle.run_dir}/logs")
        print(handle.run_dir)
        raise typer.Exit(130 if outcome.interrupted else EXIT_WORLD_DIED)
    summary = json.loads(summary_path.read_text())
    console.print(
        f"sim {summary['sim_time_s']:.1f} s in {summary['wall_time_s']:.1f} s wall "
        f"(rtf {summary['rtf']:.2f}); exit codes {codes}"
    )
    _print_outcome(summary, target=cfg.run.until_coverage is not None)
    console.print(f"picture: {handle.run_dir / 'world.png'}")
    print(handle.run_dir)
    if watch.run.restarts:
        restarted = ", ".join(f"{n} (exit {c})" for n, c in watch.run.restarts)
        console.print(f"agents restarted: {restarted}")
    failed = {n: c for n, c in codes.items() if c not in (0, None)}
    if outcome.interrupted:  # what Ctrl-C stopped is not a failure
        raise typer.Exit(130)
    if failed:
        console.print(f"[red]processes failed[/red]: {failed}; see {handle.run_dir}/logs")
        raise typer.Exit(1)


def _print_outcome(summary: dict[str, Any], *, target: bool, indent: str = "") -> None:
    """Coverage (against the target only when the run had one), the stop reason, and each
    robot's distance, collisions and explored share."""
    if "coverage" in summary:
        line = f"coverage {summary['coverage']:.1%}"
        if target:
            reached = summary.get("exploration_time_s")
            line += f" (target {summary['coverage_target']:.0%} " + (
                f"reached at {reached:.1f} s)" if reached is not None else "not reached)"
            )
        console.print(f"{indent}{line}; stop: {summary['stop_reason']}")
    else:
        console.print(f"{indent}stop: {summary['stop_reason']}")
    for name, r in sorted(summary["robots"].items(), key=lambda kv: _natural(kv[0])):
        share = f", explored {r['explored_share']:.1%}" if "explored_share" in r else ""
        console.print(
            f"{indent}  {name}: {r['distance_m']:.1f} m, collisions {r['collisions']}{share}"
        )
    if summary.get("victims") is not None:
        console.print(f"{indent}{victims_line(summary['victims'])}")


def victims_line(v: dict[str, Any]) -> str:
    """The victims' figures in one line."""

    def secs(t: float | None) -> str:
        return "not reached" if t is None else f"{t:.1f} s"

    err = v["localization_error_mean_m"]
    errs = "n/a" if err is None else f"mean {err:.2f} m, max {v['localization_error_max_m']:.2f} m"
    cam = [e["sensor_error_m"] for e in v["per_victim"].values() if e.get("sensor_error_m")]
    if cam:
        errs += f" (the camera alone: {sum(cam) / len(cam):.2f} m)"
    return (
        f"victims found {v['found']}/{v['count']}, all found: {secs(v['time_to_find_all_s'])}, "
        f"all known to every robot: {secs(v['time_all_known_to_all_s'])}; localization error "
        f"{errs}; false detections {v['false_detections']} "
        f"(sensor false positives {v['sensor_false_positives']})"
    )


def _natural(name: str) -> tuple[str, int]:
    """r2 before r10."""
    stem = name.rstrip("0123456789")
    digits = name[len(stem) :]
    return (stem, int(digits) if digits else -1)


def _preflight_worlds(cfg: Config, worlds: int) -> None:
    """Make each world once before anything starts: a setting its generator cannot meet is a
    config error (exit 2, naming the key), and the printout says what each world holds."""
    from world_server.world import WorldSpec, describe_world, generate_world, start_poses

    radius = robot_model(cfg).radius_m
    for k in range(worlds):
        with config_errors_exit():
            if cfg.world.file is not None:
                spec = WorldSpec.load(cfg.world.file)
            else:
                spec = generate_world(cfg.world, seed=cfg.world_seed + k, robot_radius_m=radius)
                console.print(describe_world(spec))
            start_poses(cfg.robots, spec, robot_radius_m=radius)  # the team fits


def _run_worlds(cfg: Config, worlds: int) -> None:
    """``run --worlds K``: launch, show every world's progress, tear all down."""
    from usar_swarm.apps.launcher import launch_worlds, progress_bar
    from usar_swarm.apps.watcher import RunWatcher

    handle = launch_worlds(cfg, worlds=worlds)
    with RunWatcher(handle) as watch:
        console.print(
            f"run folder [bold]{handle.run_dir}[/bold], router {handle.endpoint}, "
            f"worlds {', '.join(r.world for r in handle.runs)}"
        )
        _print_login(handle.credentials)
        with progress_bar(console) as progress:
            tasks = [
                progress.add_task(f"{r.world} starting", total=cfg.run.duration_s, info="")
                for r in handle.runs
            ]

            def show(w: RunWatcher) -> None:
                for run, task in zip(w.runs, tasks, strict=True):
                    stats = run.latest
                    if stats is None:
                        continue
                    state = "done" if run.server_exited else stats.state
                    progress.update(
                        task,
                        completed=stats.stamp,
                        description=f"{run.world} {state}",
                        info=_progress_info(run, stats, episode=True),
                    )

            outcome = watch.wait(on_poll=show, on_interrupt=_say_stopping)
        codes = watch.close()
    missing = []
    for run in handle.runs:
        path = run.run_dir / "summary.json"
        if not path.is_file():
            missing.append(run.world)
            continue
        summary = json.loads(path.read_text())
        console.print(
            f"{run.world}: sim {summary['sim_time_s']:.1f} s in "
            f"{summary['wall_time_s']:.1f} s wall (rtf {summary['rtf']}), "
            f"episodes {len(summary.get('episodes', [1]))}"
        )
        _print_outcome(summary, target=cfg.run.until_coverage is not None, indent="  ")
    print(handle.run_dir)
    failed = {n: c for n, c in codes.items() if c not in (0, None)}
    if missing or failed:
        console.print(
            f"[red]failed[/red]: no summary from {missing or 'none'}, exit codes "
            f"{failed or 'ok'}; see {handle.run_dir}/<world>/logs"
        )
        raise typer.Exit(1)
    if outcome.interrupted:
        raise typer.Exit(130)


@world_app.command("save")
def world_save(
    config: Annotated[Path, typer.Argument(help="run config YAML")],
    out: Annotated[Path, typer.Argument(help="world file to write (JSON)")],
    seed: Annotated[int | None, typer.Option("--seed")] = None,
    png: Annotated[Path | None, typer.Option("--png", help="also draw it")] = None,
) -> None:
    """Generate the config's world and save it; `world.file: OUT` in a config loads it back."""
    from world_server.world import describe_world, generate_world

    cfg = load_or_exit(config, {"run.seed": seed} if seed is not None else {})
    with config_errors_exit():
        spec = generate_world(
            cfg.world, seed=cfg.world_seed, robot_radius_m=robot_model(cfg).radius_m
        )
    spec.save(out)
    console.print(f"saved {out}: {describe_world(spec)}")
    if png is not None:
        from usar_swarm.base.reports import draw_world
        from world_server.world import truth_grid

        grid = truth_grid(spec, resolution=0.1)
        draw_world(
            png,
            occupied=grid.occupied,
            origin=grid.origin,
            resolution=grid.resolution,
            trajectories={},
            title=str(out),
        )


@eval_app.command("slam")
def eval_slam(
    config: Annotated[Path, typer.Argument(help="eval config")] = Path("configs/eval_slam.yaml"),
    seed: Annotated[int | None, typer.Option("--seed")] = None,
) -> None:
    """One robot drives a 100+ m route with noise on; prints ATE (% of distance) and map
    accuracy. Last line: ate_pct=<x> map_accuracy=<y>."""
    from usar_swarm.apps.evals.slam import run_slam_eval

    cfg = load_or_exit(config, {"run.seed": seed} if seed is not None else {})
    res = run_slam_eval(cfg, console=console)
    for key, value in res.items():
        print(f"{key:>22}: {value}")
    print(f"ate_pct={res['ate_pct']} map_accuracy={res['map_accuracy']}")


@eval_app.command("nav")
def eval_nav(
    config: Annotated[Path, typer.Argument(help="eval config")] = Path("configs/eval_nav.yaml"),
    pairs: Annotated[int, typer.Option("--pairs", min=1, help="start/goal pairs per cell")] = 50,
    seed: Annotated[int | None, typer.Option("--seed")] = None,
    mode: Annotated[str, typer.Option("--mode", help="known | unknown | both")] = "both",
    robots: Annotated[str, typer.Option("--robots", help="1 | 4 | both")] = "both",
) -> None:
    """Seeded start/goal pairs in a cluttered 30x30 m world, with the map known and unknown,
    1 robot and 4 robots whose paths cross; prints success, collisions, path length over the
    straight line and planner/DWA ms. Example: `usar-swarm eval nav --pairs 5 --mode known
    --robots 1`. Last line: success=<x> collisions=<n> robot_collisions=<m>."""
    from rich.console import Console as RichConsole

    from usar_swarm.apps.evals.nav import MODES, TEAMS, NavEvalOptions, run_nav_eval

    choices = {"known": ("known",), "unknown": ("unknown",), "both": MODES}
    teams = {"1": (1,), "4": (4,), "both": TEAMS}
    if mode not in choices:
        raise typer.BadParameter(f"{mode!r} is not known, unknown or both", param_hint="--mode")
    if robots not in teams:
        raise typer.BadParameter(f"{robots!r} is not 1, 4 or both", param_hint="--robots")
    cfg = load_or_exit(config, {"run.seed": seed} if seed is not None else {})
    opts = NavEvalOptions(pairs=pairs, modes=choices[mode], teams=teams[robots])
    report = run_nav_eval(cfg, console=console, options=opts)
    RichConsole(width=160).print(report.table())
    print(f"figures: {report.run_dir / 'nav_eval.json'}")
    for m in opts.modes:
        print(f"success[{m}]={report.success(m):.3f}")
    print(report.last_line(), flush=True)


# --------------------------------------------------------------------------- inject


def _control(
    connect: str,
    world: str,
    request: Control,
    *,
    accepted: str,
    timeout_s: float,
    per_try_s: float | None,
    credentials: Path | None = None,
) -> Control:
    """Send ``request`` to the world's ``ctl/<command>`` and return its ``accepted`` reply;
    exit 3 when the world does not answer, 1 when it rejects the request, 2 when the
    ``credentials`` file (the run's control login) is unusable."""
    try:
        login = read_login(credentials) if credentials is not None else None
    except CredentialsError as exc:
        console.print(f"[red]--credentials[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from exc
    reply = _ask_world(
        connect,
        keys.ctl(world, request.command),
        encode(request),
        timeout_s=timeout_s,
        per_try_s=per_try_s,
        login=login,
    )
    if reply is None:
        console.print(f"[red]world {world!r} did not answer at {connect}[/red]")
        raise typer.Exit(3)
    if reply.command != accepted:
        console.print(f"[red]rejected[/red]: {reply.args.get('error')}", highlight=False)
        raise typer.Exit(1)
    return reply


def _ask_world(
    connect: str,
    key: str,
    payload: bytes,
    *,
    timeout_s: float,
    per_try_s: float | None,
    login: Login | None = None,
) -> Control | None:
    """Query a world's control queryable until it answers; its ``Control`` reply, or None.
    With ``login`` the session is a client that waits up to ``timeout_s`` for its router.

    Asks again while there is no answer: routes take a moment on a fresh session.
    ``per_try_s`` bounds one try (None: a try may take all the time left)."""

    opts = ZenohOptions(mode="peer", connect=[connect], login=login, connect_timeout_s=timeout_s)
    try:
        session = open_session(opts)
    except ZError:  # a client that no router took (none there, or a wrong login)
        return None
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            left = max(0.1, deadline - time.monotonic())
            for r in session.get(key, payload=payload, timeout=min(per_try_s or left, left)):
                if r.ok is not None:
                    reply = decode(r.ok.payload.to_bytes(), Control)
                    if reply is not None:
                        return reply
            time.sleep(0.2)
    finally:
        session.close()
    return None


def _print_login(cred_dir: Path | None) -> None:
    """Where an outside client finds the run's control login (``--credentials``)."""
    if cred_dir is not None:
        console.print(f"control login {login_path(cred_dir, CONTROL)}", highlight=False)


CredentialsOption = Annotated[
    Path | None,
    typer.Option(
        "--credentials",
        envvar="USAR_CREDENTIALS",
        help="the run's control login, <run folder>/credentials/control.json "
        "(a run with zenoh.security auth)",
    ),
]

INJECT_KINDS = ("blackout", "radio_down", "partition", "jam", "loss_ramp")


def _floats(text: str, n: int, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise typer.BadParameter(
            f"expected {n} comma-separated numbers, got {text!r}", param_hint=option
        )
    return values


def inject_args(
    kind: str,
    *,
    robots: str | None = None,
    groups: str | None = None,
    circle: str | None = None,
    rect: str | None = None,
    loss_from: float | None = None,
    loss_to: float | None = None,
    duration: float | None = None,
    until: float | None = None,
    at: float | None = None,
) -> dict[str, Any]:
    """The ``args`` of an inject request (the world checks the event itself)."""
    if kind not in INJECT_KINDS:
        raise typer.BadParameter(
            f"{kind!r} is not one of {', '.join(INJECT_KINDS)}", param_hint="EVENT"
        )
    if duration is not None and until is not None:
        raise typer.BadParameter("give --duration or --until, not both", param_hint="--until")
    args: dict[str, Any] = {"kind": kind}
    if robots:
        args["robots"] = [r.strip() for r in robots.split(",") if r.strip()]
    if groups:
        args["groups"] = [[r.strip() for r in g.split(",") if r.strip()] for g in groups.split("|")]
    if circle and rect:
        raise typer.BadParameter("give --circle or --rect, not both", param_hint="--rect")
    if circle:
        x, y, r = _floats(circle, 3, "--circle")
        args["zone"] = {"shape": "circle", "center": [x, y], "radius_m": r}
    if rect:
        x0, y0, x1, y1 = _floats(rect, 4, "--rect")
        args["zone"] = {"shape": "rect", "min_xy": [x0, y0], "max_xy": [x1, y1]}
    for key, value in (
        ("loss_from", loss_from),
        ("loss_to", loss_to),
        ("duration_s", duration),
        ("until_s", until),
        ("t_start_s", at),
    ):
        if value is not None:
            args[key] = value
    return args


@app.command()
def inject(
    event: Annotated[
        str, typer.Argument(help="blackout | radio_down | partition | jam | loss_ramp")
    ],
    world: Annotated[str, typer.Option("--world", help="world name")] = "w0",
    connect: Annotated[str, typer.Option("--connect", help="Zenoh endpoint of the world")] = (
        "tcp/127.0.0.1:7447"
    ),
    robots: Annotated[str | None, typer.Option("--robots", help="radio_down: r1,r2")] = None,
    groups: Annotated[str | None, typer.Option("--groups", help='partition: "r1,r2|r3"')] = None,
    circle: Annotated[str | None, typer.Option("--circle", help="jam zone x,y,r")] = None,
    rect: Annotated[str | None, typer.Option("--rect", help="jam zone x0,y0,x1,y1")] = None,
    loss_from: Annotated[float | None, typer.Option("--from", help="loss_ramp start")] = None,
    loss_to: Annotated[float | None, typer.Option("--to", help="loss_ramp end")] = None,
    duration: Annotated[float | None, typer.Option("--duration", help="sim seconds")] = None,
    until: Annotated[float | None, typer.Option("--until", help="end at this sim time")] = None,
    at: Annotated[float | None, typer.Option("--at", help="start at this sim time")] = None,
    timeout: Annotated[float, typer.Option("--timeout", help="wall seconds to wait")] = 10.0,
    credentials: CredentialsOption = None,
) -> None:
    """Inject a comm-loss event into a running world; it starts at the next link table.

    Examples: `usar-swarm inject --world w0 blackout --duration 5`,
    `usar-swarm inject partition --groups "r1,r2|r3" --until 60`,
    `usar-swarm inject jam --circle 2,3,4 --duration 10`,
    `usar-swarm inject loss_ramp --from 0 --to 0.8 --duration 20`.
    """

    args = inject_args(
        event,
        robots=robots,
        groups=groups,
        circle=circle,
        rect=rect,
        loss_from=loss_from,
        loss_to=loss_to,
        duration=duration,
        until=until,
        at=at,
    )
    reply = _control(
        connect,
        world,
        Control(command="inject", args=args),
        accepted="inject_accepted",
        timeout_s=timeout,
        per_try_s=2.0,
        credentials=credentials,
    )
    console.print(
        f"injected {event} (received at sim {reply.args.get('received_t')} s; "
        f"starts within {reply.args.get('period_s')} s)"
    )
    print(json.dumps(reply.args))


# --------------------------------------------------------------------------- reset


@app.command()
def reset(
    world: Annotated[str, typer.Option("--world", help="world name")] = "w0",
    connect: Annotated[str, typer.Option("--connect", help="Zenoh endpoint of the world")] = (
        "tcp/127.0.0.1:7447"
    ),
    seed: Annotated[
        int | None,
        typer.Option("--seed", min=0, help="world seed of the new episode (default: the next one)"),
    ] = None,
    timeout: Annotated[float, typer.Option("--timeout", help="wall seconds to wait")] = 120.0,
    credentials: CredentialsOption = None,
) -> None:
    """Start the next episode of a running world without restarting its processes: a new
    world, robots back at the start layout, maps cleared, clock at 0. Prints the reply.

    Examples: `usar-swarm reset --world w0`, `usar-swarm reset --world w1 --seed 42
    --connect tcp/127.0.0.1:7447`. Last line: the reply's args as JSON (episode, world_seed,
    wall_s).
    """

    # One answer may take a while: it comes once the new episode is ready
    reply = _control(
        connect,
        world,
        Control(command="reset", args={"seed": seed}),
        accepted="reset_done",
        timeout_s=timeout,
        per_try_s=None,
        credentials=credentials,
    )
    console.print(
        f"episode {reply.args.get('episode')} of {world}: world seed "
        f"{reply.args.get('world_seed')}, ready in {reply.args.get('wall_s', 0):.2f} s"
    )
    print(json.dumps(reply.args))


# --------------------------------------------------------------------------- bench


@app.command()
def bench(
    quick: Annotated[
        bool, typer.Option("--quick", help="short runs, lockstep only, no env episodes")
    ] = False,
    skip_team: Annotated[bool, typer.Option("--skip-team", help="no real runs")] = False,
    profile: Annotated[str, typer.Option("--profile", help="profile of the stage timings")] = (
        "full"
    ),
    seed: Annotated[int, typer.Option("--seed")] = 1,
    out: Annotated[Path | None, typer.Option("--out", help="keep the runs' folders here")] = None,
    env_episodes: Annotated[
        int, typer.Option("--env-episodes", help="PettingZoo env episodes per world (0: none)")
    ] = 5,
    env_building: Annotated[
        bool, typer.Option("--env-building", help="the env in building_30x30 too (long)")
    ] = False,
) -> None:
    """Rays/s per core of each lidar backend, ms per stage, the team's real-time factor for
    (a) 6 robots, 40x40 m, profile full and (b) 4 robots, 30x30 m, profile training, and the
    PettingZoo env's episodes per hour (3 robots, 20x20 m, profile training).

    Examples: `usar-swarm bench`, `usar-swarm bench --quick`, `usar-swarm bench --skip-team
    --profile training`, `usar-swarm bench --env-building`. Last line: rays_per_core=<x>
    rtf_full6=<a> rtf_training4=<b> (lockstep RTF, every scan used; nan with --skip-team).
    """
    from rich.console import Console as RichConsole

    from usar_swarm.apps.benchmark import render, run_bench

    with config_errors_exit():
        report = run_bench(
            quick=quick,
            skip_team=skip_team,
            profile=profile,
            seed=seed,
            out_dir=out,
            env_episodes=env_episodes,
            env_worlds=("policy_20x20", "building_30x30") if env_building else ("policy_20x20",),
            console=console,
        )
    render(report, RichConsole(width=160))
    print(report.last_line(), flush=True)


# --------------------------------------------------------------------------- experiment


@app.command()
def experiment(
    config: Annotated[Path, typer.Argument(help="experiment YAML (configs/experiments/)")],
    only: Annotated[
        list[str] | None,
        typer.Option(
            "--only",
            help="trials matching world=20,robots=3 (keys: world, robots, "
            "start, profile, seed, variant; a repeated key widens; several --only: any of them)",
        ),
    ] = None,
    jobs: Annotated[int | None, typer.Option("--jobs", help="trials at once")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="list the trials, run none")] = False,
    report_only: Annotated[
        bool, typer.Option("--report-only", help="write the report from the results so far")
    ] = False,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            metavar="ADDRESS",
            help="run each trial as a task on a Ray cluster (the ray extra): 'auto' (the "
            "cluster this machine is part of), 'local' (a new one here) or HOST:PORT of its "
            "head; --jobs is then Ray's (docs/ray.md)",
        ),
    ] = None,
) -> None:
    """Run a matrix of trials in parallel (resumable: a rerun continues), then write
    results.csv, report.md, figure21.png and coverage_curves.png in its folder.

    Examples: `usar-swarm experiment configs/experiments/seed_table4.yaml --dry-run`,
    `usar-swarm experiment configs/experiments/seed_table4.yaml --only world=20,robots=3`,
    `... --only world=20,profile=full --only world=30` (either),
    `usar-swarm experiment configs/experiments/seed_table4.yaml --report-only`,
    `... --ray auto` (each trial a task on the Ray cluster this machine belongs to).
    Last line: trials=<run>/<all> reached=<n> matrix_wall_s=<s>.
    """
    from usar_swarm.apps.experiment import expand, load_experiment, select_any
    from usar_swarm.apps.experiment.report import matrix_wall_s, write_report
    from usar_swarm.apps.experiment.results import load_curves, plan, read_results
    from usar_swarm.apps.experiment.runner import check_configs, read_sessions, run_experiment

    with config_errors_exit():
        exp = load_experiment(config)
        trials = expand(exp)
        chosen = select_any(trials, only)
        base = load_experiment(exp.baseline) if exp.baseline is not None else None
        if not report_only and not dry_run:
            check_configs(exp, chosen)
    if dry_run:
        state = plan(chosen, exp.out_dir)
        done = {t.id for t in state.done} | {t.id for t, _ in state.recovered}
        for t in chosen:
            print(
                f"{t.id}  {'done' if t.id in done else 'to run'}  limit {t.time_limit_s:g} s  "
                f"{t.base_config.name}"
            )
        print(f"{len(chosen)} of {len(trials)} trials, {len(state.todo)} to run -> {exp.out_dir}")
        return
    result = None
    if not report_only and ray is not None:
        from usar_swarm.apps.experiment.ray_runner import RAY_EXTRA_HINT, run_experiment_ray

        if importlib.util.find_spec("ray") is None:
            console.print(RAY_EXTRA_HINT, style="red", markup=False)
            raise typer.Exit(2)
        result = run_experiment_ray(exp, chosen, address=ray, console=console)
    elif not report_only:
        result = run_experiment(exp, chosen, jobs=jobs or exp.default_jobs(), console=console)
    rows = read_results(exp.out_dir)
    sessions = read_sessions(exp.out_dir)
    baseline = None if base is None else (base.name, expand(base), read_results(base.out_dir))
    text = write_report(
        exp.out_dir,
        title=f"Experiment {exp.name}",
        trials=trials,
        rows=rows,
        curves=load_curves(exp.out_dir, trials),
        sessions=sessions,
        reference=exp.reference.times_s,
        source=exp.reference.source,
        coverage_target=exp.coverage_target,
        baseline=baseline,
    )
    print(text)
    console.print(f"report: {exp.out_dir / 'report.md'}")
    ids = {t.id for t in trials}
    mine = [r for r in rows if r["trial_id"] in ids]
    wall = matrix_wall_s(sessions)
    print(
        f"trials={len(mine)}/{len(trials)} reached={sum(r['reached'] for r in mine)} "
        f"matrix_wall_s={wall if wall is None else round(wall, 1)}"
    )
    if result is not None and result.interrupted:
        raise typer.Exit(130)
    if result is not None and result.failed:
        raise typer.Exit(1)


register_record_commands(app)  # replay, view, export ros2


def _terminate_like_interrupt(signum: int, frame: FrameType | None) -> None:
    """SIGTERM (``kill``, a job scheduler, CI) stops a command the way Ctrl-C does, so its
    processes are torn down rather than orphaned in their own process groups."""
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler) and handler is not signal.default_int_handler:
        handler(signal.SIGINT, frame)
        return
    raise KeyboardInterrupt


def main() -> None:
    signal.signal(signal.SIGTERM, _terminate_like_interrupt)
    # A shell starts a background job with SIGINT ignored, and children inherit that: the run
    # could not stop its processes with SIGINT then. Ctrl-C or kill -INT always stops a run.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        app()
    except KeyboardInterrupt:
        # Before any process started (a run's own Ctrl-C is handled by its watcher)
        console.print("interrupted")
        raise SystemExit(130) from None
    finally:
        # The command is over and its processes are torn down: a Ctrl-C that arrives now (the
        # last of several) must not turn its exit code into a death by SIGINT
        signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":
    main()
