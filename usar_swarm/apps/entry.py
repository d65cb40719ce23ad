"""The ``usar-swarm`` console script: imports the CLI under a Ctrl-C guard, so an interrupt
while the CLI is still loading exits 130 quietly instead of printing an import traceback."""

from __future__ import annotations

import sys


def main() -> None:
    try:
        from usar_swarm.apps.cli import main as cli_main
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    cli_main()
