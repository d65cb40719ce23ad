"""``python -m world_server --config CONFIG --run-dir DIR``: run one world."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    # Until the world installs its own handlers, a SIGINT or SIGTERM (the launcher stopping a
    # run that is still starting) is kept, and the world stops as soon as it is built
    early: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: early.append(signum))
    # The launcher starts its children with SIGINT blocked (usar_swarm.apps.launcher._spawn):
    # one that came before this point is kept now
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    from usar_swarm.base.config import ConfigError, load_config
    from usar_swarm.base.credentials import CredentialsError

    parser = argparse.ArgumentParser(
        prog="python -m world_server",
        description="Run one world: PyBullet physics, sensors, clock; a Zenoh router.",
        epilog="example: python -m world_server --config configs/demo.yaml --run-dir runs/x "
        "--listen tcp/127.0.0.1:7447",
    )
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument(
        "--listen",
        action="append",
        default=None,
        help="router endpoint (repeatable); overrides zenoh.listen",
    )
    parser.add_argument(
        "--connect", action="append", default=None, help="another router to join (repeatable)"
    )
    parser.add_argument(
        "--zenoh-mode",
        choices=["router", "peer"],
        default="router",
        help="peer: join the router of --connect (several worlds on one network)",
    )
    parser.add_argument(
        "--credentials",
        type=Path,
        default=None,
        help="the run's credentials folder (zenoh.security auth; default RUN_DIR/credentials, "
        "written by the world when it is the router and the folder has no users.txt)",
    )
    args = parser.parse_args(argv)
    overrides = {}
    if args.listen:
        overrides["zenoh.listen"] = args.listen
    if args.connect:
        overrides["zenoh.connect"] = args.connect
    try:
        config = load_config(args.config, overrides=overrides)
    except ConfigError as exc:
        print(f"config error\n{exc}", file=sys.stderr)
        return 2
    from usar_swarm.base.transport import resolve_endpoints
    from world_server.server import main as run_world

    config.zenoh.listen = resolve_endpoints(config.zenoh.listen)
    print(
        f"world {config.run.world_name}: {args.zenoh_mode} on {', '.join(config.zenoh.listen)}",
        flush=True,
    )
    try:
        return run_world(
            config,
            run_dir=args.run_dir,
            zenoh_mode=args.zenoh_mode,
            early=early,
            credentials=args.credentials,
        )
    except CredentialsError as exc:
        print(f"credentials error\n{exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
