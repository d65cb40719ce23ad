"""The CLI commands of recordings and the viewer: ``replay``, ``export ros2``, ``view``.

Each imports its module in its body (MCAP, the ROS 2 serializer and Rerun load only for the
command that needs them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from usar_swarm.base.credentials import CredentialsError, read_login
from usar_swarm.base.transport import ZenohOptions, connect_to, open_session

console = Console(stderr=True)
export_app = typer.Typer(help="Convert a recording for other tools.", no_args_is_help=True)

VIEW_INSTALL = "the viewer needs Rerun: pip install 'usar-swarm[view]' (or pip install rerun-sdk)"
ROS2_INSTALL = (
    "the ROS 2 export needs rosbags: pip install 'usar-swarm[record]' (or pip install rosbags)"
)


def _recording(path: Path) -> Path:
    if not path.is_file():
        console.print(f"[red]{path}: no such recording[/red]")
        raise typer.Exit(2)
    return path


def replay(
    recording: Annotated[Path, typer.Argument(help="a record.mcap of `usar-swarm run --record`")],
    connect: Annotated[
        str | None, typer.Option("--connect", help="router endpoint to join, e.g. tcp/HOST:7447")
    ] = None,
    listen: Annotated[
        str | None, typer.Option("--listen", help="be the router on this endpoint instead")
    ] = None,
    rate: Annotated[
        float, typer.Option("--rate", min=0.0, help="x real time by sim time; 0: as fast as taken")
    ] = 1.0,
    start: Annotated[
        float, typer.Option("--start", min=0.0, help="skip to this sim time (s)")
    ] = 0.0,
    wait: Annotated[
        float, typer.Option("--wait", min=0.0, help="wall s to wait for a subscriber first")
    ] = 10.0,
) -> None:
    """Republish a recording on Zenoh, each message on its key, paced by its sim time, so a
    viewer, a policy or any client sees it as if the run were live. Example: `usar-swarm
    replay runs/demo-*/record.mcap --listen tcp/127.0.0.1:7447 --rate 2`, then `usar-swarm
    view --connect tcp/127.0.0.1:7447`."""
    from usar_swarm.apps.record.replay import replay as run_replay

    _recording(recording)
    if (connect is None) == (listen is None):
        raise typer.BadParameter("give one of --connect and --listen", param_hint="--connect")
    if connect is not None:
        opts = ZenohOptions(mode="peer", connect=[connect])
    else:
        opts = ZenohOptions(mode="router", listen=[str(listen)])
    session = open_session(opts)
    try:
        stats = run_replay(session, recording, rate=rate, start_s=start, wait_s=wait)
    except KeyboardInterrupt:
        raise typer.Exit(130) from None
    finally:
        session.close()
    console.print(
        f"published {stats.published} messages on {len(stats.by_key)} keys in "
        f"{stats.wall_s:.1f} s wall ({stats.skipped} before --start skipped)"
    )
    print(f"published={stats.published}")


@export_app.command("ros2")
def export_ros2(
    recording: Annotated[Path, typer.Argument(help="a record.mcap of `usar-swarm run --record`")],
    out: Annotated[Path, typer.Argument(help="the ROS 2 MCAP to write")],
) -> None:
    """Convert a recording to ROS 2 messages (nav_msgs/OccupancyGrid, sensor_msgs/PointCloud2,
    nav_msgs/Odometry, tf2_msgs/TFMessage, geometry_msgs/PoseStamped, sensor_msgs/Image) with
    REP-103/105 frames, for `ros2 bag play` and Foxglove. Example: `usar-swarm export ros2
    runs/demo-*/record.mcap demo_ros2.mcap`."""
    try:
        import rosbags  # noqa: F401
    except ImportError:
        console.print(f"[red]{ROS2_INSTALL}[/red]")
        raise typer.Exit(2) from None
    from usar_swarm.apps.record.ros2_export import export_ros2 as convert

    counts = convert(_recording(recording), out)
    for topic, n in sorted(counts.items()):
        console.print(f"  {topic}: {n}")
    print(f"wrote {out}: {sum(counts.values())} messages on {len(counts)} topics")


def view(
    connect: Annotated[str, typer.Option("--connect", help="router endpoint of the run")],
    world: Annotated[str, typer.Option("--world", help="world name (run.world_name)")] = "w0",
    save: Annotated[
        Path | None, typer.Option("--save", help="write the stream to this .rrd file instead")
    ] = None,
    web: Annotated[
        bool, typer.Option("--web", help="serve the web viewer even where there is a display")
    ] = False,
    duration: Annotated[
        float | None, typer.Option("--duration", help="wall s to watch (default: to the end)")
    ] = None,
    credentials: Annotated[
        Path | None,
        typer.Option(
            "--credentials",
            envvar="USAR_CREDENTIALS",
            help="the run's control login, <run folder>/credentials/control.json",
        ),
    ] = None,
) -> None:
    """Watch a run live in Rerun: the world, true and estimated poses and trails, lidar and
    depth clouds, each robot's map and the team map, frontiers, candidates and goals, the link
    graph, events and time series, on the sim-time timeline. Opens the native viewer where
    there is a display, else serves the web viewer (the URL is printed). Example:
    `usar-swarm view --connect tcp/127.0.0.1:7447 --save run.rrd`."""
    try:
        import rerun  # noqa: F401
    except ImportError:
        console.print(f"[red]{VIEW_INSTALL}[/red]")
        raise typer.Exit(2) from None
    from usar_swarm.apps.record.viewer import ViewOptions, run_viewer

    try:
        login = read_login(credentials) if credentials is not None else None
    except CredentialsError as exc:
        console.print(f"[red]--credentials[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from exc
    session = connect_to(connect, login)
    try:
        stats = run_viewer(
            session,
            ViewOptions(world=world, save=save, web=web, duration_s=duration),
            console=console,
        )
    finally:
        session.close()
    console.print(f"viewer: {stats.logged} messages shown, {stats.dropped} dropped (slow)")
    print(f"shown={stats.logged} dropped={stats.dropped}")
    print(f"dropped_by_type={json.dumps(stats.dropped_by_type)}")


def register(app: typer.Typer) -> None:
    """Add the commands to the ``usar-swarm`` app."""
    app.command()(replay)
    app.command()(view)
    app.add_typer(export_app, name="export")
