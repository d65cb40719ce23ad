"""Pictures of a run: the world from above with each robot's trajectory.

Many-robot pictures stay readable: every robot has its own colour (tab10 up to 10 robots,
tab20's twenty distinct colours up to 20, evenly spaced hues with alternating line styles
beyond), legends list robots in natural order (r1, r2, …, r10) beside the map rather than on
it, and event markers that fall on one spot are drawn once, sized by their count.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PathCollection  # noqa: E402

from usar_swarm.base import atomic

COLORS = plt.get_cmap("tab10")(range(10))
# tab20's dark shades first, then the light ones: twenty colours, no two alike
_TAB20 = plt.get_cmap("tab20")([*range(0, 20, 2), *range(1, 20, 2)])


def natural_key(name: str) -> tuple[Any, ...]:
    """Sort key that orders embedded numbers by value: r1, r2, …, r10 (not r1, r10, r2)."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def robot_styles(names: Iterable[str]) -> dict[str, tuple[np.ndarray, str]]:
    """(colour, line style) per robot, distinct for every robot of the team."""
    ordered = sorted(names, key=natural_key)
    n = len(ordered)
    if n <= len(COLORS):
        return {name: (COLORS[i], "-") for i, name in enumerate(ordered)}
    if n <= len(_TAB20):
        return {name: (_TAB20[i], "-") for i, name in enumerate(ordered)}
    hues = plt.get_cmap("turbo")(np.linspace(0.05, 0.95, n))
    return {name: (hues[i], ("-", "--", ":")[i % 3]) for i, name in enumerate(ordered)}


def legend_beside(ax: Any, *, fontsize: int = 8) -> Any:
    """A legend right of the axes (never over the map); more columns for long lists."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    legend = ax.legend(
        handles,
        labels,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0.0,
        fontsize=fontsize,
        ncol=1 + (len(labels) - 1) // 18,
        frameon=False,
    )
    # Markers sized by a count show at one size in the legend
    for handle in legend.legend_handles:
        if isinstance(handle, PathCollection):
            handle.set_sizes([30.0])
    return legend


def cluster_points(points: Sequence[tuple[float, float]], *, cell_m: float) -> np.ndarray:
    """(K, 3) rows (x, y, count): points binned on a ``cell_m`` grid, each bin at its mean."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if not len(pts):
        return np.zeros((0, 3))
    cells = np.floor(pts / cell_m).astype(np.int64)
    _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 2))
    np.add.at(sums, inverse, pts)
    return np.column_stack([sums / counts[:, None], counts])


FEATURE_COLORS = {  # body kinds in world pictures, drawn in this order
    "furniture": (0.35, 0.45, 0.62),
    "debris": (0.55, 0.47, 0.38),
    "wall": (0.1, 0.1, 0.1),
    "door": (0.80, 0.42, 0.10),
    "victim": (0.95, 0.10, 0.55),
}
FEATURE_LABELS = {
    "furniture": "furniture",
    "debris": "debris",
    "wall": "walls",
    "door": "closed doors",
    "victim": "victims",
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
    ax: Any,
    trajectories: dict[str, np.ndarray],
    *,
    collisions: dict[str, list[tuple[float, float]]] | None = None,
    lw: float = 1.6,
) -> None:
    """Each robot's path [T, 2+] (x, y first) with a circle at the start, a square at the end
    and a red cross at each collision, robots in natural order."""
    styles = robot_styles(trajectories)
    for name in sorted(trajectories, key=natural_key):
        traj = np.asarray(trajectories[name])
        if traj.size == 0:
            continue
        c, ls = styles[name]
        ax.plot(traj[:, 0], traj[:, 1], ls, color=c, lw=lw, label=name)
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
    legend_beside(ax)
    with atomic.replacing(path) as tmp:
        fig.savefig(tmp, bbox_inches="tight")
    plt.close(fig)
