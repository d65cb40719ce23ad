"""Lidar odometry benchmark: ms per sweep and accuracy for a few resolutions and voxel sizes.

Casts VLP-16 sweeps (rolling shutter, 3 cm noise) in the synthetic PyBullet scene of
``tests/unit/test_slam.py`` along a loop, once per column count, then runs ``LidarOdometry``
on the same sweeps for every voxel size, with noisy, yaw-biased wheel odometry as the seed.
Prints a table; asserts nothing (timings depend on the machine).

    .venv/bin/python bench/bench_slam.py                 # 16x900 and 16x1800, voxels 0.3/0.5
    .venv/bin/python bench/bench_slam.py --columns 900 --voxels 0.5 0.75 --loops 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kiss_icp.voxelization import voxel_down_sample  # noqa: E402

from robot_agent.slam import LidarOdometry, SlamConfig  # noqa: E402
from robot_agent.slam.degeneracy import estimate_normals, planar_information  # noqa: E402
from robot_agent.slam.metrics import ate, drift, rpe  # noqa: E402
from tests.unit.test_slam import (  # noqa: E402
    MOUNT,
    Trajectory,
    bullet,
    cast_sweep,
    cluttered_world,
    noisy_wheel,
    rounded_rectangle,
    se2_delta,
)

PERIOD = 0.1


def main(*, columns: list[int], voxels: list[float], loops: int, speed: float) -> None:
    one = rounded_rectangle(16.0, 8.0, 2.0, centre=(-3.0, 2.0))
    path = np.concatenate([one] * loops)
    traj = Trajectory.from_polyline(path, speed=speed)
    n = int(traj.duration / PERIOD) - 1
    print(f"loop {traj.s[-1]:.1f} m x1 at {speed} m/s, {n} sweeps, 3 cm noise, one thread")
    print(
        f"{'rings x cols':>12} {'voxel':>5} {'ms/sweep':>8} {'p95':>6} {'deg ms':>6} "
        f"{'ATE m':>6} {'ATE %':>6} {'drift %':>7} {'RPE20 m':>7} {'fallback':>8}"
    )
    with bullet() as cid:
        cluttered_world(cid, keep_clear=path)
        for cols in columns:
            rng = np.random.default_rng(1)
            t_last = (cols - 1) / cols * PERIOD
            truth = traj.poses(np.arange(n) * PERIOD + t_last)
            sweeps = [
                cast_sweep(cid, traj.poses, k * PERIOD, columns=cols, rng=rng) for k in range(n)
            ]
            wheels = [np.eye(4)] + [
                noisy_wheel(se2_delta(truth[k - 1], truth[k]), PERIOD, rng) for k in range(1, n)
            ]
            wheel_path = [truth[0]]
            for w in wheels[1:]:
                wheel_path.append(wheel_path[-1] @ w)
            for vs in voxels:
                _row(cols, vs, truth, sweeps, wheels)
            w_ate = ate(truth, wheel_path)
            print(
                f"{'16 x ' + str(cols):>12} {'wheel':>5} {'':>8} {'':>6} {'':>6} "
                f"{w_ate.rmse_m:6.3f} {w_ate.percent:6.2f} {drift(truth, wheel_path)[0]:7.2f} "
                f"{rpe(truth, wheel_path, step=20).trans_rmse_m:7.3f}"
            )


def _row(cols, vs, truth, sweeps, wheels) -> None:
    cfg = SlamConfig(voxel_size_m=vs)
    odo = LidarOdometry(cfg, start_pose=truth[0], mount=MOUNT)
    est, secs, deg, fallbacks = [], [], [], 0
    for sweep, wheel in zip(sweeps, wheels, strict=True):
        tic = time.perf_counter()
        res = odo.update(sweep.points, sweep.times, wheel)
        secs.append(time.perf_counter() - tic)
        est.append(res.pose_base_map)
        fallbacks += res.status == "wheel_fallback"
    # The degeneracy check alone, on the same voxelized clouds (part of ms/sweep).
    for sweep in sweeps[:: max(len(sweeps) // 20, 1)]:
        down = voxel_down_sample(sweep.points, vs * 0.5)
        src = voxel_down_sample(down, vs * 1.5)
        tic = time.perf_counter()
        nrm, planar = estimate_normals(
            src, down, k=cfg.normal_neighbors, max_planarity=cfg.max_planarity
        )
        planar_information(src, nrm, planar)
        deg.append(time.perf_counter() - tic)
    a = ate(truth, est)
    ms = 1000 * np.asarray(secs[1:])
    print(
        f"{'16 x ' + str(cols):>12} {vs:5.2f} {np.mean(ms):8.1f} {np.percentile(ms, 95):6.1f} "
        f"{1000 * np.mean(deg):6.1f} {a.rmse_m:6.3f} {a.percent:6.2f} "
        f"{drift(truth, est)[0]:7.2f} {rpe(truth, est, step=20).trans_rmse_m:7.3f} "
        f"{fallbacks:8d}"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--columns", type=int, nargs="+", default=[900, 1800])
    ap.add_argument("--voxels", type=float, nargs="+", default=[0.3, 0.5])
    ap.add_argument("--loops", type=int, default=1)
    ap.add_argument("--speed", type=float, default=1.0, help="m/s")
    a = ap.parse_args()
    main(columns=a.columns, voxels=a.voxels, loops=a.loops, speed=a.speed)
