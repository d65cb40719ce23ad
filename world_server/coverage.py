"""Exploration coverage on the world side: what share of the reachable floor the team has mapped.

The denominator is the truth's free floor reachable from the start poses for the robot's
footprint (``usar_swarm.base.metrics.coverage.reachable_free``); the numerator the union of the
cells the robots have mapped, read from the ``local_map`` messages they publish (global
coverage, as in the seed §5.1.4: a cell counts once any robot knows it, whether or not the
others heard of it). A cell counts as explored from the first map that knows it: a log-odds
cell can fall back into the unknown band after conflicting hits, but it has been looked at,
so the coverage curve never goes down.

:class:`CoverageMonitor` keeps one sticky "explored" mask per robot on the truth lattice,
samples the team's coverage into a :class:`~usar_swarm.base.metrics.coverage.CoverageTracker`,
and writes the summary fields and the two pictures (``coverage.png``, ``team_map.png``).
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from usar_swarm.base import atomic
from usar_swarm.base.messages import LocalMap, unpack_layer
from usar_swarm.base.metrics.coverage import (
    CoverageTracker,
    per_robot_coverage,
    reachable_free,
    resample_nearest,
)
from usar_swarm.base.reports import (
    cluster_points,
    draw_features,
    legend_beside,
    plot_trajectories,
)

DEFAULT_TARGET = 0.95  # the seed's end of a trial (§5.1.4)


class CoverageMonitor:
    """Coverage of one run: per-robot explored masks, the team curve, the time to target."""

    def __init__(
        self,
        *,
        occupied: np.ndarray,
        traversable: np.ndarray | None,
        origin: tuple[float, float],
        resolution: float,
        starts_xy: Iterable[tuple[float, float]],
        robot_radius_m: float,
        robots: Sequence[str],
        target: float | None = None,
    ) -> None:
        self.origin = (float(origin[0]), float(origin[1]))
        self.resolution = float(resolution)
        self.occupied = occupied.astype(bool)
        self.reachable = reachable_free(
            occupied,
            traversable,
            list(starts_xy),
            resolution=resolution,
            origin=origin,
            robot_radius=robot_radius_m,
        )
        self.target = DEFAULT_TARGET if target is None else float(target)
        self.tracker = CoverageTracker(self.reachable, targets={self.target, DEFAULT_TARGET})
        shape = self.reachable.shape
        self.explored = {name: np.zeros(shape, dtype=bool) for name in robots}
        self.latest_state: dict[str, np.ndarray] = {}
        self._seen_seq: dict[str, int] = {}
        self.rejected = 0

    # ------------------------------------------------------------------ sampling

    def absorb(self, maps: Mapping[str, LocalMap]) -> None:
        """Fold the robots' newest maps into their explored masks (each map once)."""
        for name, msg in maps.items():
            if name not in self.explored or self._seen_seq.get(name) == msg.seq:
                continue
            self._seen_seq[name] = msg.seq
            try:
                state = unpack_layer(msg.state, msg.shape)
            except (ValueError, zlib.error):
                self.rejected += 1
                continue
            # The robot's lattice onto the truth lattice (identical in the default setup)
            on_truth = resample_nearest(
                state,
                src_origin=(float(msg.origin[0]), float(msg.origin[1])),
                src_resolution=float(msg.resolution),
                dst_shape=self.reachable.shape,
                dst_origin=self.origin,
                dst_resolution=self.resolution,
                fill=-1,
            )
            self.latest_state[name] = on_truth
            self.explored[name] |= on_truth != -1

    def sample(self, t: float, maps: Mapping[str, LocalMap]) -> float:
        """Absorb the newest maps and record the team's coverage at sim time ``t``."""
        self.absorb(maps)
        return self.tracker.update(t, self.team_explored())

    def team_explored(self) -> np.ndarray:
        union = np.zeros(self.reachable.shape, dtype=bool)
        for mask in self.explored.values():
            union |= mask
        return union

    @property
    def latest(self) -> float:
        return self.tracker.latest

    @property
    def reached(self) -> bool:
        return self.tracker.time_to(self.target) is not None

    # ------------------------------------------------------------------ results

    def summary(self) -> dict[str, Any]:
        """The summary.json fields: ``coverage``, ``exploration_time_s``, the curve, per robot."""
        curve = self.tracker.curve
        per = per_robot_coverage(self.explored, self.reachable)

        def when(target: float) -> float | None:
            t = self.tracker.time_to(target)
            return None if t is None else round(t, 3)

        return {
            "coverage": round(self.latest, 4),
            "coverage_target": self.target,
            "exploration_time_s": when(self.target),
            "time_to_95_s": when(DEFAULT_TARGET),
            "reachable_area_m2": round(float(self.reachable.sum()) * self.resolution**2, 2),
            "coverage_curve": [[round(float(t), 2), round(float(c), 4)] for t, c in curve],
            "per_robot": {
                n: {"explored_share": round(v["own"], 4), "unique_share": round(v["unique"], 4)}
                for n, v in per.items()
            },
        }

    def team_state(self) -> np.ndarray:
        """Merged tri-state map of the robots' latest maps: occupied if any robot says so,
        else free if any says free, else unknown (for the picture)."""
        out = np.full(self.reachable.shape, -1, dtype=np.int8)
        for state in self.latest_state.values():
            out[(state == 0) & (out == -1)] = 0
        for state in self.latest_state.values():
            out[state == 1] = 1
        return out


# ---------------------------------------------------------------------------- pictures


