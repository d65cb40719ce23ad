"""CPU per scan of one agent's perception (KISS-ICP odometry and mapping), replayed from a run.

Reads a recording (``usar-swarm run --record``), takes one robot's odometry and scans in the
order they arrived and drives ``robot_agent.perception.Perception`` with them as the agent
does (odometry up to a scan's tick first), from the robot's first recorded true pose. Prints
the CPU milliseconds of this thread per scan, by stage, and a digest of the poses, the
log-odds and the points' classes: two versions of the code that print the same digest gave
the same results on every scan.

    .venv/bin/python bench/bench_perception.py runs/demo-*/record.mcap [--robot r1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robot_agent.perception import Perception  # noqa: E402
from robot_agent.warmup import warm_up_kernels  # noqa: E402
from usar_swarm.apps.record.mcapfile import META, read_metadata, read_records  # noqa: E402
from usar_swarm.base.codec import decode_strict  # noqa: E402
from usar_swarm.base.config import config_from_yaml_text, robot_model  # noqa: E402
from usar_swarm.base.geometry import pose_matrix  # noqa: E402
from usar_swarm.base.messages import Odom, Scan, TruthPoses  # noqa: E402


def load(path: Path, robot: str) -> tuple[list[tuple[str, object]], np.ndarray]:
    """The robot's odometry and scans in arrival order, and its start pose (4x4)."""
    stream: list[tuple[str, object]] = []
    start = None
    for rec in read_records(path):
        if rec.key.endswith(f"/robot/{robot}/odom"):
            stream.append(("odom", decode_strict(rec.data, Odom)))
        elif rec.key.endswith(f"/robot/{robot}/scan"):
            stream.append(("scan", decode_strict(rec.data, Scan)))
        elif start is None and rec.type == "truth_poses":
            start = rec.data
    if start is None:
        raise SystemExit(f"{path}: no truth poses recorded")
    return stream, start_pose(start, robot)


def start_pose(payload: bytes, robot: str) -> np.ndarray:
    """The robot's pose in the first truth message (the agent gets its start from the world)."""
    msg = decode_strict(payload, TruthPoses)
    names = list(msg.names)
    x, y, z, yaw = (float(v) for v in np.asarray(msg.poses)[names.index(robot)])  # x y z yaw
    return pose_matrix(x, y, z, 0.0, 0.0, yaw)


def run(config, model, stream, start, between=None) -> tuple[Perception, float, float, str]:
    """Replay once; (perception, SLAM CPU ms per scan, mapping CPU ms per scan, digest).
    ``between``, if given, runs before each scan (what other processes do there)."""
    p = Perception(config, model, start)
    h = hashlib.sha256()
    pending: Scan | None = None
    for kind, msg in stream:
        if kind == "odom":
            if pending is not None and msg.stamp > pending.stamp + 1e-9:
                _scan(p, pending, h, between)
                pending = None
            p.add_odom(msg)  # type: ignore[arg-type]
        else:
            if pending is not None:
                _scan(p, pending, h, between)
            pending = msg  # type: ignore[assignment]
    if pending is not None:
        _scan(p, pending, h, between)
    assert p.grid is not None
    h.update(p.grid.log_odds.tobytes())
    h.update(p.grid.state().tobytes())
    n = max(p.times.scans, 1)
    return p, p.times.icp_cpu_ms / n, p.times.mapping_cpu_ms / n, h.hexdigest()[:16]


def _scan(p: Perception, scan: Scan, h, between=None) -> None:
    if between is not None:
        between()
    result = p.add_scan(scan)
    if result is None:
        return
    h.update(result.pose_base_map.tobytes())
    h.update(result.status.encode())
    if p.mapped is not None:
        h.update(p.mapped.classes.tobytes())
        h.update(p.mapped.points_map.tobytes())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("record", type=Path)
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", type=Path, help="write a cProfile of one replay here")
    a = ap.parse_args()
    config = config_from_yaml_text(read_metadata(a.record)[META]["config"], label=str(a.record))
    model = robot_model(config)
    warm_up_kernels(config, model)
    stream, start = load(a.record, a.robot)
    scans = sum(k == "scan" for k, _ in stream)
    print(f"{a.record}: {a.robot}, {scans} scans")
    for _ in range(a.repeat):
        c0 = time.thread_time()
        p, icp, mapping, digest = run(config, model, stream, start)
        total = (time.thread_time() - c0) * 1e3 / max(p.times.scans, 1)
        print(
            f"cpu ms/scan: slam {icp:6.2f}  mapping {mapping:6.2f}  add_scan {total:6.2f}  "
            f"digest {digest}"
        )
    if a.profile is not None:
        import cProfile

        cProfile.runctx(
            "run(config, model, stream, start)", globals(), locals(), filename=str(a.profile)
        )


if __name__ == "__main__":
    main()
