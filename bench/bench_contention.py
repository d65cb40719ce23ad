"""What co-running processes cost an agent's SLAM: one robot's recorded scans replayed through
the agent's own ``Perception`` (``bench/bench_perception.py``), alone and beside others.

A team run books the CPU of every scan's KISS-ICP and mapping in its summary. Whether that is
the work itself or what seven processes on two cores do to each other's caches decides what
can be taken away. This replays the same scans, by CPU time (which taking turns does not
inflate, so whatever rises is work that got slower), in these conditions:

- ``alone``: one replay, the machine otherwise as it is;
- ``+spin``: beside a process that spins in a tight loop (the other core busy, no memory
  traffic): frequency and shared-core effects;
- ``+stream``: beside a process that copies 64 MB arrays (the other core busy with memory
  traffic): shared last-level cache and memory bandwidth;
- ``evict``: alone, but each scan finds the caches cold: before it, untimed, the replay writes
  a buffer larger than the last-level cache, as the world and the other agents do between two
  scans of one agent;
- ``xN``: N replays at once, as N agents are; with more replays than cores they take turns.

    .venv/bin/python bench/bench_contention.py runs/team-*/record.mcap [--robot r1] [--copies 4]

Compare ``alone`` with the run's own ``icp_cpu_ms_per_scan`` and ``mapping_cpu_ms_per_scan``
(summary.json, same robot). Prints a table; asserts nothing.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_perception  # noqa: E402

from robot_agent.warmup import warm_up_kernels  # noqa: E402
from usar_swarm.apps.record.mcapfile import META, read_metadata  # noqa: E402
from usar_swarm.base.config import config_from_yaml_text, robot_model  # noqa: E402

EVICT_BYTES = 64 << 20  # twice a 32 MB last-level cache
STREAM_BYTES = 64 << 20

_REPLAY: tuple[Any, ...] = ()  # config, model, stream, start: set before the children fork


def _replay(start: Any, out: Any, evict: bool) -> None:
    """One replay in a forked child: SLAM and mapping CPU ms per scan, as the summary books."""
    config, model, stream, pose = _REPLAY
    warm_up_kernels(config, model)
    junk = np.zeros(EVICT_BYTES // 8)
    start.wait(timeout=120)
    between = (lambda: junk.fill(1.0)) if evict else None
    _, slam, mapping, _ = bench_perception.run(config, model, stream, pose, between)
    out.put((slam, mapping))


def _spin(stop: Any) -> None:
    n = 0
    while not stop.is_set():
        for _ in range(100_000):
            n += 1


def _stream(stop: Any) -> None:
    a = np.ones(STREAM_BYTES // 8)
    b = np.empty_like(a)
    while not stop.is_set():
        np.copyto(b, a)
        np.copyto(a, b)


def measure(copies: int, neighbour: str | None, *, evict: bool = False) -> tuple[float, float]:
    """Median over the replays: (SLAM, mapping) CPU ms per scan."""
    ctx = mp.get_context("fork")
    start, stop, out = ctx.Barrier(copies), ctx.Event(), ctx.Queue()
    others = []
    if neighbour is not None:
        hog = {"spin": _spin, "stream": _stream}[neighbour]
        others.append(ctx.Process(target=hog, args=(stop,)))
        others[0].start()
        time.sleep(0.5)
    kids = [ctx.Process(target=_replay, args=(start, out, evict)) for _ in range(copies)]
    for k in kids:
        k.start()
    try:
        got = [out.get(timeout=900) for _ in kids]
    finally:
        stop.set()
        for p in [*kids, *others]:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
    return statistics.median(g[0] for g in got), statistics.median(g[1] for g in got)


def main() -> None:
    global _REPLAY
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("record", type=Path)
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--copies", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--rounds", type=int, default=2, help="every condition this many times")
    a = ap.parse_args()
    config = config_from_yaml_text(read_metadata(a.record)[META]["config"], label=str(a.record))
    model = robot_model(config)
    stream, pose = bench_perception.load(a.record, a.robot)
    _REPLAY = (config, model, stream, pose)
    scans = sum(k == "scan" for k, _ in stream)
    print(f"{a.record}: {a.robot}, {scans} scans, CPU ms per scan")
    conditions = [("alone", 1, None), ("+spin", 1, "spin"), ("+stream", 1, "stream")]
    conditions += [("evict", 1, None)] + [(f"x{n}", n, None) for n in a.copies if n > 1]
    rows: dict[str, list[tuple[float, float]]] = {name: [] for name, _, _ in conditions}
    for _ in range(a.rounds):  # interleaved, so that a drifting machine meets every condition
        for name, n, neighbour in conditions:
            rows[name].append(measure(n, neighbour, evict=name == "evict"))
    base = statistics.median(s + m for s, m in rows["alone"])
    print(f"{'condition':>10} {'SLAM':>7} {'mapping':>7} {'x alone':>7}")
    for name, got in rows.items():
        slam = statistics.median(g[0] for g in got)
        mapping = statistics.median(g[1] for g in got)
        print(f"{name:>10} {slam:7.2f} {mapping:7.2f} {(slam + mapping) / base:7.2f}")


if __name__ == "__main__":
    main()
