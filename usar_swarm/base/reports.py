"""Pictures of a run: the world from above with each robot's trajectory."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = plt.get_cmap("tab10").colors
FEATURE_COLORS = {  # body kinds in world pictures, drawn in this order
    "furniture": (0.35, 0.45, 0.62),
    "debris": (0.55, 0.47, 0.38),
    "wall": (0.1, 0.1, 0.1),
    "door": (0.80, 0.42, 0.10),
}
FEATURE_LABELS = {
    "furniture": "furniture",
    "debris": "debris",
    "wall": "walls",
    "door": "closed doors",
}


def draw_features(
    ax, features: Mapping[str, np.ndarray] | None, extent, *, alpha: float = 1.0
) -> None:
    """Body kinds (``world_server.world.feature_masks``) over a picture, with legend entries."""
    if not features:
        return
    rows, cols = next(iter(features.values())).shape
    rgba = np.zeros((rows, cols, 4))
    for name, color in FEATURE_COLORS.items():
        mask = features.get(name)
        if mask is not None and mask.any():
            rgba[mask] = (*color, alpha)
            ax.plot([], [], "s", color=color, ms=7, ls="none", label=FEATURE_LABELS[name])
    ax.imshow(rgba, origin="lower", extent=extent, interpolation="nearest")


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
    features: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Occupancy (black), steep ground (orange), trajectories [T, 2+] with start/end markers;
    ``features`` colours walls, closed doors, debris and furniture apart."""
    rows, cols = occupied.shape
    extent = (origin[0], origin[0] + cols * resolution, origin[1], origin[1] + rows * resolution)
    img = np.ones((rows, cols, 3))
    if steep is not None:
        img[steep] = (1.0, 0.8, 0.55)
    img[occupied] = (0.1, 0.1, 0.1)
    fig, ax = plt.subplots(figsize=(7, 7 * rows / max(cols, 1) + 0.4), dpi=110)
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
    draw_features(ax, features, extent)
    plot_trajectories(ax, trajectories, collisions=collisions)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.set_aspect("equal")
    if trajectories or features:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
