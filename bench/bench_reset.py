"""Wall time of a world reset: a running 3-robot 20 x 20 m world asked for N new episodes.

The world and its agents are launched as a real run (``usar_swarm.apps.launcher.launch``); each
reset is the query ``usar/<w>/ctl/reset`` any client sends, timed from the query to the
reply (new world loaded, robots respawned, agents re-joined through the tick-0 handshake).
The world's own breakdown of each reset (world generation or prefetch, scene, caster,
metrics, handshake) is read from its event log.

    .venv/bin/python bench/bench_reset.py                 # 5 resets, next default seeds
    .venv/bin/python bench/bench_reset.py --resets 8 --explicit-seeds --run-s 3

Last line: reset_wall_s min=<a> median=<b> max=<c>.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from usar_swarm.apps.launcher import launch
from usar_swarm.apps.watcher import ChildExited, RunWatcher
from usar_swarm.base import keys
from usar_swarm.base.codec import decode, decode_strict, encode
from usar_swarm.base.config import load_config
from usar_swarm.base.eventlog import read_events
from usar_swarm.base.messages import Clock, Control

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "world_20x20.yaml")
    parser.add_argument("--resets", type=int, default=5)
    parser.add_argument("--run-s", type=float, default=2.0, help="sim seconds between resets")
    parser.add_argument(
        "--explicit-seeds", action="store_true", help="name a seed each time (no prefetch)"
    )
    parser.add_argument("--mode", default="lockstep")
    args = parser.parse_args()

    out = Path(tempfile.mkdtemp(prefix="bench_reset-"))
    cfg = load_config(
        args.config,
        overrides={
            "robots.count": 3,
            "run.mode": args.mode,
            "run.duration_s": 3600.0,
            "run.out_dir": str(out),
            "zenoh.listen": ["tcp/127.0.0.1:0"],
        },
    )
    with RunWatcher(launch(cfg)) as watch:
        handle = watch.run.handle
        assert watch.run.stats is not None
        session = watch.run.stats.session
        sim = {"episode": -1, "t": 0.0}

        def on_clock(sample) -> None:
            msg = decode(sample.payload.to_bytes(), Clock)
            if msg is not None and msg.running:
                sim["episode"], sim["t"] = msg.episode, msg.stamp

        sub = session.declare_subscriber(keys.clock(handle.world), on_clock)
        walls: list[float] = []
        try:
            print(
                f"world {handle.world}: {cfg.world.size_m} m, {cfg.robots.count} robots, "
                f"{args.mode}, run folder {handle.run_dir}",
                flush=True,
            )
            for k in range(args.resets + 1):
                # Let the episode run a little (the next world is prefetched meanwhile)
                deadline = time.monotonic() + 300
                while not (sim["episode"] == k and sim["t"] >= args.run_s):
                    try:
                        watch.check()
                    except ChildExited as exc:
                        print(exc)
                        return 1
                    if time.monotonic() > deadline:
                        print("the world stalled; see", handle.run_dir / "logs")
                        return 1
                    time.sleep(0.05)
                if k == args.resets:
                    break
                seed = 1000 + k if args.explicit_seeds else None
                t0 = time.monotonic()
                reply = None
                while reply is None:
                    for r in session.get(
                        keys.ctl(handle.world, "reset"),
                        payload=encode(Control(command="reset", args={"seed": seed})),
                        timeout=120.0,
                    ):
                        if r.ok is not None:
                            reply = decode_strict(r.ok.payload.to_bytes(), Control)
                wall = time.monotonic() - t0
                if reply.command != "reset_done":
                    print("rejected:", reply.args)
                    return 1
                walls.append(wall)
                print(
                    f"reset {k + 1}: episode {reply.args['episode']}, world seed "
                    f"{reply.args['world_seed']}, {wall:.3f} s (world says "
                    f"{reply.args['wall_s']:.3f} s)",
                    flush=True,
                )
            watch.request_stop("bench")
            watch.wait(timeout_s=120)
        finally:
            sub.undeclare()

    # The world's breakdown of each reset
    parts = ("world_s", "scene_s", "caster_s", "metrics_s", "handshake_s")
    rows = [e for e in read_events(handle.run_dir / "events.jsonl") if e["event"] == "reset"]
    print(f"{'episode':>8} " + " ".join(f"{p:>12}" for p in parts) + f" {'wall_s':>8}")
    for e in rows:
        print(
            f"{e['episode']:>8} "
            + " ".join(f"{e[p]:>12.3f}" for p in parts)
            + f" {e['wall_s']:>8.3f}"
        )
    print(
        f"reset_wall_s min={min(walls):.3f} median={statistics.median(walls):.3f} "
        f"max={max(walls):.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
