"""Two robots' saved maps, each in its own frame, before and after aligning them.

A run with ``robots.shared_frame: false`` leaves every robot's final map in its own frame
(``<run>/maps/<robot>.yaml``). This registers robot B's map against robot A's with no initial
guess (``robot_agent.frames.registration``), prints the transform, its confidence and its
error against the truth of the run (the start poses in ``trajectories.npz``), and draws both
maps laid over each other as saved (left) and through the estimated transform (right)::

    usar-swarm run configs/demo.yaml --set robots.shared_frame=false --until-coverage 0.95
    python examples/align_maps.py <run folder> r1 r2 --out docs/images/frames_alignment.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from robot_agent.frames.registration import Submap, register, warp_into
from robot_agent.mapping.export import load_map_server
from usar_swarm.base import se2


def load(run: Path, name: str) -> Submap:
    ros = load_map_server(run / "maps" / f"{name}.yaml")
    return Submap(ros.state(), (ros.origin[0], ros.origin[1]), ros.resolution)


def true_transform(run: Path, a: str, b: str) -> np.ndarray:
    """``T_a_b`` of the run: each robot's frame is its true start pose."""
    tracks = np.load(run / "trajectories.npz")
    starts = {n: tracks[n][0] for n in (a, b)}  # t, x, y, yaw, ...
    t_w = {n: se2.se2(float(s[1]), float(s[2]), float(s[3])) for n, s in starts.items()}
    return se2.inverse(t_w[a]) @ t_w[b]


def overlay(ax: object, a: Submap, b_on_a: np.ndarray, title: str) -> None:
    rows, cols = a.state.shape
    img = np.full((rows, cols, 3), 0.85)
    img[(a.state == 0) | (b_on_a == 0)] = (1.0, 1.0, 1.0)
    img[a.state == 1] = (0.85, 0.1, 0.1)
    img[b_on_a == 1] = (0.1, 0.3, 0.9)
    img[(a.state == 1) & (b_on_a == 1)] = (0.1, 0.1, 0.1)
    r = a.resolution
    extent = (a.origin[0], a.origin[0] + cols * r, a.origin[1], a.origin[1] + rows * r)
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")  # type: ignore[attr-defined]
    ax.set_title(title)  # type: ignore[attr-defined]
    ax.set_xlabel("x [m]")  # type: ignore[attr-defined]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="run folder")
    parser.add_argument("a", help="robot whose frame the picture is in")
    parser.add_argument("b", help="robot whose map is aligned to it")
    parser.add_argument("--out", type=Path, default=Path("frames_alignment.png"))
    args = parser.parse_args()
    a, b = load(args.run, args.a), load(args.run, args.b)
    match = register(a, b)
    truth = true_transform(args.run, args.a, args.b)
    dt, dr = se2.difference(match.transform, truth)
    x, y, yaw = se2.xyyaw(match.transform)
    print(
        f"{args.a} <- {args.b}: {match.reason}, confidence {match.confidence:.2f}, "
        f"T = ({x:.2f} m, {y:.2f} m, {math.degrees(yaw):.1f} deg), "
        f"error {dt:.3f} m / {math.degrees(dr):.2f} deg"
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Both pictures on one window of A's frame that holds all three maps
    before, after = warp_into(a, b, np.eye(3)), warp_into(a, b, match.transform)
    rows, cols = np.nonzero((a.state >= 0) | (before >= 0) | (after >= 0))
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    res = a.resolution
    origin = (a.origin[0] + c0 * res, a.origin[1] + r0 * res)
    window = Submap(a.state[r0:r1, c0:c1], origin, res)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5), dpi=100)
    title = f"as saved: {args.a} red, {args.b} blue"
    overlay(axes[0], window, before[r0:r1, c0:c1], title)
    title = f"aligned (no guess): error {dt:.2f} m / {math.degrees(dr):.1f}°"
    overlay(axes[1], window, after[r0:r1, c0:c1], title)
    fig.tight_layout()
    fig.savefig(args.out)
    print(args.out)


if __name__ == "__main__":
    main()
