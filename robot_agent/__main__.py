"""``python -m robot_agent --world W --robot NAME --connect ENDPOINT``: run one robot's agent.

The agent needs nothing but the world's name and a Zenoh endpoint to reach it: it asks the
world for the run's config, so it can run on another host than the world server.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m robot_agent",
        description="One robot's agent: sensors in over Zenoh, velocity commands out.",
        epilog="example: python -m robot_agent --world w0 --robot r1 --connect tcp/127.0.0.1:7447",
    )
    parser.add_argument("--world", required=True, help="world name (key prefix usar/<world>)")
    parser.add_argument("--robot", required=True, help="this robot's name, e.g. r1")
    parser.add_argument("--mode", default="peer", choices=["peer", "client"])
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        required=True,
        help="Zenoh endpoint of the world's router (repeatable)",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        help="own endpoint for direct peer links (default tcp/127.0.0.1:0)",
    )
    parser.add_argument("--zenoh-config", default=None, help="a Zenoh JSON5 config file")
    parser.add_argument(
        "--credentials",
        type=Path,
        default=None,
        help="this robot's login (RUN_DIR/credentials/robot.<world>.<robot>.json) for a run "
        "with zenoh.security auth; the agent is then a client of the router",
    )
    parser.add_argument(
        "--config", type=Path, default=None, help="run config YAML (default: ask the world for it)"
    )
    parser.add_argument("--behaviour", default=None, help="override agent.behaviour")
    parser.add_argument("--run-dir", type=Path, default=None)
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        # A launcher starts agents with SIGINT blocked (usar_swarm.apps.launcher._spawn): one
        # that came during start-up is delivered here, where it is answered
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        return _run(args)
    except KeyboardInterrupt:  # stopped before the agent ran (it saves its own map after)
        _save_empty_map(args.run_dir, args.robot)
        return 0


def _save_empty_map(run_dir: Path | None, name: str) -> None:
    """A robot stopped while its agent was starting leaves an all-unknown map, on the lattice
    of the run's config, unless a map of it is there already."""
    if run_dir is None or (run_dir / "maps" / f"{name}.pgm").is_file():
        return
    if not (run_dir / "config.yaml").is_file():
        return
    try:
        from robot_agent.agent import empty_grid, save_maps
        from usar_swarm.base.config import ConfigError, load_config

        try:
            config = load_config(run_dir / "config.yaml")
        except ConfigError:
            return
        save_maps(run_dir, name, empty_grid(config))
    except KeyboardInterrupt:  # a second stop: leave now
        return


def _run(args: argparse.Namespace) -> int:
    from robot_agent.agent import main as run_agent
    from usar_swarm.base.access import beyond_loopback
    from usar_swarm.base.config import ConfigError, load_config
    from usar_swarm.base.credentials import CredentialsError, read_login
    from usar_swarm.base.transport import ZenohOptions, open_session

    try:
        config = load_config(args.config) if args.config else None
    except ConfigError as exc:
        print(f"config error\n{exc}", file=sys.stderr)
        return 2
    try:
        login = read_login(args.credentials) if args.credentials else None
    except CredentialsError as exc:
        print(f"credentials error\n{exc}", file=sys.stderr)
        return 2
    wide = beyond_loopback(args.listen)
    if wide and login is None:
        print(
            f"--listen: {wide[0]} is reachable beyond this host without --credentials "
            "(anyone could drive this robot)",
            file=sys.stderr,
        )
        return 2
    session = open_session(
        ZenohOptions(
            mode=args.mode,
            connect=args.connect,
            listen=args.listen,
            config_file=args.zenoh_config,
            login=login,
        )
    )
    try:
        return run_agent(
            world=args.world,
            name=args.robot,
            session=session,
            config=config,
            behaviour=args.behaviour,
            run_dir=args.run_dir,
            startup_timeout_s=args.startup_timeout,
        )
    except TimeoutError as exc:
        print(exc, file=sys.stderr)
        return 3
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
