"""The ``usar-swarm`` command line.

Examples::

    usar-swarm run configs/demo.yaml
    usar-swarm run configs/world_30x30.yaml --robots 4 --seed 3 --mode lockstep --duration 120
    usar-swarm run configs/demo.yaml --set sensors.lidar.backend=embree
    usar-swarm world save configs/world_20x20.yaml world20.json
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer
import yaml
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from usar_swarm.config import Config, ConfigError, load_config

app = typer.Typer(
    help="usar-swarm: multi-robot USAR exploration simulator (PyBullet + KISS-ICP + Zenoh).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
world_app = typer.Typer(help="Generate, save and inspect worlds.", no_args_is_help=True)
app.add_typer(world_app, name="world")
console = Console(stderr=True)


def _parse_sets(sets: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in sets:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY.PATH=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def load_or_exit(config: Path | None, overrides: dict[str, Any]) -> Config:
    """Load a config; on any error print it and exit 2 before anything starts."""
    try:
        return load_config(config, overrides=overrides)
    except ConfigError as exc:
        console.print(f"[red]config error[/red]\n{exc}", highlight=False)
        raise typer.Exit(2) from exc


@app.command()
def run(
    config: Annotated[Path, typer.Argument(help="run config YAML")] = Path("configs/demo.yaml"),
    robots: Annotated[int | None, typer.Option("--robots", help="team size")] = None,
    seed: Annotated[int | None, typer.Option("--seed")] = None,
    mode: Annotated[str | None, typer.Option("--mode", help="realtime | fast | lockstep")] = None,
    duration: Annotated[float | None, typer.Option("--duration", help="sim seconds")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="parent folder of run folders")] = None,
    sets: Annotated[list[str], typer.Option("--set", help="override KEY.PATH=VALUE")] = [],  # noqa: B006
) -> None:
    """Launch a world server plus one robot-agent process per robot and run to the end."""
    from usar_swarm.launcher import StatsWatcher, launch, teardown

    overrides = _parse_sets(sets)
    for key, value in (
        ("robots.count", robots),
        ("run.seed", seed),
        ("run.mode", mode),
        ("run.duration_s", duration),
        ("run.out_dir", out),
    ):
        if value is not None:
            overrides[key] = str(value) if isinstance(value, Path) else value
    cfg = load_or_exit(config, overrides)

    handle = launch(cfg)
    console.print(f"run folder [bold]{handle.run_dir}[/bold], router {handle.endpoint}")
    watcher = StatsWatcher(handle.endpoint, handle.world)
    reason = "end"
    try:
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            console=console,
            transient=False,
        ) as progress:
            task = progress.add_task("starting", total=cfg.run.duration_s, info="")
            while handle.server.proc.poll() is None:
                dead = [c.name for c in handle.children[1:] if c.proc.poll() not in (None, 0)]
                stats = watcher.latest
                if stats is not None:
                    info = (
                        f"sim {stats.stamp:6.1f}s  rtf {stats.rtf:5.2f}  "
                        f"alive {len(stats.alive)}/{len(stats.expected)}"
                    )
                    if dead:
                        info += f"  [red]exited: {', '.join(dead)}[/red]"
                    progress.update(task, completed=stats.stamp, description=stats.state, info=info)
                time.sleep(0.25)
    except KeyboardInterrupt:
        reason = "interrupted"
        console.print("stopping (Ctrl-C)...")
        watcher.request_stop("ctrl-c")
    finally:
        if reason == "interrupted":
            deadline = time.monotonic() + 15
            while handle.server.proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
        watcher.close()
        codes = teardown(handle)
    summary_path = handle.run_dir / "summary.json"
    if not summary_path.is_file():
        console.print(f"[red]the world server wrote no summary[/red]; see {handle.run_dir}/logs")
        raise typer.Exit(1)
    summary = json.loads(summary_path.read_text())
    console.print(
        f"sim {summary['sim_time_s']:.1f} s in {summary['wall_time_s']:.1f} s wall "
        f"(rtf {summary['rtf']:.2f}); exit codes {codes}"
    )
    for name, r in summary["robots"].items():
        console.print(f"  {name}: {r['distance_m']:.1f} m, collisions {r['collisions']}")
    console.print(f"picture: {handle.run_dir / 'world.png'}")
    print(handle.run_dir)
    failed = {n: c for n, c in codes.items() if c not in (0, None)}
    if failed:
        console.print(f"[red]processes failed[/red]: {failed}; see {handle.run_dir}/logs")
        raise typer.Exit(1)


@world_app.command("save")
def world_save(
    config: Annotated[Path, typer.Argument(help="run config YAML")],
    out: Annotated[Path, typer.Argument(help="world file to write (JSON)")],
    seed: Annotated[int | None, typer.Option("--seed")] = None,
    png: Annotated[Path | None, typer.Option("--png", help="also draw it")] = None,
) -> None:
    """Generate the config's world and save it; `world.file: OUT` in a config loads it back."""
    from usar_swarm.config import robot_model
    from world_server.world import generate_world

    cfg = load_or_exit(config, {"run.seed": seed} if seed is not None else {})
    spec = generate_world(cfg.world, seed=cfg.world_seed, robot_radius_m=robot_model(cfg).radius_m)
    spec.save(out)
    console.print(f"saved {out}: {len(spec.obstacles)} obstacles")
    if png is not None:
        from usar_swarm.reports import draw_world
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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
