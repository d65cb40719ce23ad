"""Pictures of a run: the world from above with each robot's trajectory."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = plt.get_cmap("tab10")(range(10))


def plot_trajectories(
    ax,
    trajectories: dict[str, np.ndarray],
    *,
    collisions: dict[str, list[tuple[float, float]]] | None = None,
    lw: float = 1.6,
) -> None:
    """Each robot's path [T, 2+] (x, y first) with a circle at the start, a square at the end
    and a red cross at each collision."""
    for i, (name, traj) in enumerate(sorted(trajectories.items())):
        traj = np.asarray(traj)
        if traj.size == 0:
            continue
        c = COLORS[i % len(COLORS)]
        ax.plot(traj[:, 0], traj[:, 1], "-", color=c, lw=lw, label=name)
        ax.plot(traj[0, 0], traj[0, 1], "o", color=c, ms=6)
        ax.plot(traj[-1, 0], traj[-1, 1], "s", color=c, ms=6, mec="k")
        for x, y in (collisions or {}).get(name, []):
            ax.plot(x, y, "x", color="red", ms=8, mew=2)


def draw_world(
    path: Path,
    *,
    occupied: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    trajectories: dict[str, np.ndarray],
    steep: np.ndarray | None = None,
    title: str = "",
    collisions: dict[str, list[tuple[float, float]]] | None = None,
) -> None:
    """Occupancy (black), steep ground (orange), trajectories [T, 2+] with start/end markers."""
    rows, cols = occupied.shape
    extent = (origin[0], origin[0] + cols * resolution, origin[1], origin[1] + rows * resolution)
    img = np.ones((rows, cols, 3))
    if steep is not None:
        img[steep] = (1.0, 0.8, 0.55)
    img[occupied] = (0.1, 0.1, 0.1)
    fig, ax = plt.subplots(figsize=(7, 7 * rows / max(cols, 1) + 0.4), dpi=110)
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
    plot_trajectories(ax, trajectories, collisions=collisions)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.set_aspect("equal")
    if trajectories:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