def draw_coverage(
    path: Path, curve: np.ndarray, *, target: float, reached_at: float | None, title: str = ""
) -> None:
    """The coverage curve with the target line and the time it was reached."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    curve = np.asarray(curve).reshape(-1, 2)
    ax.plot(curve[:, 0], 100 * curve[:, 1], "-", color="tab:blue", lw=1.8, label="team coverage")
    ax.axhline(100 * target, color="tab:red", ls="--", lw=1.2, label=f"target {target:.0%}")
    if reached_at is not None:
        ax.axvline(reached_at, color="tab:green", ls=":", lw=1.2)
        ax.annotate(
            f"{reached_at:.1f} s",
            (reached_at, 100 * target),
            xytext=(5, -15),
            textcoords="offset points",
            color="tab:green",
        )
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("coverage of reachable free area [%]")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(title)
    fig.tight_layout()
    with atomic.replacing(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def link_event_points(
    events: Iterable[Mapping[str, Any]], trajectories: Mapping[str, np.ndarray]
) -> list[tuple[str, float, float, float]]:
    """(kind, t, x, y) of every link_up / link_down: the midpoint of the two robots then.

    Trajectories are the world's (t, x, y, ...) rows; positions are interpolated in time.
    """
    out = []
    for ev in events:
        kind = ev.get("event")
        robots = ev.get("robots") or []
        if kind not in ("link_up", "link_down") or len(robots) != 2:
            continue
        t = float(ev["t"])
        pts = []
        for name in robots:
            traj = trajectories.get(name)
            if traj is None or len(traj) == 0:
                break
            pts.append([np.interp(t, traj[:, 0], traj[:, k]) for k in (1, 2)])
        if len(pts) == 2:
            x, y = np.mean(pts, axis=0)
            out.append((kind, t, float(x), float(y)))
    return out


def draw_team_map(
    path: Path,
    *,
    state: np.ndarray,
    reachable: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    trajectories: Mapping[str, np.ndarray],
    link_events: Sequence[tuple[str, float, float, float]] = (),
    title: str = "",
    features: Mapping[str, np.ndarray] | None = None,
    victims: VictimMarks | None = None,
) -> None:
    """The merged known map (free light, occupied dark, unknown grey, reachable-but-unknown
    tinted) with each robot's trajectory and the places links came up / went down.

    ``features`` (truth body masks on the same grid) outline where closed doors and debris
    stand, faintly, so a reader sees why the team went round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols = state.shape
    extent = (origin[0], origin[0] + cols * resolution, origin[1], origin[1] + rows * resolution)
    img = np.full((rows, cols, 3), 0.72)
    img[reachable & (state == -1)] = (0.95, 0.80, 0.80)  # still to explore
    img[state == 0] = (1.0, 1.0, 1.0)
    img[state == 1] = (0.1, 0.1, 0.1)
    fig, ax = plt.subplots(figsize=(7, 7 * rows / max(cols, 1) + 0.4), dpi=110)
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
    if features:
        draw_features(
            ax, {k: v for k, v in features.items() if k in ("door", "debris")}, extent, alpha=0.6
        )
    plot_trajectories(
        ax, {n: np.asarray(t)[:, 1:3] for n, t in trajectories.items() if np.size(t)}, lw=1.4
    )
    # Link changes: one marker per metre-square spot, its area growing with the events there.
    # The first link table's ups say only that the team starts together: counted, not drawn.
    first_t = min((t for _, t, _, _ in link_events), default=0.0)
    initial = sum(1 for k, t, _, _ in link_events if k == "link_up" and t <= first_t)
    for kind, label, marker, color in (
        ("link_up", "link up", "^", "tab:green"),
        ("link_down", "link down", "v", "tab:red"),
    ):
        spots = cluster_points(
            [
                (x, y)
                for k, t, x, y in link_events
                if k == kind and not (k == "link_up" and t <= first_t)
            ],
            cell_m=1.0,
        )
        if kind == "link_up" and initial:
            label = f"link up ({initial} at the start not drawn)"
        if len(spots):
            ax.scatter(
                spots[:, 0],
                spots[:, 1],
                s=30.0 * np.sqrt(spots[:, 2]),
                marker=marker,
                color=color,
                edgecolors="k",
                linewidths=0.5,
                alpha=0.8,
                zorder=3,
                label=f"{label}: {int(spots[:, 2].sum())} at {len(spots)} "
                + ("place" if len(spots) == 1 else "places"),
            )
    if victims is not None:
        draw_victims(ax, victims)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.set_aspect("equal")
    legend_beside(ax)
    with atomic.replacing(path) as tmp:
        fig.savefig(tmp, bbox_inches="tight")
    plt.close(fig)


@dataclass(frozen=True)
class VictimMarks:
    """Victims on the team map: true places found and missed, the team's estimates of the
    found ones and its false detections."""

    found: Sequence[tuple[float, float]]
    missed: Sequence[tuple[float, float]]
    estimates: Sequence[tuple[float, ...]]
    false: Sequence[tuple[float, ...]]


def draw_victims(ax: Any, marks: VictimMarks) -> None:
    """Stars at the victims (green found, red missed), crosses at the estimates."""
    for pts, marker, color, label, size in (
        (marks.found, "*", "tab:green", "victim found", 160),
        (marks.missed, "*", "tab:red", "victim missed", 160),
        (marks.estimates, "+", "k", "team's estimate", 60),
        (marks.false, "x", "tab:purple", "false detection", 60),
    ):
        if len(pts):
            arr = np.asarray(pts, dtype=float).reshape(-1, 2)
            ax.scatter(
                arr[:, 0], arr[:, 1], s=size, marker=marker, color=color, zorder=4,
                edgecolors="k" if marker == "*" else None, linewidths=0.6,
                label=f"{label} ({len(arr)})",
            )  # fmt: skip
